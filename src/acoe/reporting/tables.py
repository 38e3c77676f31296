"""The paper's results layout from the database: rows methods, column groups env × attack.

`collect` gathers, for a grid spec, every evaluation its cells recorded; `results_table`
turns them into cells "mean ± std" over seeds of the per-seed mean return (50 episodes
each in the paper's protocol; the mean alone for a single seed), the best mean of each column
marked bold. `robust_table` gives rliable's statistics with the training run as the unit: a
run's score is the mean return of its evaluation episodes; per (env, column, method) the IQM of
the run scores, a 95% percentile CI from a bootstrap that resamples runs (within the env), and
P(method > baseline) from the two methods' run scores (Mann–Whitney, ties ½) — CI and P only
with at least `MIN_RUNS` (3) runs per method; an "eval-noise" interval resamples each run's
episodes instead (evaluation noise only). `score_matrices` / `export_rows` give the runs × tasks
(envs) score matrix per method and column for rliable's own functions.
Renderers: Markdown, LaTeX, CSV.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..attacks.base import attack_label, parse_spec
from ..core.errors import AcoeError, suggest
from ..experiments.cells import attack_specs, build_cells, registered
from ..experiments.spec import GridSpec
from ..policy.threat import norm_label
from .stats import MIN_RUNS, eval_noise_ci, iqm, probability_of_improvement, stratified_bootstrap_ci


@dataclass
class Column:
    env: str
    attack: str  # attack name
    spec: str  # the grid's attack spec (name[:params]) this column shows
    eps: float
    label: str
    eps_units: str = "policy"  # units of `eps` (policy | raw); a raw column's label says "(raw)"
    kind: str = "attack"  # or "certify": `attack` is then the metric (acr | kl_bound), `spec` the bound method
    better: str = "higher"  # which end of the column is bold: higher | lower


@dataclass
class Results:
    """Episode returns by (env, method, attack spec, ε, ε units) → {seed: returns ``[episodes]``}."""

    spec: GridSpec
    scores: dict[tuple[str, str, str, float, str], dict[int, np.ndarray]] = field(default_factory=dict)
    status: dict[str, int] = field(default_factory=dict)  # cell status → count
    errors: list[tuple[str, str]] = field(default_factory=list)
    run_paths: dict[tuple[str, str], list[str]] = field(default_factory=dict)  # (env, method) → run dirs
    missing_runs: list[str] = field(default_factory=list)  # done runs whose directory is not found
    outside_runs: list[str] = field(default_factory=list)  # run directories outside the results folder
    baseline: str | None = None  # the method P(improvement) is measured against; None: the first one
    run_uids: dict[tuple[str, str, int], str] = field(default_factory=dict)  # (env, method, run seed) → run uid
    #: certification results (`acoe.evaluation.certify`) by (env, method, metric, bound, ε, ε units) → {seed: value}
    certs: dict[tuple[str, str, str, str, float, str], dict[int, float]] = field(default_factory=dict)
    #: learning curves (`acoe curve`) by (env, method) → {seed: {checkpoint step: mean clean return}}
    curves: dict[tuple[str, str], dict[int, dict[int, float]]] = field(default_factory=dict)

    def baseline_name(self) -> str:
        """The method the robust statistics compare against: `baseline`, else the spec's first
        implemented method."""
        if self.baseline is not None:
            return self.baseline
        return next((m.name for m in self.spec.methods if not m.missing), "baseline")

    def specs_of(self, attack: str) -> list[str]:
        """The grid's attack specs named `attack`, in spec order (``timed:budget=10``, ...)."""
        return [a for a in attack_specs(self.spec) if a.split(":", 1)[0] == attack]

    def columns(self) -> list[Column]:
        """Per env, the spec's attack columns; an attack with several parameter settings gets a
        column per setting, one seen at several ε (or ε units) a column per ε, policy units first;
        a column whose ε is in raw units always names it: "PGD ε 0.1 (raw)"."""
        out = []
        for env in self.spec.envs:
            for attack in self.spec.columns:
                specs = self.specs_of(attack)
                for sp in specs:
                    seen = sorted({(k[4] == "raw", k[3]) for k in self.scores if k[0] == env and k[2] == sp})
                    label = attack_label(attack)  # the attack class's `label`
                    given = parse_spec(sp)[1]
                    norm = given.get("norm", "linf")
                    named = {"norm", "dims", "eps_dim"}  # always named, below
                    if len(specs) > 1 and ":" in sp:
                        rest = ",".join(
                            p for p in sp.split(":", 1)[1].split(",") if p.partition("=")[0].strip() not in named
                        )
                        label += " " + rest if rest else ""
                    if norm != "linf":  # an L2 or L1 ball is always named: "PGD L2"
                        label += " " + norm_label(norm)
                    if "dims" in given:  # a partial threat too: "PGD dims vx+vy"
                        label += " dims " + given["dims"]
                    if "eps_dim" in given:
                        label += " ε/dim"
                    if len(seen) > 1 or (seen and seen[0][0]):
                        out += [
                            Column(
                                env,
                                attack,
                                sp,
                                e,
                                f"{label} ε {e:g}" + (" (raw)" if raw else ""),
                                "raw" if raw else "policy",
                            )
                            for raw, e in seen
                        ]
                    else:
                        out.append(Column(env, attack, sp, seen[0][1] if seen else float("nan"), label))
        return out

    def seed_means(self, env: str, method: str, col: Column) -> dict[int, float]:
        per_seed = self._get(env, method, col)
        return {s: float(np.mean(r)) for s, r in sorted(per_seed.items())}

    def _get(self, env: str, method: str, col: Column) -> dict[int, np.ndarray]:
        for (e, m, sp, eps, units), v in self.scores.items():
            if (
                e == env
                and m == method
                and sp == col.spec
                and units == col.eps_units
                and (np.isnan(col.eps) or np.isclose(eps, col.eps))
            ):
                return v
        return {}


