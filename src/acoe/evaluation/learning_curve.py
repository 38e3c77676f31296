"""Learning curves from checkpoints: a run's kept checkpoints, each evaluated clean, and the
budget at which a set of runs first reaches a target return.

A curve point is the deterministic clean evaluation of one checkpoint (`episodes` episodes from
the evaluation seed, the same episodes `acoe evaluate` plays for the run's newest checkpoint), so
the point at a run's last step is its clean result. Points are stored in the results database
(`ResultsDB.add_curve_point`) as each checkpoint finishes: a stopped curve resumes at the first
checkpoint it has not stored.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import AcoeError

#: The share of a target return at which a curve counts as having reached it (the budget rule
#: of the highway tables: 95% of the paper's clean return).
DEFAULT_FRACTION = 0.95


@dataclass(frozen=True)
class CurvePoint:
    """One checkpoint's clean evaluation: env steps, mean and std of the episode returns."""

    step: int
    mean: float
    std: float
    episodes: int


def evaluate_checkpoints(
    path: str | Path,
    episodes: int = 50,
    seed: int = 0,
    n_envs: int = 1,
    db=None,
    device: str = "auto",
    vec_env: str = "dummy",
    cell_key: str | None = None,
    progress: bool = False,
    on_point: Callable[[CurvePoint, bool], None] | None = None,
) -> list[CurvePoint]:
    """Evaluate every kept checkpoint of run `path` clean (deterministic actions), oldest first.

    With `db` (an open `ResultsDB`) each point is stored as it finishes and a checkpoint already
    stored there with the same seed and episodes is read back instead of played again.
    `on_point(point, stored_before)` sees each point in order. Returns the points by step.
    """
    from ..runs.agent import load
    from ..runs.rundir import RunDir

    if episodes < 1:
        raise AcoeError(f"episodes must be positive, got {episodes}")
    run = RunDir.open(path)
    steps = run.checkpoint_steps()
    if not steps:
        raise AcoeError(f"run {run.path} has no checkpoint yet")
    known: dict[int, CurvePoint] = {}
    if db is not None:
        db.upsert_run(run.meta, run.path, run.config.to_dict())
        for r in db.curve_points(run.uid, seed=seed, episodes=episodes):
            known[int(r["step"])] = CurvePoint(
                int(r["step"]), float(r["mean_return"]), float(r["std_return"]), int(r["episodes"])
            )
    points = []
    for step in steps:
        before = step in known
        if before:
            point = known[step]
        else:
            agent = load(run.path, device=device, checkpoint=step)
            result = agent.evaluate(episodes, seed, n_envs, deterministic=True, progress=progress, vec_env=vec_env)
            point = CurvePoint(step, float(result.returns.mean()), float(result.returns.std()), episodes)
            if db is not None:
                db.add_curve_point(run.uid, step, result.episodes, seed, deterministic=True, cell_key=cell_key)
        points.append(point)
        if on_point is not None:
            on_point(point, before)
    return points


def learning_curves(
    paths: Sequence[str | Path],
    episodes: int = 50,
    seed: int = 0,
    n_envs: int = 1,
    db: str | Path | None = None,
    device: str = "auto",
    vec_env: str = "dummy",
    progress: bool = False,
    on_point: Callable[[str, CurvePoint, bool], None] | None = None,
) -> tuple[dict[str, dict[int, float]], Path]:
    """`evaluate_checkpoints` for each run of `paths`, every point stored in the results database
    `db` (default: $ACOE_DB or runs/acoe.db): ({run name: {step: mean clean return}}, the
    database's path). Every run is opened and checked (a checkpoint, no run named twice) before
    any episode; `on_point(run name, point, stored_before)` sees each point."""
    from ..runs.rundir import RunDir
    from ..runs.store import ResultsDB

    opened = []
    for path in paths:
        r = RunDir.open(path)
        if not r.checkpoint_steps():
            raise AcoeError(f"run {r.path} has no checkpoint yet")
        opened.append(r)
    if len({r.path.resolve() for r in opened}) < len(opened):
        raise AcoeError("a run directory is named twice")
    curves: dict[str, dict[int, float]] = {}
    with ResultsDB(db) as store:
        for r in opened:
            shown = None if on_point is None else (lambda p, b, name=r.path.name: on_point(name, p, b))
            points = evaluate_checkpoints(
                r.path,
                episodes,
                seed,
                n_envs,
                db=store,
                device=device,
                vec_env=vec_env,
                progress=progress,
                on_point=shown,
            )
            curves[r.path.name] = {p.step: p.mean for p in points}
        return curves, store.path


def mean_curve(curves: Mapping[int, Mapping[int, float]]) -> dict[int, float]:
    """The mean over runs at each step every run has a point at: `curves` maps a run (its seed)
    to {step: mean clean return}."""
    if not curves:
        return {}
    common = set.intersection(*(set(c) for c in curves.values()))
    return {s: float(np.mean([c[s] for c in curves.values()])) for s in sorted(common)}


def budget(curves: Mapping[int, Mapping[int, float]], target: float, fraction: float = DEFAULT_FRACTION) -> int | None:
    """The first step at which the mean over runs (`mean_curve`) reaches `fraction` × `target`,
    or None if it never does. `target` must be positive (a return to reach)."""
    if not 0 < fraction <= 1:
        raise AcoeError(f"fraction must be in (0, 1], got {fraction:g}")
    if not target > 0:
        raise AcoeError(f"a budget's target return must be positive, got {target:g}")
    threshold = fraction * target
    return next((s for s, m in mean_curve(curves).items() if m >= threshold), None)
