"""What the lean path saves: `acoe train` with SB3's per-step copies and checks, and without.

The lean path (`acoe.envs.vec_fast` and `acoe.core.lean`: no deep copies of observations and
infos, one-row statistics without numpy's reductions, Adam's foreach form, no distribution
argument checks) is on by default and changes no bit. This script trains each method both ways
in fresh processes, alternating (lean, reference, lean, ...), on one torch thread, and prints
per run the training time split into rollout and update (the learner's own ``time/*`` totals
of stats.csv: start-up excluded), the CPU time, and a digest of the final policy parameters,
then the medians and the ratio lean / reference of each. The digests of the two paths must be
equal; the script says so, or exits 1.

    python benchmarks/lean_path.py
    python benchmarks/lean_path.py --methods ppo,a3b-ppo --steps 20480 --repeats 3
    python benchmarks/lean_path.py --env CartPole-v1 --methods dqn --steps 20000
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

RUN = r"""
import hashlib, json, sys, csv
import torch
from acoe.core import lean
from acoe.core.threads import use_threads
from acoe.envs import vec_fast
from acoe.runs.config import resolve_config
from acoe.runs.training import train
env, algo, steps, out, use_lean = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5] == "1"
vec_fast.enabled = lean.enabled = use_lean
use_threads(1)
model = train(resolve_config(env, algo, extra={"steps": steps, "seed": 0}), out, progress=False).agent.model
digest = hashlib.sha256(b"".join(p.detach().numpy().tobytes() for p in model.policy.parameters())).hexdigest()
rows = list(csv.DictReader(open(out + "/stats.csv")))
last = rows[-1]
print(json.dumps({k: float(last["time/" + k + "_seconds"]) for k in ("rollout", "update", "cpu", "wall")} | {"digest": digest[:16]}))
"""


def run_once(env: str, algo: str, steps: int, use_lean: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        environ = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        res = subprocess.run(
            [sys.executable, "-c", RUN, env, algo, str(steps), tmp + "/run", "1" if use_lean else "0"],
            capture_output=True,
            text=True,
            env=environ,
        )
        if res.returncode != 0:
            sys.exit(f"{algo} ({'lean' if use_lean else 'reference'}) failed:\n{res.stderr[-2000:]}")
        return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="Hopper-v5")
    ap.add_argument("--methods", default="ppo,a2b-ppo,a3b-ppo", help="comma-separated registry names")
    ap.add_argument("--steps", type=int, default=20480)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f}; {args.env}, {args.steps} steps a run, one torch thread")
    same = True
    for algo in args.methods.split(","):
        runs: dict[bool, list[dict]] = {True: [], False: []}
        for _ in range(args.repeats):
            for use_lean in (True, False):
                r = run_once(args.env, algo, args.steps, use_lean)
                runs[use_lean].append(r)
                print(
                    f"  {algo:10s} {'lean' if use_lean else 'reference':9s} rollout {r['rollout']:7.2f} s  "
                    f"update {r['update']:7.2f} s  cpu {r['cpu']:7.2f} s  wall {r['wall']:7.2f} s  params {r['digest']}",
                    flush=True,
                )
        digests = {r["digest"] for rs in runs.values() for r in rs}
        same &= len(digests) == 1
        med = {
            k: {p: statistics.median(r[k] for r in runs[p]) for p in runs} for k in ("rollout", "update", "cpu", "wall")
        }
        print(
            f"{algo}: median lean / reference — "
            + ", ".join(
                f"{k} {med[k][True]:.2f} / {med[k][False]:.2f} s = {med[k][True] / med[k][False]:.3f}" for k in med
            )
            + f"; same parameters: {'yes' if len(digests) == 1 else 'NO'}"
        )
    print(f"load average at end: {os.getloadavg()[0]:.2f}")
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