def collect(
    spec: GridSpec, db_path: str | Path, out_root: str | Path = "runs/bench", baseline: str | None = None
) -> Results:
    """Every evaluation the cells of `spec` stored (a `worst` cell's member rows excluded:
    a column shows each attack's own cell). `baseline` names the method the robust statistics
    compare against (default: the first implemented one)."""
    from ..runs.store import ResultsDB

    if baseline is not None:
        names = [m.name for m in spec.methods if not m.missing]
        if baseline not in names:
            raise AcoeError(
                f"baseline '{baseline}' is not an implemented method of grid {spec.name}"
                f"{suggest(baseline, names)}; its methods: {', '.join(names)}"
            )
    cells = {c["key"]: c for c in build_cells(spec, Path(out_root).resolve())}
    res = Results(spec, baseline=baseline)
    if not Path(db_path).exists():
        res.status = {"pending": len(cells)}
        return res
    with ResultsDB(db_path) as db:
        rows = registered(db, list(cells.values()))
        for key, c in cells.items():
            row = rows.get(key)
            st = row["status"] if row is not None else "pending"
            res.status[st] = res.status.get(st, 0) + 1
            if st == "failed":
                assert row is not None  # a failed cell is registered
                res.errors.append(
                    (c["kind"] + " " + c["env"] + " " + c["method"], (row["error"] or "").splitlines()[0])
                )
            if c["kind"] == "train" and st == "done":  # where the run is: its result's path, resolved
                assert row is not None  # a done cell is registered
                path = db.cell_result(row).get("path") or c["path"]
                res.run_paths.setdefault((c["env"], c["method"]), []).append(path)
        keys = [k for k, c in cells.items() if c["kind"] == "eval"]
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = ",".join("?" * len(chunk))
            for ev in db.conn.execute(f"SELECT * FROM evaluations WHERE cell_key IN ({q}) ORDER BY id", chunk):
                c = cells[ev["cell_key"]]
                if ev["attack"] != c["attack"].split(":", 1)[0]:
                    continue
                returns = np.array([r["return"] for r in db.episodes(ev["id"])], dtype=np.float64)
                skey = (c["env"], c["method"], c["attack"], float(ev["eps"]), ev["eps_units"])
                res.scores.setdefault(skey, {})[c["run_seed"]] = returns
                res.run_uids[(c["env"], c["method"], c["run_seed"])] = ev["run_uid"]
        _collect_certifications(res, db, cells, rows)
        _collect_curves(res, db, cells, rows)
        _check_run_paths(res, db.root)
    return res


