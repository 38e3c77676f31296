"""How much a DQN-family run's Q depends on the state: a collapse check.

For each run directory, prints the mean of Q and its spread over states (the std over states,
averaged over the actions) on a fixed set of states from random-action episodes of the run's env
(classic-control envs with vector observations). A Q that has collapsed to a state-independent
constant (e.g. WocaR-DQN's approach-1 IBP term on CartPole, `docs/results.md`) shows a spread near 0
next to a natural run's tens.

    python benchmarks/q_spread.py results/bench/baselines-cartpole/cartpole-v1_*dqn_s0_* \
        [--episodes 30 --seed 0]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from acoe.runs.agent import Agent


def random_states(env_id: str, episodes: int, seed: int, max_len: int = 200) -> torch.Tensor:
    """``[N, obs_dim]`` observations of `episodes` random-action episodes (at most `max_len` steps)."""
    env, rng, states = gym.make(env_id), np.random.default_rng(seed), []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        for _ in range(max_len):
            states.append(obs)
            obs, _, terminated, truncated, _ = env.step(int(rng.integers(env.action_space.n)))
            if terminated or truncated:
                break
    return torch.as_tensor(np.asarray(states), dtype=torch.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="DQN-family run directories (one env)")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    agents = [(path, Agent.from_run(path, device="cpu")) for path in args.runs]
    envs = {a.config.env for _, a in agents}
    if len(envs) != 1:
        raise SystemExit(f"q_spread: the runs are on several envs ({', '.join(sorted(envs))}); give one env's runs")
    states = random_states(envs.pop(), args.episodes, args.seed)
    print(f"{len(states)} states from {args.episodes} random-action episodes (seed {args.seed})")
    print(f"{'run':<50} {'algo':<12} {'mean Q':>8} {'Q spread over states':>21}")
    for path, agent in agents:
        with torch.no_grad():
            q = agent.model.q_net(states)
        print(
            f"{str(path).rstrip('/').split('/')[-1]:<50} {agent.config.algo:<12} {float(q.mean()):8.1f} "
            f"{float(q.std(0).mean()):21.2f}"
        )


if __name__ == "__main__":
    main()
