"""Wall time of `acoe train` against plain stable-baselines3 PPO with the same settings.

With ``--against ALGO`` (e.g. a3b-ppo) it instead times `acoe train --algo ALGO` against
`acoe train --algo BASE` (``--base``, default ppo; dqn for a DQN method) on ``--env`` (default
Hopper-v5) with each method's preset, and splits what the method adds: the belief batch
(`belief_seconds` of its stats.csv) and the rest of its parts (`seconds` − beliefs), each as a
share of the base method's time per iteration.

Each run's CPU time (user + system, of the process and its children) is printed beside its wall
time, and the CPU-time ratio beside the wall-time one: run with ``OMP_NUM_THREADS=1`` on a shared
machine, where other load stretches wall times but hardly the CPU time a run needs.

Both run as fresh processes (imports included), alternating, on Hopper-v5 with the MuJoCo
preset (2,048-step rollouts, 10 epochs, 32 minibatches, normalized observations and rewards,
64-64 tanh networks, annealed learning rate). Prints each time and the ratio acoe / SB3
(target ≤ 1.05: the acoe layer — progress bar, curve, checkpoints, database — adds nothing
measurable). Against a δ-PPO algorithm it also prints the C-ACoE step's share of each δ-PPO
run's wall time (the `seconds` of its stats.csv), a ratio that other load on the machine between
runs cannot skew.

    python benchmarks/train_overhead.py --steps 40960 --repeats 3
    python benchmarks/train_overhead.py --against a3b-ppo --steps 20480 --repeats 2
    OMP_NUM_THREADS=1 python benchmarks/train_overhead.py --against a3b-ppo --method-set profile=official \
        --steps 10240 --short 2048 --repeats 3
    python benchmarks/train_overhead.py --env CartPole-v1 --base dqn --against a3b-dqn --steps 20000 --repeats 2
    python benchmarks/train_overhead.py --env ALE/Pong-v5 --base dqn --against a3b-dqn --steps 3000 --repeats 1 \
        --set learning_starts=1000
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PLAIN_SB3 = r"""
import sys, gymnasium as gym, torch.nn as nn
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
steps, seed, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
venv = DummyVecEnv([lambda: Monitor(gym.make("Hopper-v5"))])
venv.seed(seed)
venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=0.99)
model = PPO("MlpPolicy", venv, learning_rate=lambda p: 3e-4 * p, n_steps=2048, batch_size=64,
            n_epochs=10, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, vf_coef=0.5,
            max_grad_norm=0.5, policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64]),
            activation_fn=nn.Tanh), tensorboard_log=out + "/tb", seed=seed, device="cpu", verbose=0)
