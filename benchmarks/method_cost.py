"""Where the time goes, per method: every registered method timed against its base at equal steps.

Each case trains its base (ppo, ppo-lstm or dqn) and the method on the same env, seed and steps,
as fresh `acoe train` processes on one torch thread, interleaved (base, method, base, method, …)
for ``--repeats`` rounds. PPO-family methods run on Hopper-v5 (highway-fast-v0 for those that
accept only discrete actions), LSTM methods against ppo-lstm, DQN-family methods on CartPole-v1.

Steady state: every ramp is set (``--set``) so the method is at full strength from step 0 — ε
ramps start at 0 with length 0, warm-ups 0, weight schedules ``constant`` — and DQN runs explore
at their final ε from the start and learn from step 256 (targets updated as in the preset).
Start-up (imports, env and network construction, the first iteration) is excluded: the timed
window runs from the first stats.csv row at or after ``skip`` steps to the last row, using the
learner's running wall-time totals (``time/*_seconds``, `acoe.algorithms.base`), so it holds
whole iterations only (PPO: rollouts 2..N). Protected-PPO trains a set of 2 members and is timed
over the second member only, PA-AD adversary training included, per victim env step.

Prints per case: the method's and the base's milliseconds per env step, their ratio (median
over repeats of each), the registry's `cost` today, and the split of the method's window into
rollout (env stepping, policy forward, callbacks), its learner's own update (epochs / gradient
steps, the backward pass of the parts' loss terms included) and each part's hooks (with the
sub-timings parts log, e.g. ``belief_seconds``); the base's rollout and update are shown beside.
The 1-minute load average is printed with every run and at the end of each case.

    python benchmarks/method_cost.py --family ppo --repeats 3 --markdown
    python benchmarks/method_cost.py --family dqn --repeats 3 --markdown
    python benchmarks/method_cost.py --methods radial-ppo,sa-ppo:solver=convex --steps 8192 --repeats 1

``name:key=value:key=value`` times a variant (e.g. ``a3b-ppo:profile=reference``). Methods not
timed (a curriculum driver, wrapping a finished run) are listed with the reason.
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HOPPER, HIGHWAY, CARTPOLE = "Hopper-v5", "highway-fast-v0", "CartPole-v1"
PPO_STEPS, PROTECTED_STEPS, DQN_STEPS, HIGHWAY_STEPS = 6144, 8192, 6144, 1536

#: settings that put each method at full strength from its first step (its ramps' keys)
FULL_STRENGTH = {
    "radial-ppo": {"radial_start": 0, "radial_length": 0},
    "a2b-ppo": {"lambda_warmup": 0, "smoothness_warmup": 0},
    "a3b-ppo": {"lambda_warmup": 0, "smoothness_warmup": 0},
    "a2b-lstm-ppo": {"lambda_warmup": 0, "smoothness_warmup": 0},
    "a3b-lstm-ppo": {"lambda_warmup": 0, "smoothness_warmup": 0},
    "sa-ppo": {"sa_warmup": 0},
    "protected-ppo": {"sa_warmup": 0, "policies": 2},
    "rad-ppo": {"sa_warmup": 0, "rad_schedule": "constant"},
    "wocar-ppo": {"sa_warmup": 0, "q_schedule": "constant"},
    "radial-dqn": {"radial_start": 0, "radial_length": 0},
    "at-dqn": {"radial_start": 0, "radial_length": 0},
    "car-dqn": {"car_start": 0, "car_length": 0},
    "sa-dqn": {"sa_start": 0, "sa_length": 0},
    "wocar-dqn": {"wocar_start": 0, "wocar_length": 0},
}
#: DQN runs: final exploration from the start, learning from the first train_freq (256) steps
DQN_STEADY = {"learning_starts": 256, "exploration_initial_eps": 0.04, "exploration_final_eps": 0.04}
DQN_SKIP = 1024  # the window starts after 3 train calls
#: variants timed with --variants (settings the registry's cost depends on). The convex solver's
#: costly state is the ramp itself: its CROWN-IBP pass runs while the IBP share β < 1, i.e. while ε
#: ramps (0.75 of the run by default), so it is timed with the ramp over the whole run.
VARIANTS = ("sa-ppo:solver=convex:sa_warmup=1", "a3b-ppo:profile=reference", "a3b-ppo:profile=official")
NOT_TIMED = {
    "bcl-dqn": "a curriculum driver: trains bcl_phases × bcl_runs RADIAL-DQN (or AT-DQN) runs and scores each "
    "by attacked episodes, so its cost is set by the curriculum's shape, not a per-step overhead; "
    "its learner's per-step cost is radial-dqn's (at-dqn's with bcl_attack=rifgsm)",
    "carrl --from RUN": "wraps a finished dqn run without training (nothing to time per step); `acoe train "
    "--algo carrl` from scratch trains plain DQN and is timed",
    "carrl-ppo --from RUN": "wraps a finished ppo run without training; training carrl-ppo from scratch is timed",
}


@dataclass
class Case:
    """One method against its base: `sets` for both runs, `method_sets` for the method only."""

    name: str  # the method, or ``method:key=value…`` for a variant
    algo: str
    base: str
    env: str
    steps: int
    skip: int
    sets: dict = field(default_factory=dict)
    method_sets: dict = field(default_factory=dict)
    cost: float = 1.0
    primary: str = ""  # the part whose stats.csv columns are unprefixed (its sub-timings)


@dataclass
class Split:
    """Seconds spent over a stats.csv window of `steps` env steps: `wall` in all, `rollout`,
    `update` (the learner's own), `parts` per part prefix, `sub` the parts' own sub-timings."""

    steps: int
    wall: float
    cpu: float
    rollout: float
    update: float
    parts: dict[str, float]
    sub: dict[str, float]

    def per_step(self, seconds: float) -> float:
        return seconds / self.steps


def read_stats(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def window_split(rows: list[dict[str, str]], skip: int) -> Split:
    """The split of the steps from the first row at or after `skip` steps to the last row, from the
    running totals ``time/{rollout,update,wall,<prefix>}_seconds`` (their difference) and the
    per-update sub-timings (any other column ending in ``_seconds`` but `seconds` itself: their
    sum over the rows after the first)."""
    rows = [r for r in rows if r.get("time/wall_seconds")]
    start = next((i for i, r in enumerate(rows) if int(r["step"]) >= skip), None)
    if start is None or start == len(rows) - 1:
        raise ValueError(f"stats.csv has no two rows at or after step {skip} (rows: {len(rows)})")
    a, b = rows[start], rows[-1]

    def delta(key: str) -> float:
        return float(b[key]) - float(a[key])

    parts = {
        k[len("time/") : -len("_seconds")]: delta(k)
        for k in b
        if k.startswith("time/")
        and k.endswith("_seconds")
        and k not in ("time/rollout_seconds", "time/update_seconds", "time/wall_seconds", "time/cpu_seconds")
    }
    sub = {
        k: sum(float(r[k] or 0) for r in rows[start + 1 :])
        for k in b
        if k.endswith("_seconds") and not k.startswith("time/") and not k.endswith("/seconds")
    }
    return Split(
        int(b["step"]) - int(a["step"]),
        delta("time/wall_seconds"),
        delta("time/cpu_seconds"),
        delta("time/rollout_seconds"),
        delta("time/update_seconds"),
        parts,
        sub,
    )


def median_split(splits: list[Split]) -> Split:
    """Componentwise median of per-step seconds, scaled back to the first split's steps."""
    n = splits[0].steps

    def med(get) -> float:
        return statistics.median(get(s) / s.steps for s in splits) * n

    keys = splits[0].parts.keys()
    subs = splits[0].sub.keys()
    return Split(
        n,
        med(lambda s: s.wall),
        med(lambda s: s.cpu),
        med(lambda s: s.rollout),
        med(lambda s: s.update),
        {k: med(lambda s, k=k: s.parts.get(k, 0.0)) for k in keys},
        {k: med(lambda s, k=k: s.sub.get(k, 0.0)) for k in subs},
    )


def ratio(method: list[Split], base: list[Split], clock: str = "cpu") -> tuple[float, float]:
    """(median method s/step ÷ median base s/step, median of the paired per-repeat ratios), on the
    process's CPU time (`clock` cpu) or wall time (wall)."""
    m = [s.per_step(getattr(s, clock)) for s in method]
    b = [s.per_step(getattr(s, clock)) for s in base]
    return statistics.median(m) / statistics.median(b), statistics.median(x / y for x, y in zip(m, b))


def parse_method(text: str) -> tuple[str, dict]:
    """``name:key=value:key=value`` → (name, {key: value})."""
    name, *kvs = text.split(":")
    sets = {}
    for kv in kvs:
        key, sep, value = kv.partition("=")
        if not sep:
            raise ValueError(f"'{kv}' in '{text}' is not key=value")
        sets[key] = value
    return name, sets


def make_case(text: str, steps: int | None) -> Case:
    from acoe.algorithms.registry import get_algo

    algo, extra = parse_method(text)
    spec = get_algo(algo)
    hp = spec.params()
    for key, value in extra.items():  # the variant's settings for its cost (types as the defaults')
        default = getattr(hp, key)
        setattr(hp, key, type(default)(value) if not isinstance(default, bool) else value == "true")
    sets = {**FULL_STRENGTH.get(algo, {}), **extra}
    parts = spec.parts(hp)
    primary = spec.log_prefix or (parts[0].prefix if parts else "")
    if spec.base == "dqn":
        return Case(
            text,
            algo,
            "dqn",
            CARTPOLE,
            steps or DQN_STEPS,
            DQN_SKIP,
            dict(DQN_STEADY),
            sets,
            spec.cost_for(hp),
            primary,
        )
    continuous = "Box" in spec.action_spaces
    env = HOPPER if continuous else HIGHWAY
    n = steps or (PROTECTED_STEPS if algo == "protected-ppo" else PPO_STEPS if continuous else HIGHWAY_STEPS)
    rollout = 2048 if continuous else 512  # the mujoco and highway presets' n_steps (one env)
    skip = n // 2 if algo == "protected-ppo" else rollout  # Protected: its second member only
    return Case(text, algo, spec.base, env, n, skip, {}, sets, spec.cost_for(hp), primary)


def family_methods(family: str) -> list[str]:
    from acoe.algorithms.registry import methods

    names = []
    for name, spec in methods().items():
        if name in ("ppo", "dqn", "ppo-lstm") or spec.driver is not None:
            continue
        if family == "all" or (family == "dqn") == (spec.base == "dqn"):
            names.append(name)
    return names


def threads_flag(cli: list[str]) -> list[str]:
    """``--threads 1`` where `acoe train` has the option (else the env variables alone)."""
    out = subprocess.run(cli + ["train", "--help"], capture_output=True, text=True).stdout
    return ["--threads", "1"] if "--threads" in out else []


def run_one(cli: list[str], case: Case, algo: str, out: Path, db: Path, threads: list[str]) -> tuple[Split, float]:
    """Train `algo` for `case` into `out`; (its window split, its process wall time)."""
    sets = {**case.sets, **(case.method_sets if algo == case.algo else {})}
    cmd = cli + [
        "train",
        "--env",
        case.env,
        "--algo",
        algo,
        "--seed",
        "0",
        "--steps",
        str(case.steps),
        "--out",
        str(out),
        "--device",
        "cpu",
        "--db",
        str(db),
        "--no-progress",
        *threads,
    ]
    cmd += [f"--set={k}={v}" for k, v in sets.items()]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(
            (proc.stderr or proc.stdout).strip().splitlines()[-1]
            if (proc.stderr or proc.stdout)
            else f"exit {proc.returncode}"
        )
    return window_split(read_stats(out / "stats.csv"), case.skip), wall


@dataclass
class Result:
    case: Case
    method: list[Split]
    base: list[Split]
    load: float
    error: str = ""


def time_case(cli, case: Case, repeats: int, tmp: Path, threads: list[str]) -> Result:
    method, base = [], []
    for r in range(repeats):
        for which in (case.base, case.algo):
            out = tmp / f"{case.name.replace(':', '_').replace('=', '-')}-{which}-{r}"
            try:
                split, wall = run_one(cli, case, which, out, tmp / "bench.db", threads)
            except (RuntimeError, ValueError) as exc:
                print(f"  {case.name}: {which} failed: {exc}", flush=True)
                return Result(case, method, base, os.getloadavg()[0], f"{which}: {exc}")
            (base if which == case.base else method).append(split)
            print(
                f"  repeat {r} {which:>14}: {wall:6.1f} s process, window {split.steps} steps "
                f"{1e3 * split.per_step(split.wall):.3f} ms/step wall, {1e3 * split.per_step(split.cpu):.3f} CPU, load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
    return Result(case, method, base, os.getloadavg()[0])


def _ms(seconds: float, steps: int) -> str:
    return f"{1e3 * seconds / steps:.3f}"


def row(res: Result) -> list[str]:
    c = res.case
    if res.error:
        return [c.name, c.env, c.base, "—", "—", "failed", "", f"{c.cost:g}", res.error[:120]]
    m, b = median_split(res.method), median_split(res.base)
    r, paired = ratio(res.method, res.base, "cpu")
    rw, _ = ratio(res.method, res.base, "wall")
    n = m.steps
    parts = []
    for prefix, s in m.parts.items():
        subs = [
            f"{k.split('/')[-1].removesuffix('_seconds')} {_ms(v, n)}"
            for k, v in m.sub.items()
            if k.startswith(f"{prefix}/") or ("/" not in k and prefix == c.primary)
        ]
        parts.append(f"{prefix} {_ms(s, n)}" + (f" ({', '.join(subs)})" if subs else ""))
    other = m.wall - m.rollout - m.update - sum(m.parts.values())
    return [
        c.name,
        c.env,
        c.base,
        _ms(b.cpu, b.steps),
        _ms(m.cpu, n),
        f"{r:.2f} ({paired:.2f})",
        f"{rw:.2f}",
        f"{c.cost:g}",
        f"{_ms(m.rollout, n)} / {_ms(b.rollout, b.steps)}",
        f"{_ms(m.update, n)} / {_ms(b.update, b.steps)}",
        "; ".join(parts) or "—",
        _ms(other, n),
        f"{res.load:.2f}",
    ]


HEADER = [
    "method",
    "env",
    "base",
    "base CPU ms/step",
    "method CPU ms/step",
    "ratio CPU (paired)",
    "ratio wall",
    "cost now",
    "rollout wall ms/step (base's)",
    "update wall ms/step (base's)",
    "parts' hooks wall ms/step (sub-timings)",
    "other",
    "load",
]


def print_table(results: list[Result], markdown: bool) -> None:
    rows = [row(r) for r in results]
    for r in rows:  # a failed row has fewer cells
        r += [""] * (len(HEADER) - len(r))
    if markdown:
        print("| " + " | ".join(HEADER) + " |")
        print("|" + "---|" * len(HEADER))
        for r in rows:
            print("| " + " | ".join(r) + " |")
    else:
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(HEADER)]
        print("  ".join(h.ljust(w) for h, w in zip(HEADER, widths)))
        for r in rows:
            print("  ".join(x.ljust(w) for x, w in zip(r, widths)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", help="comma-separated methods (name or name:key=value…); default: the family's")
    ap.add_argument("--family", choices=("ppo", "dqn", "all"), default="all")
    ap.add_argument(
        "--steps",
        type=int,
        help=f"steps per run (default {PPO_STEPS} Hopper, {PROTECTED_STEPS} for "
        f"Protected, {HIGHWAY_STEPS} highway, {DQN_STEPS} CartPole)",
    )
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", action="store_true", help=f"also time {', '.join(VARIANTS)}")
    ap.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    args = ap.parse_args()
    names = args.methods.split(",") if args.methods else family_methods(args.family)
    if args.variants:
        names += [v for v in VARIANTS if args.family in ("ppo", "all")]
    cases = [make_case(n, args.steps) for n in names]
    cli = [sys.executable, "-m", "acoe.cli"]
    threads = threads_flag(cli)
    print(
        f"{len(cases)} cases, {args.repeats} repeats, one torch thread "
        f"({'--threads 1' if threads else 'OMP_NUM_THREADS=1'}), load {os.getloadavg()}",
        flush=True,
    )
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            print(
                f"{case.name} vs {case.base} on {case.env}, {case.steps} steps, window from step {case.skip}, "
                f"--set {case.method_sets}",
                flush=True,
            )
            results.append(time_case(cli, case, args.repeats, Path(tmp), threads))
    print(f"\nload average at the end: {os.getloadavg()}\n")
    print_table(results, args.markdown)
    shown = {n.split(":")[0] for n in names}
    family = {"bcl-dqn": "dqn", "carrl --from RUN": "dqn", "carrl-ppo --from RUN": "ppo"}
    skipped = {
        k: v
        for k, v in NOT_TIMED.items()
        if (k.split()[0] in shown if args.methods else args.family in ("all", family[k]))
    }
    if skipped:
        print("\nnot timed:")
        for name, why in skipped.items():
            print(f"- {name}: {why}")
    failed = [r for r in results if r.error]
    if failed:
        print("\nfailed: " + "; ".join(f"{r.case.name} ({r.error})" for r in failed))


if __name__ == "__main__":
    main()
