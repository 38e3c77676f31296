"""A CleanRL-style DQN agent in plain PyTorch, evaluated under attack and fine-tuned against PGD.

1. Train a small Q-network on CartPole-v1 (a few thousand steps, replay buffer, target network).
2. Evaluate it clean, under MAD and under the worst of the standard suite (`acoe.evaluate_under_attack`,
   kind ``q``).
3. Fine-tune it a few hundred steps (lr 1e-4) on observations attacked by PGD through an SB3 VecEnv wrapper
   (`VecObservationAttack`), then evaluate again. ``--quick`` shortens everything.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn as nn

import acoe
from acoe.wrappers import VecObservationAttack


def qnet() -> nn.Module:
    return nn.Sequential(nn.Linear(4, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(), nn.Linear(64, 2))


def dqn(q, venv, steps, buffer=None, lr=1e-3, gamma=0.99, batch=64, start=500, explore=0.5, seed=0):
    """DQN on an SB3-style VecEnv (auto-reset; ``terminal_observation`` for truncated episodes)."""
    rng = np.random.default_rng(seed)
    target = qnet()
    target.load_state_dict(q.state_dict())
    opt = torch.optim.Adam(q.parameters(), lr=lr)
    buffer = buffer if buffer is not None else []
    n = venv.num_envs
    obs = venv.reset()
    for t in range(0, steps, n):
        e = max(0.05, 1.0 - t / (explore * steps))
        with torch.no_grad():
            greedy = q(torch.as_tensor(obs, dtype=torch.float32)).argmax(-1).numpy()
        act = np.where(rng.random(n) < e, rng.integers(0, 2, n), greedy)
        nxt, rew, done, infos = venv.step(act)
        for i in range(n):
            real_next = infos[i].get("terminal_observation", nxt[i]) if done[i] else nxt[i]
            timeout = infos[i].get("TimeLimit.truncated", False)
            buffer.append((obs[i], act[i], rew[i], real_next, float(done[i] and not timeout)))
        del buffer[:-20000]
        obs = nxt
        if len(buffer) >= start:
            idx = rng.integers(0, len(buffer), batch)
            o, a, r, o2, d = (torch.as_tensor(np.array(c), dtype=torch.float32) for c in zip(*[buffer[j] for j in idx]))
            with torch.no_grad():
                y = r + gamma * (1 - d) * target(o2).max(-1).values
            loss = nn.functional.smooth_l1_loss(q(o).gather(1, a.long()[:, None]).squeeze(1), y)
            opt.zero_grad()
            loss.backward()
            opt.step()
        if t % 500 < n:
            target.load_state_dict(q.state_dict())
    return buffer


def scores(q, episodes, eps):
    out = acoe.evaluate_under_attack(
        q, "CartPole-v1", attacks=["none", "mad", "worst"], episodes=episodes, eps=eps, n_envs=episodes, kind="q"
    )
    return {r["attack"]: r["mean_return"] for r in out["rows"]}


def main(argv=None) -> dict:
    from stable_baselines3.common.env_util import make_vec_env

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10000)
    p.add_argument("--finetune", type=int, default=800)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--eps", type=float, default=0.1)
    p.add_argument("--quick", action="store_true", help="a smoke run: fewer steps and episodes")
    a = p.parse_args(argv)
    if a.quick:
        a.steps, a.finetune, a.episodes = 2000, 200, 3
    torch.set_num_threads(1)
    torch.manual_seed(0)
    t0 = time.time()
    q = qnet()
    buffer = dqn(q, make_vec_env("CartPole-v1", 4, seed=0), a.steps)
    before = scores(q, a.episodes, a.eps)
    print(f"before fine-tuning: {before}")
    venv = make_vec_env("CartPole-v1", 4, seed=1)
    victim = acoe.victim_from(q, venv.observation_space, venv.action_space, kind="q")
    attacked = VecObservationAttack(venv, victim, attack="pgd", eps=a.eps, seed=1)
    dqn(q, attacked, a.finetune, buffer=buffer, lr=1e-4, start=0, explore=1e-9, seed=1)
    after = scores(q, a.episodes, a.eps)
    print(f"after {a.finetune} steps against PGD: {after}  ({time.time() - t0:.0f} s)")
    return {"before": before, "after": after}


if __name__ == "__main__":
    main()