def _check_run_paths(res: Results, root: Path) -> None:
    """Fill `res.missing_runs` (run directories not found: their training curves are left out)
    and `res.outside_runs` (read from outside the results folder `root`), warning of each."""
    import warnings

    from ..core.errors import AcoeWarning

    for paths in res.run_paths.values():
        for p in paths:
            if not Path(p, "run.json").is_file():
                res.missing_runs.append(p)
            elif not Path(p).resolve().is_relative_to(root):
                res.outside_runs.append(p)
    if res.missing_runs:
        warnings.warn(
            f"grid {res.spec.name}: {len(res.missing_runs)} run director"
            f"{'y' if len(res.missing_runs) == 1 else 'ies'} not found (left out of the training "
            f"curves): {', '.join(res.missing_runs)}",
            AcoeWarning,
            stacklevel=3,
        )
    if res.outside_runs:
        warnings.warn(
            f"grid {res.spec.name}: {len(res.outside_runs)} run director"
            f"{'y is' if len(res.outside_runs) == 1 else 'ies are'} read from outside the results "
            f"folder {root}: {', '.join(res.outside_runs)}",
            AcoeWarning,
            stacklevel=3,
        )


def _fmt(x: float, like: float | None = None) -> str:
    """Whole numbers from 100 up (the paper's MuJoCo/Atari scores), two decimals below;
    `like` picks the precision from another value (a ± std takes its mean's)."""
    return f"{x:.0f}" if abs(x if like is None else like) >= 100 else f"{x:.2f}"


@dataclass
class TableCell:
    mean: float | None
    std: float | None
    seeds: int
    bold: bool = False
    text: str = ""


def results_table(res: Results) -> tuple[list[Column], list[tuple[str, list[TableCell]]]]:
    """(columns, rows): rows are (method name, one cell per column); best mean per column bold
    (greyed rows, `Method.grey`, are never marked best)."""
    cols = with_certifications(res, res.columns())
    rows = []
    for m in res.spec.methods:
        cells = []
        for col in cols:
            if m.missing:
                cells.append(TableCell(None, None, 0, text="—"))
                continue
            means = list(
                (
                    certification_values(res, m.name, col)
                    if col.kind == "certify"
                    else res.seed_means(col.env, m.name, col)
                ).values()
            )
            if not means:
                cells.append(TableCell(None, None, 0, text="n/a"))
                continue
            mu, sd = float(np.mean(means)), float(np.std(means))
            fmt = CERT_FORMATS[col.attack] if col.kind == "certify" else _fmt
            text = f"{fmt(mu)} ± {fmt(sd, mu)}" if len(means) > 1 else fmt(mu)  # one seed: no spread to show
            if len(means) < len(res.spec.seeds):  # a grid still running: say over how many
                text += f" ({len(means)}/{len(res.spec.seeds)})"
            cells.append(TableCell(mu, sd, len(means), text=text))
        rows.append((m.name, cells))
    grey = {m.name for m in res.spec.methods if m.grey}
    for j in range(len(cols)):
        values = [mean for r in rows if (mean := r[1][j].mean) is not None and r[0] not in grey]
        if values:
            best = min(values) if cols[j].better == "lower" else max(values)
            for r in rows:
                mean = r[1][j].mean
                if mean is not None and r[0] not in grey and np.isclose(mean, best):
                    r[1][j].bold = True
    return cols, rows


@dataclass
class RobustRow:
    """rliable's statistics of one method in one (env, column), the training run as the unit."""

    env: str
    column: str
    method: str
    iqm: float  # IQM of the run scores (a run's score: mean return of its episodes)
    low: float | None  # 95% CI from resampling runs; None with fewer than MIN_RUNS runs
    high: float | None
    p_improve: float | None  # P(method > baseline) over run scores; None for the baseline itself or < MIN_RUNS runs
    n: int  # runs (training seeds) with results
    episodes: int = 0  # evaluation episodes over those runs
    noise_low: float | None = None  # eval-noise interval: each run's episodes resampled, runs kept
    noise_high: float | None = None
    note: str = ""  # why CI or P is left out


def run_scores(per_seed: dict[int, np.ndarray]) -> np.ndarray:
    """Run scores ``[runs]`` (seed order): the mean return of each run's evaluation episodes."""
    return np.array([float(np.mean(per_seed[s])) for s in sorted(per_seed)], dtype=np.float64)


