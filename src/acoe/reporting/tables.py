"""The paper's results layout from the database: rows methods, column groups env × attack.

`collect` gathers, for a grid spec, every evaluation its cells recorded; `results_table`
turns them into cells "mean ± std" over seeds of the per-seed mean return (50 episodes
each in the paper's protocol; the mean alone for a single seed), the best mean of each column marked bold; `robust_table`
gives IQM with a 95% stratified-bootstrap CI over seeds × episodes and the probability
of improvement over the first method (PPO/DQN). Renderers: Markdown, LaTeX, CSV.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import AcoeError, suggest
from ..experiments.cells import build_cells
from ..experiments.spec import GridSpec
from .stats import iqm, probability_of_improvement, stratified_bootstrap_ci

ATTACK_LABELS = {"none": "Unperturbed", "random": "Random", "fgsm": "FGSM", "pgd": "PGD", "pgd-action": "PGD-action",
                 "mad": "MAD", "worst": "Worst", "rs": "RS", "optimal": "Optimal", "paad": "PA-AD",
                 "timed": "Timed", "critical": "Critical"}


@dataclass
class Column:
    env: str
    attack: str      # attack name
    spec: str        # the grid's attack spec (name[:params]) this column shows
    eps: float
    label: str


@dataclass
class Results:
    """Episode returns by (env, method, attack spec, ε) → {seed: returns ``[episodes]``}."""

    spec: GridSpec
    scores: dict[tuple[str, str, str, float], dict[int, np.ndarray]] = field(default_factory=dict)
    status: dict[str, int] = field(default_factory=dict)      # cell status → count
    errors: list[tuple[str, str]] = field(default_factory=list)
    run_paths: dict[tuple[str, str], list[str]] = field(default_factory=dict)  # (env, method) → run dirs
    baseline: str | None = None  # the method P(improvement) is measured against; None: the first one

    def baseline_name(self) -> str:
        """The method the robust statistics compare against: `baseline`, else the spec's first
        implemented method."""
        if self.baseline is not None:
            return self.baseline
        return next((m.name for m in self.spec.methods if not m.missing), "baseline")

    def specs_of(self, attack: str) -> list[str]:
        """The grid's attack specs named `attack`, in spec order (``timed:budget=10``, ...)."""
        from ..experiments.cells import attack_specs

        return [a for a in attack_specs(self.spec) if a.split(":", 1)[0] == attack]

    def columns(self) -> list[Column]:
        """Per env, the spec's attack columns; an attack with several parameter settings gets a
        column per setting, one seen at several ε a column per ε."""
        out = []
        for env in self.spec.envs:
            for attack in self.spec.columns:
                specs = self.specs_of(attack)
                for sp in specs:
                    eps = sorted({k[3] for k in self.scores if k[0] == env and k[2] == sp})
                    label = ATTACK_LABELS.get(attack, attack)
                    if len(specs) > 1 and ":" in sp:
                        label += " " + sp.split(":", 1)[1]
                    if len(eps) > 1:
                        out += [Column(env, attack, sp, e, f"{label} ε {e:g}") for e in eps]
                    else:
                        out.append(Column(env, attack, sp, eps[0] if eps else float("nan"), label))
        return out

    def seed_means(self, env: str, method: str, col: Column) -> dict[int, float]:
        per_seed = self._get(env, method, col)
        return {s: float(np.mean(r)) for s, r in sorted(per_seed.items())}

    def _get(self, env: str, method: str, col: Column) -> dict[int, np.ndarray]:
        for (e, m, sp, eps), v in self.scores.items():
            if e == env and m == method and sp == col.spec and (np.isnan(col.eps) or np.isclose(eps, col.eps)):
                return v
        return {}


