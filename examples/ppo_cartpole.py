"""A CleanRL-style PPO agent in plain PyTorch, evaluated under attack and fine-tuned against PGD.

1. Train a small PPO actor-critic on CartPole-v1 (a few thousand steps).
2. Evaluate it clean, under MAD and under the worst of the standard suite (`acoe.evaluate_under_attack`).
3. Fine-tune it a few hundred steps (lr 1e-4) on observations attacked by PGD (`VectorObservationAttack`),
   then evaluate again. Prints one line per stage; ``--quick`` shortens everything.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

import acoe
from acoe.wrappers import VectorObservationAttack


class ActorCritic(nn.Module):
    def __init__(self, n_obs: int, n_actions: int):
        super().__init__()
        self.actor = nn.Sequential(
            nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, n_actions)
        )
        self.critic = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1))

    def forward(self, x):  # logits: what acoe attacks
        return self.actor(x)


def ppo(agent, envs, steps, n_steps=128, epochs=4, minibatch=128, lr=2.5e-4, gamma=0.99, lam=0.95, seed=0):
    """PPO with GAE and a clipped objective on gymnasium vector `envs` (next-step autoreset)."""
    opt = torch.optim.Adam(agent.parameters(), lr=lr, eps=1e-5)
    n = envs.num_envs
    obs, _ = envs.reset(seed=seed)
    done = np.zeros(n, dtype=bool)
    for _ in range(max(steps // (n_steps * n), 1)):
        buf = {k: [] for k in ("obs", "act", "logp", "rew", "val", "done")}
        for _ in range(n_steps):
            x = torch.as_tensor(obs, dtype=torch.float32)
            with torch.no_grad():
                dist = torch.distributions.Categorical(logits=agent(x))
                act = dist.sample()
                val = agent.critic(x).squeeze(-1)
            buf["obs"].append(x), buf["act"].append(act), buf["logp"].append(dist.log_prob(act))
            buf["val"].append(val), buf["done"].append(torch.as_tensor(done, dtype=torch.float32))
            obs, rew, term, trunc, _ = envs.step(act.numpy())
            buf["rew"].append(torch.as_tensor(rew * ~done, dtype=torch.float32))  # no reward on the reset step
            done = np.logical_or(term, trunc)
        with torch.no_grad():
            nxt = agent.critic(torch.as_tensor(obs, dtype=torch.float32)).squeeze(-1)
        b = {k: torch.stack(v) for k, v in buf.items()}
        adv = torch.zeros_like(b["rew"])
        last = torch.zeros(n)
        for t in reversed(range(n_steps)):
            v_next = nxt if t == n_steps - 1 else b["val"][t + 1]
            ends = torch.as_tensor(done, dtype=torch.float32) if t == n_steps - 1 else b["done"][t + 1]
            delta = b["rew"][t] + gamma * v_next * (1 - ends) - b["val"][t]
            last = delta + gamma * lam * (1 - ends) * last
            adv[t] = last
        ret = adv + b["val"]
        flat = {k: v.reshape(n_steps * n, *v.shape[2:]) for k, v in {**b, "adv": adv, "ret": ret}.items()}
        for _ in range(epochs):
            for idx in torch.randperm(n_steps * n).split(minibatch):
                dist = torch.distributions.Categorical(logits=agent(flat["obs"][idx]))
                ratio = (dist.log_prob(flat["act"][idx]) - flat["logp"][idx]).exp()
                a = flat["adv"][idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = -torch.min(ratio * a, ratio.clamp(0.8, 1.2) * a).mean()
                vf = ((agent.critic(flat["obs"][idx]).squeeze(-1) - flat["ret"][idx]) ** 2).mean()
                loss = pg + 0.5 * vf - 0.01 * dist.entropy().mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                opt.step()


def scores(agent, episodes, eps):
    out = acoe.evaluate_under_attack(
        agent,
        "CartPole-v1",
        attacks=["none", "mad", "worst"],
        episodes=episodes,
        eps=eps,
        n_envs=episodes,
        kind="categorical",
        value=lambda x: agent.critic(x),
    )
    return {r["attack"]: r["mean_return"] for r in out["rows"]}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=8192)
    p.add_argument("--finetune", type=int, default=512)
    p.add_argument("--episodes", type=int, default=5)
    p.add_argument("--eps", type=float, default=0.1)
    p.add_argument("--quick", action="store_true", help="a smoke run: fewer steps and episodes")
    a = p.parse_args(argv)
    if a.quick:
        a.steps, a.finetune, a.episodes = 2048, 256, 3
    torch.set_num_threads(1)
    torch.manual_seed(0)
    t0 = time.time()
    agent = ActorCritic(4, 2)
    ppo(agent, gym.make_vec("CartPole-v1", 4), a.steps)
    before = scores(agent, a.episodes, a.eps)
    print(f"before fine-tuning: {before}")
    envs = gym.make_vec("CartPole-v1", 4)
    space = envs.single_observation_space, envs.single_action_space
    victim = acoe.victim_from(agent, *space, kind="categorical", value=lambda x: agent.critic(x))
    ppo(agent, VectorObservationAttack(envs, victim, attack="pgd", eps=a.eps, seed=1), a.finetune, lr=1e-4, seed=1)
    after = scores(agent, a.episodes, a.eps)
    print(f"after {a.finetune} steps against PGD: {after}  ({time.time() - t0:.0f} s)")
    return {"before": before, "after": after}


if __name__ == "__main__":
    main()
