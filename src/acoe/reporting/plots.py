"""Figures (matplotlib, PNG and PDF) from a grid's `Results`.

* `robustness_bars`: per env, return under each attack column, one bar per method: the mean over
  training runs of each run's mean return, ± the std over runs (the results table's numbers);
* `return_vs_eps`: per env and attack evaluated at several ε, return against ε, one line per method
  (mean ± std over runs, as above);
* `attacker_strength`: return against a long-horizon attack's strength parameter (budget, search
  depth, learned attacker level);
* `training_curves`: per env, episode return against steps, mean over seeds with a ±std band.
* `checkpoint_curves`: per env with learning curves (`evaluation: {curve: true}`), the clean
  return of each checkpoint (deterministic evaluation episodes) against steps, mean over runs
  ± std, and the budget's threshold as a dashed line.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..attacks.base import attack_label, parse_spec
from ..experiments.cells import slug
from .tables import Results


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: Path, stem: str) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{stem}.png", out / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=110, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight")
    _plt().close(fig)
    return paths


def robustness_bars(res: Results, out: Path) -> list[Path]:
    plt = _plt()
    paths = []
    methods = [m.name for m in res.spec.methods if not m.missing]
    for env in res.spec.envs:
        cols = [c for c in res.columns() if c.env == env]
        if not any(res.seed_means(env, m, c) for m in methods for c in cols):
            continue
        fig, ax = plt.subplots(figsize=(1.6 + 1.1 * len(cols) * max(len(methods), 1) / 3, 3.4))
        width = 0.8 / max(len(methods), 1)
        for i, m in enumerate(methods):
            vals = [list(res.seed_means(env, m, c).values()) for c in cols]
            mu = [np.mean(v) if v else np.nan for v in vals]
            sd = [np.std(v) if v else 0.0 for v in vals]
            ax.bar(np.arange(len(cols)) + (i - (len(methods) - 1) / 2) * width, mu, width, yerr=sd, label=m, capsize=2)
        ax.set_xticks(np.arange(len(cols)), [c.label for c in cols])
        ax.set_ylabel("return (mean ± std over runs)")
        ax.set_title(f"{env}: return under attack")
        ax.legend(fontsize=8)
        paths += _save(fig, out, f"robustness-{slug(env)}")
    return paths


def method_lines(
    res: Results, env: str, keys: list[tuple[str, float, str]]
) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(legend label, mean ``[points]``, std ``[points]``) over runs, per method, of the points
    `keys[i]` = (attack spec, ε, ε units). A line holds only the runs that have every point of
    it (one run set per line, not a mix); a method with none is left out, and one with fewer
    than the grid's seeds says how many in its label."""
    lines = []
    for m in (m.name for m in res.spec.methods if not m.missing):
        points = [res.scores.get((env, m, sp, e, units), {}) for sp, e, units in keys]
        runs = sorted(set.intersection(*(set(p) for p in points))) if points else []
        if not runs:
            continue
        means = np.array([[float(np.mean(p[r])) for r in runs] for p in points])  # [points, runs]
        seeds = len(res.spec.seeds)
        label = m if len(runs) >= seeds else f"{m} ({len(runs)} of {seeds} runs)"
        lines.append((label, means.mean(1), means.std(1)))
    return lines