def robust_table(res: Results, reps: int = 2000, seed: int = 0) -> list[RobustRow]:
    """Per (env, column, method): IQM of the run scores, its 95% CI (bootstrap over runs, `reps`
    resamples), P(method > baseline) from the run scores (the baseline being
    `res.baseline_name()`), and the eval-noise interval. CI and P need ≥ MIN_RUNS runs per
    method on both sides; otherwise they are None and `note` says why."""
    out: list[RobustRow] = []
    methods = [m for m in res.spec.methods if not m.missing]
    if not methods:
        return out
    base = res.baseline_name()
    for col in res.columns():
        base_seeds = res._get(col.env, base, col)
        base_scores = run_scores(base_seeds) if base_seeds else None
        for m in methods:
            per_seed = res._get(col.env, m.name, col)
            if not per_seed:
                continue
            scores = run_scores(per_seed)
            n = scores.size
            lo = hi = p = None
            note = ""
            if n >= MIN_RUNS:
                lo, hi = stratified_bootstrap_ci([scores], reps=reps, seed=seed)
            else:
                note = f"n={n}: CI and P need ≥ {MIN_RUNS} runs per method"
            if m.name != base and base_scores is not None and n >= MIN_RUNS:
                if base_scores.size >= MIN_RUNS:
                    p = probability_of_improvement(scores, base_scores)
                else:
                    note = f"{base} n={base_scores.size}: P needs ≥ {MIN_RUNS} runs per method"
            episodes = [per_seed[s] for s in sorted(per_seed)]
            nlo, nhi = eval_noise_ci(episodes, reps=reps, seed=seed)
            out.append(
                RobustRow(
                    col.env, col.label, m.name, iqm(scores), lo, hi, p, n, sum(len(e) for e in episodes), nlo, nhi, note
                )
            )
    return out


def robust_legend(rows: list[RobustRow], baseline: str, reps: int = 2000) -> list[str]:
    """The robust table's legend: the unit, what each column computes, and the ≥ 3-runs rule."""
    few = sorted({r.n for r in rows if r.n < MIN_RUNS})
    lines = [
        "Unit: the training run. n = runs (training seeds) with results; a run's score is the mean return "
        "of its evaluation episodes (episodes: their total over the runs).",
        f"IQM: interquartile mean of the run scores. 95% CI: percentile interval of the IQM over {reps} "
        "bootstrap resamples of the runs (stratified by env).",
        f"P(> {baseline}): probability that a run of the method scores above a run of {baseline} "
        "(Mann–Whitney over run scores, ties count ½), per env.",
        f"CI and P need ≥ {MIN_RUNS} runs per method on both sides; with fewer the row shows the IQM only (—)"
        + (f"; here: {', '.join(f'n={k}' for k in few)}." if few else "."),
        "eval-noise CI (episodes): the IQM's 95% interval when only each run's episodes are resampled — "
        "evaluation noise, not the variation between training runs; it supports no claim about methods.",
    ]
    return lines


def _interval_text(lo: float | None, hi: float | None, like: float) -> str:
    return "—" if lo is None or hi is None else f"[{_fmt(lo, like)}, {_fmt(hi, like)}]"


def score_matrices(res: Results) -> tuple[dict[tuple[str, str], np.ndarray], list[str], list[int]]:
    """({(method, column label): run scores ``[runs, tasks]``}, tasks, run seeds): the layout
    rliable's functions take, tasks being the grid's envs and runs its training seeds (both in
    spec order, seeds sorted); NaN where a run has no result (yet) in an env. A (method, column)
    with no result at all is left out."""
    tasks = list(res.spec.envs)
    seeds = sorted(res.spec.seeds)
    labels = list(dict.fromkeys(c.label for c in res.columns()))
    out: dict[tuple[str, str], np.ndarray] = {}
    for m in (m.name for m in res.spec.methods if not m.missing):
        for label in labels:
            mat = np.full((len(seeds), len(tasks)), np.nan)
            for col in (c for c in res.columns() if c.label == label):
                for s, score in res.seed_means(col.env, m, col).items():
                    if s in seeds:
                        mat[seeds.index(s), tasks.index(col.env)] = score
            if not np.isnan(mat).all():
                out[(m, label)] = mat
    return out, tasks, seeds


EXPORT_FIELDS = ["env", "method", "column", "attack", "eps", "eps_units", "run_seed", "run_uid", "score", "episodes"]


