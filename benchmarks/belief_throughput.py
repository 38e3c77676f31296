"""A3B belief throughput: batched over states × neighbours against a per-state loop.

Same inputs, same random draws (the generator is consumed in the same order), so the weights
must agree; prints both times, the speed-up (target ≥ 50×) and the largest weight difference
(target ≤ 1e-5). The timing uses the policy as it trains (float32). In float32 a different batch
size changes the order of the matmul sums, a gradient coordinate near 0 can flip the sign of a
PGD step, and T = 0.01 scales score differences by 100; so the agreement is also checked on a
float64 copy of the actor, where rounding cannot hide a batching bug. Uses a trained run's
policy if given, else a fresh Hopper-v5 PPO policy.

    python benchmarks/belief_throughput.py [--run runs/hopper-ppo-s0] [--states 2048]
"""

from __future__ import annotations

import argparse
import copy
import time

import torch

from acoe.beliefs import a3b, neighbourhood
from acoe.threat import ThreatModel
from acoe.victim import ActionDist


class Float64Actor:
    """A float64 copy of an MLP actor, with the `dist` the beliefs call."""

    def __init__(self, victim):
        self.kind = victim.kind
        self.policy = copy.deepcopy(victim.policy).double()

    def dist(self, x: torch.Tensor) -> ActionDist:
        pol = self.policy
        out = pol.action_net(pol.mlp_extractor.forward_actor(x.flatten(1).double()))
        if self.kind == "gaussian":
            return ActionDist(mean=out, log_std=pol.log_std.expand_as(out))
        return ActionDist(logits=out)


def victim_and_states(run: str | None, states: int, seed: int):
    import acoe
    from acoe.agent import Agent
    from acoe.algorithms import get_algo
    from acoe.config import resolve_config
    from acoe.training import prepare

    if run:
        agent = acoe.load(run, device="cpu")
    else:
        cfg = resolve_config("Hopper-v5", "ppo")
        venv = prepare(cfg)
        agent = Agent(get_algo("ppo").build(cfg, venv, "cpu", None), cfg, obs_rms=venv.obs_rms)
    victim = agent.victim()
    venv = agent.make_env(n_envs=8, seed=seed)
    obs, xs = venv.reset(), []
    while sum(len(x) for x in xs) < states:
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    return victim, torch.cat(xs)[:states]


def batched_and_loop(victim, x: torch.Tensor, pts: torch.Tensor, threat, steps: int):
    """A3B over `pts` ``[B, n, *obs]`` batched and one state at a time, from the same draws:
    (batched Belief, batched seconds, loop seconds, max |Δweight|)."""
    t0 = time.perf_counter()
    batched = a3b(victim, x, pts, threat, steps=steps, generator=torch.Generator().manual_seed(1))
    t_batched = time.perf_counter() - t0
    g = torch.Generator().manual_seed(1)
    t0 = time.perf_counter()
    rows = [a3b(victim, x[i:i + 1], pts[i:i + 1], threat, steps=steps, generator=g).weights
            for i in range(len(x))]
    t_loop = time.perf_counter() - t0
    return batched, t_batched, t_loop, (torch.cat(rows) - batched.weights).abs().max().item()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run")
    ap.add_argument("--states", type=int, default=2048)
    ap.add_argument("--neighbours", type=int, default=10)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--eps", type=float, default=0.1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    victim, x = victim_and_states(args.run, args.states, args.seed)
    threat = ThreatModel(args.eps, low=victim.low, high=victim.high)
    pts = neighbourhood(x, threat, args.neighbours, generator=torch.Generator().manual_seed(args.seed))
    batched, t_batched, t_loop, diff = batched_and_loop(victim, x, pts, threat, args.steps)
    *_, diff64 = batched_and_loop(Float64Actor(victim), x.double(), pts.double(), threat, args.steps)
    print(f"A3B, {args.states} states × {args.neighbours} neighbours × {args.steps} PGD steps "
          f"({'trained ' + args.run if args.run else 'fresh Hopper-v5 PPO policy'}):")
    print(f"  batched {t_batched:.3f} s, per-state loop {t_loop:.2f} s, speed-up ×{t_loop / t_batched:.0f} "
          f"(target ≥ 50)")
    print(f"  max |Δweight| batched vs loop: float32 {diff:.2e}, float64 {diff64:.2e} (target ≤ 1e-5)")
    print(f"  belief stats: {batched.stats()}")


if __name__ == "__main__":
    main()
