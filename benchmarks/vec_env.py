"""Env steps per second of ``vec_env: subproc`` against ``vec_env: dummy``.

For each env and number of parallel envs, both vectorized envs are built as training builds
them (``acoe.envs.factory.make_vec_env``, with the family's observation normalization), warmed up
(reset and a few steps, not timed), then stepped with the same pre-drawn random actions,
alternating dummy and subproc in short rounds so that other load on the machine falls on both
alike. Episode resets inside the timed steps count, as they do in training. Prints the env
steps timed per vec_env, the env steps/s (vector steps × n_envs / second) of each and the ratio
subproc/dummy. Default: about a minute.

    python benchmarks/vec_env.py
    python benchmarks/vec_env.py --envs highway-fast-v0 --n-envs 2 4 8 --steps 300 --rounds 3
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

#: vector steps per round, per env: highway-env steps at about 60/s on one core, MuJoCo at thousands
DEFAULT_STEPS = {"highway-fast-v0": 60, "Hopper-v5": 1500}


def _actions(venv, n_envs: int, steps: int, seed: int) -> list[np.ndarray]:
    space = venv.action_space
    space.seed(seed)
    return [np.stack([space.sample() for _ in range(n_envs)]) for _ in range(steps)]


def _time_steps(venv, actions: list[np.ndarray]) -> float:
    t0 = time.perf_counter()
    for a in actions:
        venv.step(a)
    return time.perf_counter() - t0


def measure(env_id: str, n_envs: int, steps: int, rounds: int, warmup: int, seed: int) -> dict[str, float]:
    """Env steps/s of each vec_env (``dummy``, ``subproc``) over `rounds` alternating rounds."""
    from acoe.envs.factory import env_info, make_vec_env

    normalize = env_info(env_id).family in ("mujoco", "highway")
    venvs = {
        k: make_vec_env(
            env_id,
            n_envs=n_envs,
            seed=seed,
            training=True,
            normalize_obs=normalize,
            normalize_reward=normalize,
            vec_env=k,
        )
        for k in ("dummy", "subproc")
    }
    try:
        actions = _actions(venvs["dummy"], n_envs, warmup + steps * rounds, seed)
        seconds = dict.fromkeys(venvs, 0.0)
        for venv in venvs.values():  # warm-up: first reset and steps (imports, caches) untimed
            venv.reset()
            _time_steps(venv, actions[:warmup])
        for r in range(rounds):
            chunk = actions[warmup + r * steps : warmup + (r + 1) * steps]
            for k in ("dummy", "subproc") if r % 2 == 0 else ("subproc", "dummy"):
                seconds[k] += _time_steps(venvs[k], chunk)
        return {k: steps * rounds * n_envs / s for k, s in seconds.items()}
    finally:
        for venv in venvs.values():
            venv.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=list(DEFAULT_STEPS))
    ap.add_argument("--n-envs", nargs="+", type=int, default=[2, 4])
    ap.add_argument("--steps", type=int, help="vector steps per round (default: per env, see DEFAULT_STEPS)")
    ap.add_argument("--rounds", type=int, default=2, help="alternating timed rounds per vec_env")
    ap.add_argument("--warmup", type=int, default=5, help="untimed vector steps after the first reset")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPU cores; env steps/s (vector steps × n_envs per second)\n")
    print(f"{'env':18s} {'n_envs':>6s} {'timed':>6s} {'dummy':>10s} {'subproc':>10s} {'subproc/dummy':>14s}")
    for env_id in args.envs:
        steps = args.steps or DEFAULT_STEPS.get(env_id, 500)
        for n in args.n_envs:
            rate = measure(env_id, n, steps, args.rounds, args.warmup, args.seed)
            print(
                f"{env_id:18s} {n:6d} {steps * args.rounds * n:6d} {rate['dummy']:10,.0f} "
                f"{rate['subproc']:10,.0f} {rate['subproc'] / rate['dummy']:13.2f}×",
                flush=True,
            )


if __name__ == "__main__":
    main()