def collect(spec: GridSpec, db_path: str | Path, out_root: str | Path = "runs/bench",
            baseline: str | None = None) -> Results:
    """Every evaluation the cells of `spec` stored (a `worst` cell's member rows excluded:
    a column shows each attack's own cell). `baseline` names the method the robust statistics
    compare against (default: the first implemented one)."""
    from ..store import ResultsDB

    if baseline is not None:
        names = [m.name for m in spec.methods if not m.missing]
        if baseline not in names:
            raise AcoeError(f"baseline '{baseline}' is not an implemented method of grid {spec.name}"
                            f"{suggest(baseline, names)}; its methods: {', '.join(names)}")
    cells = {c["key"]: c for c in build_cells(spec, Path(out_root).resolve())}
    res = Results(spec, baseline=baseline)
    if not Path(db_path).exists():
        res.status = {"pending": len(cells)}
        return res
    with ResultsDB(db_path) as db:
        rows = {r["key"]: r for r in db.cells(spec.name)}
        for key, c in cells.items():
            row = rows.get(key)
            st = row["status"] if row is not None else "pending"
            res.status[st] = res.status.get(st, 0) + 1
            if st == "failed":
                res.errors.append((c["kind"] + " " + c["env"] + " " + c["method"], (row["error"] or "").splitlines()[0]))
            if c["kind"] == "train" and st == "done":
                res.run_paths.setdefault((c["env"], c["method"]), []).append(c["path"])
        keys = [k for k, c in cells.items() if c["kind"] == "eval"]
        for i in range(0, len(keys), 500):
            chunk = keys[i:i + 500]
            q = ",".join("?" * len(chunk))
            for ev in db.conn.execute(f"SELECT * FROM evaluations WHERE cell_key IN ({q}) ORDER BY id", chunk):
                c = cells[ev["cell_key"]]
                if ev["attack"] != c["attack"].split(":", 1)[0]:
                    continue
                returns = np.array([r["return"] for r in db.episodes(ev["id"])], dtype=np.float64)
                res.scores.setdefault((c["env"], c["method"], c["attack"], float(ev["eps"])), {})[c["run_seed"]] = returns
    return res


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
    """(columns, rows): rows are (method name, one cell per column); best mean per column bold."""
    cols = res.columns()
    rows = []
    for m in res.spec.methods:
        cells = []
        for col in cols:
            if m.missing:
                cells.append(TableCell(None, None, 0, text="—"))
                continue
            means = list(res.seed_means(col.env, m.name, col).values())
            if not means:
                cells.append(TableCell(None, None, 0, text="n/a"))
                continue
            mu, sd = float(np.mean(means)), float(np.std(means))
            text = f"{_fmt(mu)} ± {_fmt(sd, mu)}" if len(means) > 1 else _fmt(mu)  # one seed: no spread to show
            if len(means) < len(res.spec.seeds):  # a grid still running: say over how many
                text += f" ({len(means)}/{len(res.spec.seeds)})"
            cells.append(TableCell(mu, sd, len(means), text=text))
        rows.append((m.name, cells))
    for j in range(len(cols)):
        values = [r[1][j].mean for r in rows if r[1][j].mean is not None]
        if values:
            best = max(values)
            for r in rows:
                if r[1][j].mean is not None and np.isclose(r[1][j].mean, best):
                    r[1][j].bold = True
    return cols, rows


@dataclass
class RobustRow:
    env: str
    column: str
    method: str
    iqm: float
    low: float
    high: float
    p_improve: float | None
    n: int


def robust_table(res: Results, reps: int = 2000, seed: int = 0) -> list[RobustRow]:
    """IQM [95% CI] over seeds × episodes per (env, column, method), and P(method > baseline),
    the baseline being `res.baseline_name()`."""
    out = []
    methods = [m for m in res.spec.methods if not m.missing]
    if not methods:
        return out
    base = res.baseline_name()
    for col in res.columns():
        base_scores = res._get(col.env, base, col)
        pooled_base = np.concatenate(list(base_scores.values())) if base_scores else None
        for m in methods:
            per_seed = res._get(col.env, m.name, col)
            if not per_seed:
                continue
            strata = [per_seed[s] for s in sorted(per_seed)]
            pooled = np.concatenate(strata)
            lo, hi = stratified_bootstrap_ci(strata, reps=reps, seed=seed)
            p = None if m.name == base or pooled_base is None else probability_of_improvement(pooled, pooled_base)
            out.append(RobustRow(col.env, col.label, m.name, iqm(pooled), lo, hi, p, len(pooled)))
    return out


# -- renderers ----------------------------------------------------------------------------
def _missing_note(res: Results) -> str:
    missing = [m.name for m in res.spec.methods if m.missing]
    return f"— not implemented yet: {', '.join(missing)}." if missing else ""


