"""Attack strength and cost on one trained run (e.g. a vanilla PPO Hopper-v5 policy).

Prints, for each attack spec at its ε: mean ± std return over the episodes (one training run,
so the ± is episode spread, not a comparison of methods), the fraction of the clean return it
keeps, the mean KL(π(s) ‖ π(ŝ)) it reaches on states the clean policy visits, and the wall time
per evaluation step relative to an unattacked step measured in the same run. The default list
sets each default attack beside the peers' recipe of the same objective (`mad-sappo`,
`critic-sappo`) and beside itself run for 50 steps.

    acoe train --env Hopper-v5 --algo ppo --seed 0 --steps 1000000 --out runs/hopper-ppo-s0
    python benchmarks/attack_strength.py runs/hopper-ppo-s0 --episodes 50 [--eps-units raw]
"""

from __future__ import annotations

import argparse
import time

import torch

import acoe
from acoe.attacks import make_attack
from acoe.attacks.gradient import objective

DEFAULT = [
    ("random", 0.1),
    ("random", 0.15),
    ("pgd", 0.1),
    ("critic-sappo", 0.1),
    ("pgd:steps=50", 0.1),  # critic objective
    ("pgd-action", 0.1),
    ("pgd-action:steps=50", 0.1),
    ("mad", 0.1),
    ("mad-sappo", 0.1),
    ("mad:steps=50", 0.1),
    ("mad", 0.15),
    ("mad-sappo", 0.15),
]


def visited_states(agent, n: int, seed: int) -> torch.Tensor:
    """`n` policy inputs ``[n, *obs]`` the clean deterministic policy visits."""
    venv = agent.make_env(n_envs=8, seed=seed + 1)
    victim = agent.victim()
    obs, xs = venv.reset(), []
    while sum(len(x) for x in xs) < n:
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    return torch.cat(xs)[:n]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eps-units", default="policy", choices=["policy", "raw"])
    ap.add_argument("--states", type=int, default=1024, help="visited states for the reached-KL column")
    ap.add_argument("--attack", action="append", help="SPEC@EPS, repeatable (default: a standard list)")
    args = ap.parse_args()
    cases = [(s.split("@")[0], float(s.split("@")[1])) for s in args.attack] if args.attack else DEFAULT
    agent = acoe.load(args.run, device="cpu")
    victim = agent.victim()
    states = visited_states(agent, args.states, args.seed)
    kl_of = objective(victim, "kl", states)
    t0 = time.perf_counter()
    clean = agent.evaluate(args.episodes, args.seed)
    clean_step = (time.perf_counter() - t0) / clean.lengths.sum()
    rows = [("none", 0.0, clean, 0.0, 1.0)]
    for spec, eps in cases:
        threat = agent.threat(eps, args.eps_units)
        with torch.no_grad():
            reached = kl_of(make_attack(spec, threat, seed=args.seed)(victim, states)).mean().item()
        t0 = time.perf_counter()
        res = agent.evaluate(args.episodes, args.seed, attack=make_attack(spec, threat, seed=args.seed))
        step = (time.perf_counter() - t0) / res.lengths.sum()
        rows.append((spec, eps, res, reached, step / clean_step))
        print(
            f"{spec:>22} ε {eps:<5g} {res.mean:8.1f} ± {res.std:6.1f}  {100 * res.mean / clean.mean:5.1f}%  "
            f"KL {reached:.4f}  step cost ×{step / clean_step:.1f}",
            flush=True,
        )
    print(
        f"\n{agent.env_id} {agent.config.algo}, {agent.steps} steps, {args.episodes} episodes, seed {args.seed}, "
        f"ε in {args.eps_units} units; KL over {len(states)} visited states"
    )
    print("| attack | ε | return | kept | mean KL reached | step cost |\n|---|---|---|---|---|---|")
    for spec, eps, res, reached, cost in rows:
        print(
            f"| {spec} | {eps:g} | {res.mean:.1f} ± {res.std:.1f} | {100 * res.mean / clean.mean:.0f}% | "
            f"{reached:.4f} | ×{cost:.1f} |"
        )


if __name__ == "__main__":
    main()
