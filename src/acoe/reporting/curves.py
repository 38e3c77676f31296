"""Learning curves of a grid (`evaluation: {curve: true}`) as tables, and the budget each
env's curves reach (`budget: {targets: …, fraction: …}`), from `Results.curves`.

A row is a checkpoint step; per method, the mean ± std over seeds of each run's mean clean
return at that step (only steps every run of the method has reached). The budget of a method
on an env is the first such step where the mean over its runs reaches fraction × target
(`learning_curve.budget`).
"""

from __future__ import annotations

import csv
import io

import numpy as np

from ..evaluation.learning_curve import budget, mean_curve
from .tables import Results


def _series(res: Results, env: str) -> list[tuple[str, dict[int, dict[int, float]]]]:
    return [(m.name, res.curves[(env, m.name)]) for m in res.spec.methods if (env, m.name) in res.curves]


def budgets(res: Results) -> list[tuple[str, str, int, float, int | None, int]]:
    """(env, method, runs, threshold, first step reaching it or None, last common step) per
    env with a target and a method with curves."""
    out = []
    for env, target in res.spec.budget.items():
        for name, curves in _series(res, env):
            common = mean_curve(curves)
            if common:
                out.append(
                    (
                        env,
                        name,
                        len(curves),
                        res.spec.budget_fraction * target,
                        budget(curves, target, res.spec.budget_fraction),
                        max(common),
                    )
                )
    return out


def budget_lines(res: Results) -> list[str]:
    """One sentence per (env, method) budget, naming how many runs it rests on."""
    lines = []
    frac = res.spec.budget_fraction
    for env, name, n, threshold, found, last in budgets(res):
        runs = f"{n} runs" if n > 1 else "one seed"
        target = res.spec.budget[env]
        lines.append(
            f"{env} {name} ({runs}): "
            + (
                f"the mean clean return first reaches {frac:.0%} of {target:g} ({threshold:.2f}) at step {found:,}"
                if found is not None
                else f"the mean clean return does not reach {frac:.0%} of {target:g} ({threshold:.2f}) by step {last:,}"
            )
        )
    return lines


def curves_markdown(res: Results) -> str:
    """Per env, a table: checkpoint step × method, mean ± std over runs (k runs in the header)."""
    parts = []
    for env in res.spec.envs:
        series = _series(res, env)
        if not series:
            continue
        means = {name: mean_curve(c) for name, c in series}
        steps = sorted(set().union(*(set(m) for m in means.values())))
        head = [f"{name} ({len(c)} run{'s' if len(c) > 1 else ''})" for name, c in series]
        lines = [f"### {env}", "", "| step | " + " | ".join(head) + " |", "|---:|" + "---:|" * len(head)]
        for s in steps:
            cells = []
            for name, c in series:
                if s in means[name]:
                    vals = [c[seed][s] for seed in c]
                    cells.append(f"{np.mean(vals):.2f} ± {np.std(vals):.2f}" if len(vals) > 1 else f"{vals[0]:.2f}")
                else:
                    cells.append("-")
            lines.append(f"| {s:,} | " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def curves_csv(res: Results) -> str:
    """Long form: env, method, seed, step, mean clean return (one row per run and checkpoint)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["env", "method", "seed", "step", "mean_return"])
    for (env, name), curves in res.curves.items():
        for seed, points in sorted(curves.items()):
            for step, value in sorted(points.items()):
                w.writerow([env, name, seed, step, repr(value)])
    return buf.getvalue()