def export_rows(res: Results) -> list[dict]:
    """One tidy row per (env, method, column, run): `score` is the run's mean return over its
    `episodes` evaluation episodes; `eps_units` the units of `eps` (policy | raw)."""
    rows = []
    for col in res.columns():
        units = col.eps_units
        for m in (m.name for m in res.spec.methods if not m.missing):
            per_seed = res._get(col.env, m, col)
            for s in sorted(per_seed):
                rows.append(
                    {
                        "env": col.env,
                        "method": m,
                        "column": col.label,
                        "attack": col.attack,
                        "eps": "" if np.isnan(col.eps) else f"{col.eps:g}",
                        "eps_units": units,
                        "run_seed": s,
                        "run_uid": res.run_uids.get((col.env, m, s), ""),
                        "score": float(np.mean(per_seed[s])),
                        "episodes": int(len(per_seed[s])),
                    }
                )
    return rows


# -- certification columns (acoe.evaluation.certify) -------------------------------------------------
CERT_METRICS = {"acr": ("ACR", "higher"), "kl_bound": ("KL bound", "lower")}


def _collect_certifications(res: Results, db, cells: dict, rows: dict) -> None:
    """Fill `res.certs` from the certification rows of the grid's finished runs (grid cells or
    `acoe certify` by hand): per run the ACR (discrete actions) or the mean KL bound (Gaussian).
    Where a run has several rows for one (bound, ε, units), the one with the grid's episodes and
    seed wins, else the latest."""
    runs = {}
    for key, c in cells.items():
        row = rows.get(key)
        if c["kind"] == "train" and row is not None and row["status"] == "done" and row["run_uid"]:
            runs[row["run_uid"]] = (c["env"], c["method"], c["seed"])
    uids = list(runs)
    found = []
    for i in range(0, len(uids), 500):
        chunk = uids[i : i + 500]
        q = ",".join("?" * len(chunk))
        found += db.conn.execute(f"SELECT * FROM certifications WHERE run_uid IN ({q})", chunk).fetchall()
    spec = res.spec
    found.sort(key=lambda r: (r["episodes"] == spec.episodes and r["seed"] == spec.eval_seed, r["created_at"]))
    for r in found:
        env, method, seed = runs[r["run_uid"]]
        metric, value = ("acr", r["acr"]) if r["kind"] == "discrete" else ("kl_bound", r["kl_mean"])
        if value is not None:
            key = (env, method, metric, r["bound"], float(r["eps"]), r["eps_units"])
            res.certs.setdefault(key, {})[seed] = float(value)


def _collect_curves(res: Results, db, cells: dict, rows: dict) -> None:
    """Fill `res.curves` from the curve points of the grid's finished runs stored with the grid's
    evaluation seed and episodes (a curve cell's, or `acoe curve` run by hand with those)."""
    for key, c in cells.items():
        row = rows.get(key)
        if c["kind"] != "train" or row is None or row["status"] != "done" or not row["run_uid"]:
            continue
        points = db.curve_points(row["run_uid"], seed=res.spec.eval_seed, episodes=res.spec.episodes)
        if points:
            res.curves.setdefault((c["env"], c["method"]), {})[c["seed"]] = {
                int(p["step"]): float(p["mean_return"]) for p in points
            }


def certification_columns(res: Results) -> list[Column]:
    """One column per (env, metric, bound, ε, ε units) with certification results, e.g.
    "ACR ε 0.01" (higher is better) or "KL bound ε 0.075 (raw)" (lower is better); a bound other
    than IBP is named ("ACR ε 0.01 CROWN-IBP")."""
    out = []
    order = {m: i for i, m in enumerate(CERT_METRICS)}
    for env, metric, bound, eps, units in sorted(
        {k[:1] + k[2:] for k in res.certs}, key=lambda k: (k[0], order[k[1]], k[4] == "raw", k[2], k[3])
    ):
        name, better = CERT_METRICS[metric]
        label = (
            f"{name} ε {eps:g}" + (" (raw)" if units == "raw" else "") + (f" {bound.upper()}" if bound != "ibp" else "")
        )
        out.append(Column(env, metric, bound, eps, label, units, kind="certify", better=better))
    return out


def with_certifications(res: Results, cols: list[Column]) -> list[Column]:
    """`cols` with the certification columns after each env's own (envs in spec order)."""
    certs = certification_columns(res)
    if not certs:
        return cols
    envs = list(dict.fromkeys(list(res.spec.envs) + [c.env for c in cols]))
    return [c for e in envs for c in cols + certs if c.env == e]


