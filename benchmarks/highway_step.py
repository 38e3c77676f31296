"""Env steps/s of acoe's highway envs against stock highway-env, one process, random actions.

For each id three envs are made: stock highway-env (``gymnasium.make``), the same with only
acoe's Kinematics observation (`acoe.envs.highway_observation.use_fast_kinematics`), and acoe's (that
plus `acoe.envs.highway_fast.use_fast_highway`, as `acoe.envs.factory` makes it). They are stepped with the
same seeds and the same pre-drawn random actions in short rounds whose order rotates (so that
other load on the machine falls on all alike); every step's observation, reward and ends are
checked equal on the way. Prints the load average, then per env the steps timed, the steps/s of
each (resets timed apart), the ratio acoe/stock of the totals with the median of the per-round
ratios, acoe/obs (what the simulation path adds on top of the observation) and the mean reset
time of stock and acoe. Default: a few minutes on a loaded
2-core machine.

    python benchmarks/highway_step.py
    python benchmarks/highway_step.py --envs highway-fast-v0 --steps 100 --rounds 4
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import numpy as np


def _run(env, actions, seed: int) -> tuple[float, list, float, int]:
    """Seconds spent in ``env.step`` over `actions`, what the steps returned, and the seconds
    and number of the resets (the first one included), timed apart."""
    t0 = time.perf_counter()
    env.reset(seed=seed)
    reset_seconds, resets = time.perf_counter() - t0, 1
    seconds, out = 0.0, []
    for a in actions:
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, _ = env.step(a)
        seconds += time.perf_counter() - t0
        out.append((obs, reward, terminated, truncated))
        if terminated or truncated:
            seed += 1
            t0 = time.perf_counter()
            env.reset(seed=seed)
            reset_seconds += time.perf_counter() - t0
            resets += 1
    return seconds, out, reset_seconds, resets


def make_envs(env_id: str) -> dict:
    """``{"stock": highway-env's own, "obs": with acoe's observation, "acoe": as acoe makes it}``."""
    import gymnasium as gym

    from acoe.envs.factory import env_info
    from acoe.envs.highway_fast import use_fast_highway
    from acoe.envs.highway_observation import use_fast_kinematics

    env_info(env_id)  # registers highway-env's ids
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {
            "stock": gym.make(env_id),
            "obs": use_fast_kinematics(gym.make(env_id)),
            "acoe": use_fast_highway(use_fast_kinematics(gym.make(env_id))),
        }


def measure(env_id: str, steps: int, rounds: int, seed: int) -> dict:
    """Steps/s of acoe's and stock `env_id`, per-round ratios, results checked equal."""
    envs = make_envs(env_id)
    names = list(envs)
    rng = np.random.default_rng(seed)
    n_actions = envs["stock"].action_space.n
    seconds, reset_seconds = dict.fromkeys(envs, 0.0), dict.fromkeys(envs, 0.0)
    ratios, resets = [], 0
    for r in range(rounds):
        actions = [int(a) for a in rng.integers(n_actions, size=steps)]
        outs, took = {}, {}
        for k in names[r % 3 :] + names[: r % 3]:
            took[k], outs[k], reset_took, resets_k = _run(envs[k], actions, seed + 1000 * r)
            seconds[k] += took[k]
            reset_seconds[k] += reset_took
        resets += resets_k
        ratios.append(took["stock"] / took["acoe"])
        for other in ("obs", "acoe"):
            for (a, ra, ta, ua), (b, rb, tb, ub) in zip(outs[other], outs["stock"]):
                if not (np.array_equal(a, b) and ra == rb and ta == tb and ua == ub):
                    raise SystemExit(f"{env_id}: the {other} env differs from highway-env's")
    out = {k: steps * rounds / seconds[k] for k in names}
    out["median_ratio"] = statistics.median(ratios)
    out["reset_ms"] = {k: 1000 * reset_seconds[k] / resets for k in names}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--envs", nargs="+", default=["highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0"]
    )
    parser.add_argument("--steps", type=int, default=40, help="env steps per round")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(
        f"{'env':<18} {'steps':>6} {'stock steps/s':>14} {'obs steps/s':>12} {'acoe steps/s':>13} "
        f"{'acoe/stock':>11} {'median/round':>13} {'acoe/obs':>9} {'reset ms stock/acoe':>20}"
    )
    for env_id in args.envs:
        r = measure(env_id, args.steps, args.rounds, args.seed)
        print(
            f"{env_id:<18} {args.steps * args.rounds:>6} {r['stock']:>14.1f} {r['obs']:>12.1f} "
            f"{r['acoe']:>13.1f} {r['acoe'] / r['stock']:>11.2f} {r['median_ratio']:>13.2f} "
            f"{r['acoe'] / r['obs']:>9.2f} {r['reset_ms']['stock']:>12.1f} /{r['reset_ms']['acoe']:>6.1f}",
            flush=True,
        )
    print("load average (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))


if __name__ == "__main__":
    main()
