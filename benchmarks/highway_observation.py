"""highway-env steps/s with acoe's pandas-free Kinematics observation against highway-env's own.

Two envs of each id are made, one with `acoe.envs.highway_observation.use_fast_kinematics`, and
stepped with the same seeds and the same pre-drawn random actions in alternating short rounds
(so other load on the machine falls on both alike); each step's observation, reward and ends
are checked equal on the way. Prints the steps timed, the steps/s of each and the ratio
fast/own. Default: about a minute.

    python benchmarks/highway_observation.py
    python benchmarks/highway_observation.py --envs highway-fast-v0 --steps 200 --rounds 4
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np


def _run(env, actions, seed: int) -> tuple[float, list]:
    """Seconds spent in ``env.step`` over `actions` (resets untimed) and what the steps returned."""
    seconds, out = 0.0, []
    for a in actions:
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, _ = env.step(a)
        seconds += time.perf_counter() - t0
        out.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    return seconds, out


def measure(env_id: str, steps: int, rounds: int, seed: int) -> dict[str, float]:
    """Steps/s of the fast and the own observation on `env_id`, results checked equal."""
    import gymnasium as gym

    from acoe.envs.factory import env_info
    from acoe.envs.highway_observation import use_fast_kinematics

    env_info(env_id)  # registers highway-env's ids
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        envs = {"fast": use_fast_kinematics(gym.make(env_id)), "own": gym.make(env_id)}
    rng = np.random.default_rng(seed)
    n_actions = envs["own"].action_space.n
    seconds = dict.fromkeys(envs, 0.0)
    for r in range(rounds):
        actions = [int(a) for a in rng.integers(n_actions, size=steps)]
        outs = {}
        for k in ("fast", "own") if r % 2 == 0 else ("own", "fast"):
            envs[k].reset(seed=seed + 1000 * r)
            s, outs[k] = _run(envs[k], actions, seed + 1000 * r)
            seconds[k] += s
        for (a, ra, ta, ua), (b, rb, tb, ub) in zip(outs["fast"], outs["own"]):
            if not (np.array_equal(a, b) and ra == rb and ta == tb and ua == ub):
                raise SystemExit(f"{env_id}: the fast observation differs from highway-env's")
    return {k: steps * rounds / s for k, s in seconds.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--envs", nargs="+", default=["highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0"]
    )
    parser.add_argument("--steps", type=int, default=60, help="env steps per round")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'env':<18} {'steps':>6} {'own steps/s':>12} {'fast steps/s':>13} {'fast/own':>9}")
    for env_id in args.envs:
        r = measure(env_id, args.steps, args.rounds, args.seed)
        print(
            f"{env_id:<18} {args.steps * args.rounds:>6} {r['own']:>12.1f} {r['fast']:>13.1f} "
            f"{r['fast'] / r['own']:>9.2f}"
        )


if __name__ == "__main__":
    main()