model.learn(steps)
model.save(out + "/model.zip")
venv.save(out + "/vecnormalize.pkl")
"""


def timed(cmd: list[str]) -> tuple[float, float]:
    """(wall seconds, CPU seconds: user + system) of one run of `cmd`."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40_960)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--against", help="an acoe algorithm to time against acoe's --base (instead of plain SB3)")
    ap.add_argument("--base", default="ppo", help="the method --against is compared with (ppo or dqn)")
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument(
        "--set", action="append", default=[], help="config override for both methods, e.g. learning_starts=500"
    )
    ap.add_argument(
        "--method-set",
        action="append",
        default=[],
        help="config override for the --against method only, e.g. profile=official",
    )
    ap.add_argument(
        "--short",
        type=int,
        default=0,
        help="with --against, also run both for this many steps (e.g. 2048, one rollout) and print "
        "the CPU-time ratio of the differences: the cost per step without start-up",
    )
    args = ap.parse_args()
    if not args.against and (args.env != "Hopper-v5" or args.base != "ppo"):
        ap.error("the plain-SB3 comparison is PPO on Hopper-v5; use --against for other envs and bases")
    acoe_cli = [sys.executable, "-m", "acoe.cli"]
    other = args.against or "sb3"
    times: dict[str, list[float]] = {"acoe": [], other: []}
    cpu: dict[str, list[float]] = {"acoe": [], other: []}
    short_cpu: dict[str, list[float]] = {"acoe": [], other: []}
    shares: list[float] = []
    belief_shares: list[float] = []
    iterations: list[int] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            order = ("acoe", other) if r % 2 == 0 else (other, "acoe")
            for which in order:
                out = Path(tmp) / f"{which}-{r}"

                def command(steps: int, out: Path) -> list[str]:
                    algo = args.base if which == "acoe" else which
                    cmd = acoe_cli + [
                        "train",
                        "--env",
                        args.env,
                        "--algo",
                        algo,
                        "--seed",
                        str(args.seed),
                        "--steps",
                        str(steps),
                        "--out",
                        str(out),
                        "--device",
                        "cpu",
                        "--db",
                        str(Path(tmp) / "bench.db"),
                        "--no-progress",
                    ]
                    cmd += [f"--set={kv}" for kv in args.set]
                    return cmd + ([f"--set={kv}" for kv in args.method_set] if which != "acoe" else [])

                if which != "sb3":
                    cmd = command(args.steps, out)
                    if args.short and args.against:
                        short_cpu[which].append(timed(command(args.short, Path(tmp) / f"{which}-{r}-short"))[1])
                else:
                    out.mkdir()
                    cmd = [sys.executable, "-c", PLAIN_SB3, str(args.steps), str(args.seed), str(out)]
                t, c = timed(cmd)
                times[which].append(t)
                cpu[which].append(c)
                extra = ""
                if which == other and (out / "stats.csv").exists():  # the wall time the method's parts added
                    with open(out / "stats.csv") as fh:
                        rows = list(csv.DictReader(fh))
                    added = sum(float(row["seconds"]) for row in rows)
                    beliefs = sum(float(row.get("belief_seconds") or 0) for row in rows)
                    shares.append(added / t)
                    belief_shares.append(beliefs / t)
                    iterations.append(len(rows))
                    extra = f", of which its parts {added:.2f} s (beliefs {beliefs:.2f} s)"
                load = "/".join(f"{v:.2f}" for v in os.getloadavg())
                print(
                    f"repeat {r} {which:>8}: {t:7.2f} s, CPU {c:7.2f} s  ({args.steps / t:,.0f} steps/s{extra}; "
                    f"load {load})",
                    flush=True,
                )
    a, b = statistics.median(times["acoe"]), statistics.median(times[other])
    if args.against:
        ca, cb = statistics.median(cpu["acoe"]), statistics.median(cpu[other])
        print(
            f"\n{args.env}, {args.steps} steps, median of {args.repeats}: acoe {args.base} {a:.2f} s, "
            f"acoe {other} {b:.2f} s, ratio {other}/{args.base} = {b / a:.3f}; CPU time {ca:.2f} s and "
            f"{cb:.2f} s, ratio {cb / ca:.3f} (less sensitive to other load on the machine with one thread)"
        )
        if short_cpu["acoe"]:  # start-up and the first rollout cancel in the differences
            da = statistics.median(x - y for x, y in zip(cpu["acoe"], short_cpu["acoe"]))
            db = statistics.median(x - y for x, y in zip(cpu[other], short_cpu[other]))
            print(
                f"CPU time of steps {args.short}–{args.steps} (each run less its {args.short}-step twin): "
                f"{args.base} {da:.2f} s, {other} {db:.2f} s, ratio {other}/{args.base} = {db / da:.3f}"
            )
        if shares:  # the same ratio from inside each run: immune to the machine's drift between runs
            share, bshare = statistics.median(shares), statistics.median(belief_shares)
            print(
                f"within the {other} runs: its parts are {share:.1%} of the wall time (beliefs {bshare:.1%}, "
                f"the rest {share - bshare:.1%}), so {other}/{args.base} ≈ {1 / (1 - share):.3f}; "
                f"the rest is {(share - bshare) / (1 - share):.1%} of a {args.base} iteration"
            )
    else:
        print(
            f"\nHopper-v5 PPO, {args.steps} steps, median of {args.repeats}: acoe {a:.2f} s, "
            f"plain SB3 {b:.2f} s, ratio acoe/SB3 = {a / b:.3f} (target ≤ 1.05)"
        )


if __name__ == "__main__":
    main()