def certification_values(res: Results, method: str, col: Column) -> dict[int, float]:
    """{run seed: value} of a certification column for `method` (seed order)."""
    per_seed = res.certs.get((col.env, method, col.attack, col.spec, col.eps, col.eps_units), {})
    return dict(sorted(per_seed.items()))


def certification_note(res: Results) -> str:
    """What the certification columns show ("" where there are none)."""
    cols = certification_columns(res)
    if not cols:
        return ""
    parts = []
    if any(c.attack == "acr" for c in cols):
        parts.append(
            "ACR: fraction of the clean evaluation states whose greedy action is certified over the ε-ball "
            "(higher is better)"
        )
    if any(c.attack == "kl_bound" for c in cols):
        parts.append(
            "KL bound: mean over those states of a certified upper bound on KL(π(s) ‖ π(ŝ)) over the ε-ball, "
            "nats (lower is better)"
        )
    return (
        "; ".join(parts) + "; certified by acoe certify (IBP unless the column names CROWN-IBP); mean ± std over seeds."
    )


#: cell text of a certification column's values (a `_fmt`-like function of the value and its mean):
#: ACRs with two decimals, KL bounds (they span many decades) with three significant digits
CERT_FORMATS = {"acr": lambda x, like=None: f"{x:.2f}", "kl_bound": lambda x, like=None: f"{x:.3g}"}


# -- renderers ----------------------------------------------------------------------------
def _missing_note(res: Results) -> str:
    missing = [m.name for m in res.spec.methods if m.missing]
    grey = [m.name for m in res.spec.methods if m.grey]
    notes = ([f"— not implemented yet: {', '.join(missing)}."] if missing else []) + (
        [f"— greyed (never marked best): {', '.join(grey)}."] if grey else []
    )
    return " ".join(notes)


def to_markdown(res: Results) -> str:
    cols, rows = results_table(res)
    head = ["Method"] + [f"{c.env} · {c.label}" for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * len(cols)) + "|"]
    grey = {m.name for m in res.spec.methods if m.grey}
    for name, cells in rows:
        texts = [name] + [f"**{c.text}**" if c.bold else c.text for c in cells]
        if name in grey:  # markdown has no colour: greyed rows are in italics
            texts = [f"*{t}*" if t not in ("—", "n/a") else t for t in texts]
        lines.append("| " + " | ".join(texts) + " |")
    note = _missing_note(res)
    return "\n".join(lines) + "\n" + (f"\n{note}\n" if note else "")


def _tex_escape(s: str) -> str:
    return (
        s.replace("\\", r"\textbackslash{}")
        .replace("_", r"\_")
        .replace("&", r"\&")
        .replace("%", r"\%")
        .replace("#", r"\#")
        .replace("ε", r"$\epsilon$")
        .replace("λ", r"$\lambda$")
    )


def to_latex(res: Results) -> str:
    cols, rows = results_table(res)
    envs = list(dict.fromkeys(c.env for c in cols))
    per_env = {e: [c for c in cols if c.env == e] for e in envs}
    lines = [r"\begin{tabular}{l" + "r" * len(cols) + "}", r"\toprule"]
    lines.append(
        " & " + " & ".join(rf"\multicolumn{{{len(per_env[e])}}}{{c}}{{{_tex_escape(e)}}}" for e in envs) + r" \\"
    )
    pos, rules = 2, []
    for e in envs:
        rules.append(rf"\cmidrule(lr){{{pos}-{pos + len(per_env[e]) - 1}}}")
        pos += len(per_env[e])
    lines.append("".join(rules))
    lines.append("Method & " + " & ".join(_tex_escape(c.label) for c in cols) + r" \\")
    lines.append(r"\midrule")
    grey = {m.name for m in res.spec.methods if m.grey}
    for name, cells in rows:
        texts = []
        for c in cells:
            t = c.text.replace(" ± ", r"$\pm$").replace("—", "--")
            texts.append(rf"\textbf{{{t}}}" if c.bold else t)
        row = [_tex_escape(name)] + texts
        if name in grey:  # needs \usepackage{xcolor}
            row = [rf"\textcolor{{gray}}{{{t}}}" for t in row]
        lines.append(" & ".join(row) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    note = _missing_note(res)
    return "\n".join(lines) + "\n" + (f"% {note}\n" if note else "")


def to_csv(res: Results) -> str:
    cols, rows = results_table(res)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["env", "method", "column", "attack", "eps", "seeds", "mean", "std", "bold", "status"])
    for name, cells in rows:
        for col, c in zip(cols, cells):
            status = "missing" if c.text == "—" else ("no data" if c.mean is None else "ok")
            w.writerow(
                [
                    col.env,
                    name,
                    col.label,
                    col.attack,
                    "" if np.isnan(col.eps) else f"{col.eps:g}",
                    c.seeds,
                    "" if c.mean is None else f"{c.mean:.6g}",
                    "" if c.std is None else f"{c.std:.6g}",
                    int(c.bold),
                    status,
                ]
            )
    return buf.getvalue()