def _line_plot(
    res: Results,
    env: str,
    xs: list[float],
    keys: list[tuple[str, float, str]],
    title: str,
    xlabel: str,
    out: Path,
    stem: str,
) -> list[Path]:
    """Return against `xs`, one line per method (`method_lines`) with a band of ± std over runs."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    lines = method_lines(res, env, keys)
    for label, mu, sd in lines:
        ax.plot(xs, mu, marker="o", label=label)
        ax.fill_between(xs, mu - sd, mu + sd, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("return (mean ± std over runs)")
    ax.set_title(title)
    if lines:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    return _save(fig, out, stem)


def return_vs_eps(res: Results, out: Path) -> list[Path]:
    """Per env and attack spec evaluated at several ε: return against ε."""
    paths = []
    for env in res.spec.envs:
        for attack in res.spec.columns:
            for sp in res.specs_of(attack):
                for units in ("policy", "raw"):  # one figure per ε units; raw ones say so
                    eps = sorted({k[3] for k in res.scores if k[0] == env and k[2] == sp and k[4] == units})
                    raw = units == "raw"
                    if len(eps) >= 2:
                        paths += _line_plot(
                            res,
                            env,
                            eps,
                            [(sp, e, units) for e in eps],
                            f"{env}: {attack_label(attack)}" + (" (raw ε)" if raw else ""),
                            f"attack ε ({'raw observation' if raw else 'policy-input'} units)",
                            out,
                            f"eps-{slug(env)}-{slug(sp)}" + ("-raw" if raw else ""),
                        )
    return paths


KNOB_LABELS = {  # the x axis of a strength figure, by the parameter that varies
    "depth": "search depth (steps looked ahead)",
    "budget": "attacked steps per episode (budget)",
    "level": "attacker level (saved checkpoint k of 5)",
}


def attacker_strength(res: Results, out: Path) -> list[Path]:
    """Per env and attack with several settings of one numeric parameter (a timed attack's
    budget, a critical-point search depth, a learned attacker's checkpoint level): return
    against that parameter — the paper's long-horizon figures."""
    paths = []
    for env in res.spec.envs:
        for attack in res.spec.columns:
            specs = res.specs_of(attack)
            if len(specs) < 2:
                continue
            params = [parse_spec(sp)[1] for sp in specs]
            varying = [k for k in set().union(*params) if len({p.get(k) for p in params}) > 1]
            if len(varying) != 1:
                continue
            key = varying[0]
            try:
                xs = [float(p[key]) for p in params]
            except (KeyError, ValueError):
                continue
            order = np.argsort(xs)
            keys = []
            for i in order:
                seen = sorted({(k[4] == "raw", k[3]) for k in res.scores if k[0] == env and k[2] == specs[i]})
                keys.append(
                    (specs[i], seen[0][1], "raw" if seen[0][0] else "policy") if seen else (specs[i], 0.0, "policy")
                )
            paths += _line_plot(
                res,
                env,
                [xs[i] for i in order],
                keys,
                f"{env}: {attack_label(attack)} by {key}",
                KNOB_LABELS.get(key, key),
                out,
                f"strength-{slug(env)}-{slug(attack)}-{slug(key)}",
            )
    return paths


def steps_label(x: float, _pos=None) -> str:
    """An env-step count in engineering notation: 0, 250k, 1.5M, 2B."""
    for scale, suffix in ((1e9, "B"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:g}{suffix}"
    return f"{x:g}"


def _steps_axis(axis) -> None:
    """At most 7 round ticks (1, 2, 2.5 or 5 × 10^k apart) labelled by `steps_label`: full
    numbers of six digits or more run into each other on a plot 4.8 inches wide."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    axis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 2.5, 5, 10], integer=True))
    axis.set_major_formatter(FuncFormatter(steps_label))


def _curve(path: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    f = Path(path) / "curve.csv"
    if not f.is_file():
        return None
    with open(f, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    return np.array([float(r["step"]) for r in rows]), np.array([float(r["return"]) for r in rows])


def _band(ax, xs, ys: np.ndarray, name: str, **line) -> None:
    """The mean over runs of `ys` ``[runs, len(xs)]`` as a line, ± their std as a band."""
    mu, sd = ys.mean(0), ys.std(0)
    ax.plot(xs, mu, label=f"{name} ({len(ys)} seed{'s' if len(ys) > 1 else ''})", **line)
    ax.fill_between(xs, mu - sd, mu + sd, alpha=0.2)


def training_curves(res: Results, out: Path, points: int = 100, window: int = 20) -> list[Path]:
    plt = _plt()
    paths = []
    for env in res.spec.envs:
        fig, ax, drew = None, None, False
        for m in res.spec.methods:
            curves = [c for c in (_curve(p) for p in res.run_paths.get((env, m.name), [])) if c is not None]
            if not curves:
                continue
            if fig is None:
                fig, ax = plt.subplots(figsize=(4.8, 3.2))
            end = min(c[0][-1] for c in curves)
            grid = np.linspace(0, end, points)
            ys = []
            for steps, rets in curves:
                smooth = np.convolve(rets, np.ones(window) / window, mode="valid") if len(rets) >= window else rets
                ys.append(np.interp(grid, steps[len(steps) - len(smooth) :], smooth))
            _band(ax, grid, np.array(ys), m.name)
            drew = True
        if drew:
            assert fig is not None and ax is not None  # made with the first curve
            ax.set_xlabel("environment steps")
            _steps_axis(ax.xaxis)
            ax.set_ylabel(f"episode return ({window}-episode mean)")
            ax.set_title(f"{env}: training")
            ax.legend(fontsize=8)
            paths += _save(fig, out, f"training-{slug(env)}")
    return paths


def checkpoint_curves(res: Results, out: Path) -> list[Path]:
    from ..evaluation.learning_curve import mean_curve

    plt = _plt()
    paths = []
    for env in res.spec.envs:
        series = [(m.name, res.curves[(env, m.name)]) for m in res.spec.methods if (env, m.name) in res.curves]
        if not series:
            continue
        fig, ax = plt.subplots(figsize=(4.8, 3.2))
        for name, curves in series:
            steps = list(mean_curve(curves))
            if not steps:
                continue
            _band(ax, steps, np.array([[c[s] for s in steps] for c in curves.values()]), name, marker=".")
        if env in res.spec.budget:
            threshold = res.spec.budget_fraction * res.spec.budget[env]
            ax.axhline(
                threshold,
                ls="--",
                color="grey",
                lw=1,
                label=f"{res.spec.budget_fraction:.0%} of {res.spec.budget[env]:g}",
            )
        ax.set_xlabel("environment steps")
        _steps_axis(ax.xaxis)
        ax.set_ylabel(f"clean return ({res.spec.episodes} episodes)")
        ax.set_title(f"{env}: checkpoints")
        ax.legend(fontsize=8)
        paths += _save(fig, out, f"checkpoints-{slug(env)}")
    return paths


def all_plots(res: Results, out: Path) -> list[Path]:
    return (
        robustness_bars(res, out)
        + return_vs_eps(res, out)
        + attacker_strength(res, out)
        + training_curves(res, out)
        + checkpoint_curves(res, out)
    )
