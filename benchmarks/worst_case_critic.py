"""Is the worst-case critic Q̲ informative? For runs with a worst-attack critic (WocaR-PPO, RAD-PPO,
A3B official), on the states of attacked episodes:

* the certified box of the policy mean μ over the ε_w ball, per action dimension, against the
  action range, at each ε_w given and with IBP and CROWN-IBP (a box as wide as the range makes
  the attacker set every action, and Q̲ the value against an adversary that picks any action);
* Q̲(s, μ(s)) against the discounted Monte-Carlo return-to-go of the same attacked episodes
  (MAD at the run's own ε_w, the attack its set stands for): Pearson correlation over states,
  and the means (Q̲ learns on the training rewards, scaled by the return normalizer: compare
  correlations, not levels).

Informative (the MuJoCo tables issue): mean box width below the action range and correlation
≥ 0.5. Usage (default: the committed seed-0 Hopper-v5 runs of the three methods):

    python benchmarks/worst_case_critic.py [RUN ...] [--eps 0.01,0.075] [--episodes 2] [--horizon 500]
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_PATHS = {  # (algo, a path fragment) of the committed runs read by default
    "wocar-ppo": "hopper-v5_wocar-ppo_s0_",
    "rad-ppo": "hopper-v5_rad-ppo_s0_",
    "a3b-ppo": "hopper-v5_a3b-official_s0_",
}


def default_runs() -> list[Path]:
    conn = sqlite3.connect(f"file:{ROOT / 'results' / 'mujoco.db'}?mode=ro", uri=True)
    try:
        paths = [r[0] for r in conn.execute("SELECT path FROM runs ORDER BY path")]
    finally:
        conn.close()
    out = []
    for fragment in DEFAULT_PATHS.values():
        hit = next(p for p in paths if fragment in p)
        out.append(ROOT / "results" / hit)
    return out


def attacked_episode(agent, victim, eps: float, seed: int) -> tuple[torch.Tensor, np.ndarray]:
    """(policy inputs ``[T, *obs]``, rewards ``[T]``) of one MAD-attacked episode at `eps`."""
    from acoe.attacks import make_attack

    attack = make_attack("mad", victim.threat(eps, "policy"), seed=seed)
    venv = agent.make_env(n_envs=1, seed=seed, episodes=1)
    xs, rewards = [], []
    obs = venv.reset()
    try:
        while True:
            x = victim.to_input(obs)
            xs.append(x)
            action = victim.act(attack(victim, x)).cpu().numpy()
            obs, reward, done, _ = venv.step(action)
            rewards.append(float(reward[0]))
            if done[0]:
                break
    finally:
        venv.close()
    return torch.cat(xs), np.asarray(rewards)


def returns_to_go(rewards: np.ndarray, gamma: float, horizon: int) -> np.ndarray:
    """Σ_{k<horizon} γ^k r_{t+k} at every t ``[T]`` (truncated at the episode's end)."""
    out = np.zeros(len(rewards))
    for t in range(len(rewards)):  # a benchmark over one episode, not a hot path
        seg = rewards[t : t + horizon]
        out[t] = float(np.sum(seg * gamma ** np.arange(len(seg))))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--eps", default="0.01,0.075", help="ε_w values of the box widths (policy units)")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=500)
    args = ap.parse_args()
    torch.set_num_threads(1)
    import acoe
    from acoe import bounds
    from acoe.algorithms.worst_q import WorstAttackCritic

    print(f"load average {os.getloadavg()[0]:.2f}; torch {torch.__version__}, 1 thread")
    for path in args.runs or default_runs():
        t0 = time.time()
        agent = acoe.load(path, device="cpu")
        victim = agent.victim()
        critic = WorstAttackCritic.of(agent.model)
        eps_w = float(agent.config.hp.worst_eps)
        xs, rtg = [], []
        for k in range(args.episodes):
            x, r = attacked_episode(agent, victim, eps_w, seed=k)
            xs.append(x)
            rtg.append(returns_to_go(r, float(agent.model.gamma), args.horizon))
        x, rtg = torch.cat(xs), np.concatenate(rtg)
        space = agent.model.action_space
        span = float(np.mean(space.high - space.low))
        dtype = next(agent.model.policy.parameters()).dtype
        print(
            f"\n{path.name} ({agent.config.algo}, ε_w {eps_w:g}; {len(x)} attacked states, "
            f"{args.episodes} MAD episodes)"
        )
        for eps in (float(e) for e in args.eps.split(",")):
            for method in ("ibp", "crown-ibp"):
                lo, hi = victim.network_box(x, victim.threat(eps, "policy"), dtype)
                with torch.no_grad():
                    lb, ub = bounds.policy_output_bounds(agent.model.policy, lo, hi, method=method)
                width = float((ub - lb).mean())
                print(
                    f"  box of μ at ε {eps:g} ({method}): mean width {width:.3f} per dimension, "
                    f"{width / span:.2f} of the action range {span:g}"
                )
        with torch.no_grad():
            mu = victim.dist(x).mean
            q = critic.worst_q(x.float(), mu.float()).reshape(-1).double().numpy()
        corr = float(np.corrcoef(q, rtg)[0, 1])
        print(
            f"  Q̲(s, μ(s)) mean {q.mean():.3f} (training reward scale); attacked discounted "
            f"{args.horizon}-step return-to-go mean {rtg.mean():.1f} (raw); Pearson r {corr:.2f} "
            f"({'informative' if corr >= 0.5 else 'not informative'} by r ≥ 0.5); {time.time() - t0:.0f} s"
        )


if __name__ == "__main__":
    main()