def robust_to_markdown(rows: list[RobustRow], baseline: str, reps: int = 2000) -> str:
    lines = [
        f"| Env | Column | Method | n (runs) | IQM | 95% CI (runs) | P(> {baseline}) | eval-noise CI (episodes) |",
        "|:---|:---|:---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        p = "—" if r.p_improve is None else f"{r.p_improve:.2f}"
        lines.append(
            f"| {r.env} | {r.column} | {r.method} | {r.n} | {_fmt(r.iqm)} | "
            f"{_interval_text(r.low, r.high, r.iqm)} | {p} | {_interval_text(r.noise_low, r.noise_high, r.iqm)} |"
        )
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {t}" for t in robust_legend(rows, baseline, reps)) + "\n"


def _tex_legend(s: str) -> str:
    return (
        _tex_escape(s)
        .replace("≥", r"$\geq$")
        .replace("½", r"$\frac{1}{2}$")
        .replace("—", "--")
        .replace("–", "--")
        .replace("<", r"$<$")
        .replace(">", r"$>$")
    )


def robust_to_latex(rows: list[RobustRow], baseline: str, reps: int = 2000) -> str:
    lines = [
        r"\begin{tabular}{lllrrrrr}",
        r"\toprule",
        rf"Env & Column & Method & $n$ (runs) & IQM & 95\% CI (runs) & P($>$ {_tex_escape(baseline)}) & "
        r"eval-noise CI (episodes) \\",
        r"\midrule",
    ]
    for r in rows:
        p = "--" if r.p_improve is None else f"{r.p_improve:.2f}"
        ci = _interval_text(r.low, r.high, r.iqm).replace("—", "--")
        noise = _interval_text(r.noise_low, r.noise_high, r.iqm).replace("—", "--")
        lines.append(
            rf"{_tex_escape(r.env)} & {_tex_escape(r.column)} & {_tex_escape(r.method)} & {r.n} & "
            rf"{_fmt(r.iqm)} & {ci} & {p} & {noise} \\"
        )
    lines.append(r"\bottomrule")
    legend = " ".join(_tex_legend(t) for t in robust_legend(rows, baseline, reps))
    lines += [rf"\multicolumn{{8}}{{p{{0.95\linewidth}}}}{{\footnotesize {legend}}} \\", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def robust_to_csv(rows: list[RobustRow]) -> str:
    """One row per (env, column, method); `n_runs` runs, statistics over run scores, `note` says
    why a CI or P is empty (fewer than 3 runs per method)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "env",
            "column",
            "method",
            "n_runs",
            "episodes",
            "iqm",
            "ci_low",
            "ci_high",
            "p_improvement",
            "eval_noise_low",
            "eval_noise_high",
            "note",
        ]
    )
    g = lambda x: "" if x is None else f"{x:.6g}"  # noqa: E731
    for r in rows:
        w.writerow(
            [
                r.env,
                r.column,
                r.method,
                r.n,
                r.episodes,
                f"{r.iqm:.6g}",
                g(r.low),
                g(r.high),
                "" if r.p_improve is None else f"{r.p_improve:.4f}",
                g(r.noise_low),
                g(r.noise_high),
                r.note,
            ]
        )
    return buf.getvalue()


def status_line(res: Results) -> str:
    parts = [f"{n} {s}" for s, n in sorted(res.status.items())]
    return "cells: " + ", ".join(parts) if parts else "cells: none"


def spec_json(res: Results) -> str:
    return json.dumps(res.spec.raw, indent=2, sort_keys=True, default=str)