def to_markdown(res: Results) -> str:
    cols, rows = results_table(res)
    head = ["Method"] + [f"{c.env} · {c.label}" for c in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * len(cols)) + "|"]
    for name, cells in rows:
        lines.append("| " + " | ".join([name] + [f"**{c.text}**" if c.bold else c.text for c in cells]) + " |")
    note = _missing_note(res)
    return "\n".join(lines) + "\n" + (f"\n{note}\n" if note else "")


def _tex_escape(s: str) -> str:
    return s.replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("&", r"\&").replace("%", r"\%") \
        .replace("#", r"\#").replace("ε", r"$\epsilon$").replace("λ", r"$\lambda$")


def to_latex(res: Results) -> str:
    cols, rows = results_table(res)
    envs = list(dict.fromkeys(c.env for c in cols))
    per_env = {e: [c for c in cols if c.env == e] for e in envs}
    lines = [r"\begin{tabular}{l" + "r" * len(cols) + "}", r"\toprule"]
    lines.append(" & " + " & ".join(rf"\multicolumn{{{len(per_env[e])}}}{{c}}{{{_tex_escape(e)}}}" for e in envs)
                 + r" \\")
    pos, rules = 2, []
    for e in envs:
        rules.append(rf"\cmidrule(lr){{{pos}-{pos + len(per_env[e]) - 1}}}")
        pos += len(per_env[e])
    lines.append("".join(rules))
    lines.append("Method & " + " & ".join(_tex_escape(c.label) for c in cols) + r" \\")
    lines.append(r"\midrule")
    for name, cells in rows:
        texts = []
        for c in cells:
            t = c.text.replace(" ± ", r"$\pm$").replace("—", "--")
            texts.append(rf"\textbf{{{t}}}" if c.bold else t)
        lines.append(_tex_escape(name) + " & " + " & ".join(texts) + r" \\")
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
            w.writerow([col.env, name, col.label, col.attack, "" if np.isnan(col.eps) else f"{col.eps:g}", c.seeds,
                        "" if c.mean is None else f"{c.mean:.6g}", "" if c.std is None else f"{c.std:.6g}",
                        int(c.bold), status])
    return buf.getvalue()


def robust_to_markdown(rows: list[RobustRow], baseline: str) -> str:
    lines = [f"| Env | Column | Method | IQM | 95% CI | P(> {baseline}) | n |", "|:---|:---|:---|---:|---:|---:|---:|"]
    for r in rows:
        p = "—" if r.p_improve is None else f"{r.p_improve:.2f}"
        lines.append(f"| {r.env} | {r.column} | {r.method} | {_fmt(r.iqm)} | [{_fmt(r.low, r.iqm)}, {_fmt(r.high, r.iqm)}] | {p} | {r.n} |")
    return "\n".join(lines) + "\n"


def robust_to_latex(rows: list[RobustRow], baseline: str) -> str:
    lines = [r"\begin{tabular}{lllrrrr}", r"\toprule",
             rf"Env & Column & Method & IQM & 95\% CI & P($>$ {_tex_escape(baseline)}) & $n$ \\", r"\midrule"]
    for r in rows:
        p = "--" if r.p_improve is None else f"{r.p_improve:.2f}"
        lines.append(rf"{_tex_escape(r.env)} & {_tex_escape(r.column)} & {_tex_escape(r.method)} & {_fmt(r.iqm)} & "
                     rf"[{_fmt(r.low)}, {_fmt(r.high)}] & {p} & {r.n} \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def robust_to_csv(rows: list[RobustRow]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["env", "column", "method", "iqm", "ci_low", "ci_high", "p_improvement", "n"])
    for r in rows:
        w.writerow([r.env, r.column, r.method, f"{r.iqm:.6g}", f"{r.low:.6g}", f"{r.high:.6g}",
                    "" if r.p_improve is None else f"{r.p_improve:.4f}", r.n])
    return buf.getvalue()


def status_line(res: Results) -> str:
    parts = [f"{n} {s}" for s, n in sorted(res.status.items())]
    return "cells: " + ", ".join(parts) if parts else "cells: none"


def spec_json(res: Results) -> str:
    return json.dumps(res.spec.raw, indent=2, sort_keys=True, default=str)
