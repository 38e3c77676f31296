"""One report per grid: tables (Markdown, LaTeX, CSV), plots, and a self-contained HTML page
(plots embedded as data URIs) plus a Markdown page, with the exact spec and package version.

The robust tables use rliable's statistics with the training run as the unit (see
`tables.robust_table`); `write_export(res, out, "rliable")` writes the runs × tasks score
matrices those statistics start from, for rliable's own functions."""

from __future__ import annotations

import base64
import csv
import html
import io
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import AcoeError
from ..core.files import atomic_write_text
from ..core.version import __version__
from . import plots
from .curves import budget_lines, curves_csv, curves_markdown
from .tables import (
    EXPORT_FIELDS,
    Results,
    certification_note,
    export_rows,
    results_table,
    robust_legend,
    robust_table,
    robust_to_csv,
    robust_to_latex,
    robust_to_markdown,
    score_matrices,
    spec_json,
    status_line,
    to_csv,
    to_latex,
    to_markdown,
)

FORMATS = ("md", "tex", "csv")
EXPORTS = ("rliable",)


def missing_note(res: Results) -> str:
    """A sentence naming the runs whose directory was not found ('' if none)."""
    if not res.missing_runs:
        return ""
    return (
        f"Training curves leave out {len(res.missing_runs)} run(s) whose directory was not found: "
        + ", ".join(res.missing_runs)
        + "."
    )


def write_tables(res: Results, out: Path, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """results.{md,tex,csv} and robust.{md,tex,csv} in `out`."""
    out.mkdir(parents=True, exist_ok=True)
    rows = robust_table(res)
    base = res.baseline_name()
    render = {
        "md": (to_markdown(res), robust_to_markdown(rows, base)),
        "tex": (to_latex(res), robust_to_latex(rows, base)),
        "csv": (to_csv(res), robust_to_csv(rows)),
    }
    paths = []
    for f in formats:
        for stem, text in zip(("results", "robust"), render[f]):
            p = out / f"{stem}.{f}"
            atomic_write_text(p, text)
            paths.append(p)
    if res.curves:  # learning curves: Markdown (with the budgets) and CSV
        for f, text in (("md", _curves_page(res)), ("csv", curves_csv(res))):
            if f in formats:
                atomic_write_text(out / f"curves.{f}", text)
                paths.append(out / f"curves.{f}")
    return paths


def _curves_page(res: Results) -> str:
    """The learning curves' tables, then the budget each reaches (when the spec names targets)."""
    budget = budget_lines(res)
    return (
        f"Clean return of each kept checkpoint ({res.spec.episodes} deterministic episodes, evaluation seed "
        f"{res.spec.eval_seed}): mean ± std over runs.\n\n"
        + curves_markdown(res)
        + ("\n**Budget**\n\n" + "\n".join(f"- {b}" for b in budget) + "\n" if budget else "")
    )


def _html_table(res: Results) -> str:
    cols, rows = results_table(res)
    envs = list(dict.fromkeys(c.env for c in cols))
    head1 = (
        "<tr><th></th>"
        + "".join(f'<th colspan="{sum(c.env == e for c in cols)}">{html.escape(e)}</th>' for e in envs)
        + "</tr>"
    )
    head2 = "<tr><th>Method</th>" + "".join(f"<th>{html.escape(c.label)}</th>" for c in cols) + "</tr>"
    body = []
    grey = {m.name for m in res.spec.methods if m.grey}
    for name, cells in rows:
        tds = "".join(
            f"<td>{'<b>' if c.bold else ''}{html.escape(c.text)}{'</b>' if c.bold else ''}</td>" for c in cells
        )
        style = ' style="color:#888"' if name in grey else ""
        body.append(f"<tr{style}><th>{html.escape(name)}</th>{tds}</tr>")
    return f'<table class="results"><thead>{head1}{head2}</thead><tbody>{"".join(body)}</tbody></table>'


def _html_robust(res: Results) -> str:
    rows = robust_table(res)
    base = res.baseline_name()
    out = [
        f"<tr><th>Env</th><th>Column</th><th>Method</th><th>n (runs)</th><th>IQM</th><th>95% CI (runs)</th>"
        f"<th>P(&gt; {html.escape(base)})</th><th>eval-noise CI (episodes)</th></tr>"
    ]

    def interval(lo, hi):
        return "—" if lo is None or hi is None else f"[{lo:.2f}, {hi:.2f}]"

    for r in rows:
        p = "—" if r.p_improve is None else f"{r.p_improve:.2f}"
        out.append(
            f"<tr><td>{html.escape(r.env)}</td><td>{html.escape(r.column)}</td><td>{html.escape(r.method)}</td>"
            f"<td>{r.n}</td><td>{r.iqm:.2f}</td><td>{interval(r.low, r.high)}</td><td>{p}</td>"
            f"<td>{interval(r.noise_low, r.noise_high)}</td></tr>"
        )
    legend = "".join(f"<li>{html.escape(t)}</li>" for t in robust_legend(rows, base))
    return f'<table class="robust">{"".join(out)}</table>\n<ul class="note legend">{legend}</ul>'


CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}
th:first-child{text-align:left}th[colspan]{text-align:center}pre{background:#f6f6f6;padding:1em;overflow:auto}img{max-width:100%}
.note{color:#666}"""


def write_report(res: Results, out: Path, formats: tuple[str, ...] = FORMATS) -> dict[str, list[Path]]:
    """Tables, plots (``plots/``), ``report.html`` and ``report.md`` in `out`."""
    out = Path(out)
    tables = write_tables(res, out, formats)
    figs = plots.all_plots(res, out / "plots")
    pngs = [p for p in figs if p.suffix == ".png"]
    missing = [m.name for m in res.spec.methods if m.missing]
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    errors = "".join(f"<li>{html.escape(w)}: {html.escape(e)}</li>" for w, e in res.errors)
    imgs = "".join(
        f'<figure><img alt="{p.stem}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        f"<figcaption>{p.stem}</figcaption></figure>"
        for p in pngs
    )
    budget_items = "".join(f"<li>{html.escape(b)}</li>" for b in budget_lines(res))
    curves_html = f"<h2>Learning curves</h2><ul>{budget_items}</ul>" if res.curves else ""
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>acoe report: {html.escape(res.spec.name)}</title>
<style>{CSS}</style></head><body>
<h1>acoe benchmark: {html.escape(res.spec.name)}</h1>
<p>{html.escape(res.spec.mirrors)}</p>
<p class="note">acoe {__version__} · generated {stamp} · {html.escape(status_line(res))} ·
mean ± std over seeds of the per-seed mean return ({res.spec.episodes} episodes each); best per column in bold; (k/n): k of the grid's n seeds have results so far</p>
<h2>Results</h2>{_html_table(res)}
{f'<p class="note">{html.escape(certification_note(res))}</p>' if certification_note(res) else ""}
{f'<p class="note">— not implemented yet: {html.escape(", ".join(missing))}</p>' if missing else ""}
<h2>Robust statistics</h2>
<p class="note">rliable's statistics with the training run as the unit: IQM of run scores, a 95% CI from resampling runs, probability of improvement over {html.escape(res.baseline_name())}.</p>
{_html_robust(res)}
{curves_html}
<h2>Plots</h2>{imgs or '<p class="note">no data to plot yet</p>'}
{f'<p class="note">{html.escape(missing_note(res))}</p>' if missing_note(res) else ""}
{f"<h2>Failed cells</h2><ul>{errors}</ul>" if errors else ""}
<h2>Grid spec</h2><p class="note">{html.escape(res.spec.source)}</p><pre>{html.escape(spec_json(res))}</pre>
</body></html>
"""
    atomic_write_text(out / "report.html", page)
    md = [
        f"# acoe benchmark: {res.spec.name}",
        "",
        res.spec.mirrors,
        "",
        f"acoe {__version__} · generated {stamp} · {status_line(res)}",
        "",
        "## Results",
        "",
        to_markdown(res),
        *([certification_note(res), ""] if certification_note(res) else []),
        "## Robust statistics",
        "",
        robust_to_markdown(robust_table(res), res.baseline_name()),
        *(["## Learning curves", "", _curves_page(res)] if res.curves else []),
        "## Plots",
        "",
    ]
    md += [f"![{p.stem}](plots/{p.name})" for p in pngs]
    md += ["", missing_note(res)] if missing_note(res) else []
    md += ["", "## Grid spec", "", "```json", spec_json(res), "```", ""]
    atomic_write_text(out / "report.md", "\n".join(md))
    return {"tables": tables, "plots": figs, "pages": [out / "report.html", out / "report.md"]}


def write_export(res: Results, out: Path, kind: str = "rliable") -> list[Path]:
    """``rliable.npz`` and ``rliable.csv`` in `out`.

    The NPZ holds one float array ``[runs, tasks]`` of run scores (mean return of a run's
    evaluation episodes) per method and column, under the key ``"METHOD|COLUMN"`` (COLUMN the
    table's column label, e.g. ``"PPO|MAD"``), plus ``tasks`` (env ids, the columns' order),
    ``run_seeds`` (the rows' order), ``methods`` and ``columns``; NaN where a run has no result
    yet. Load with ``np.load(path)`` (no pickle) and pass ``{m: d[f"{m}|{c}"] for m in methods}``
    to rliable. The CSV is the tidy form, one row per (env, method, column, run): ``env, method,
    column, attack, eps, eps_units, run_seed, run_uid, score, episodes``.
    """
    if kind not in EXPORTS:
        raise AcoeError(f"unknown export format '{kind}' (use {', '.join(EXPORTS)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mats, tasks, seeds = score_matrices(res)
    # Any: numpy's savez stub types **kwds like its keyword options (allow_pickle: bool)
    arrays: dict[str, Any] = {f"{m}|{c}": a for (m, c), a in mats.items()}
    arrays.update(
        tasks=np.array(tasks, dtype=str),
        run_seeds=np.array(seeds, dtype=np.int64),
        methods=np.array(list(dict.fromkeys(m for m, _ in mats)), dtype=str),
        columns=np.array(list(dict.fromkeys(c for _, c in mats)), dtype=str),
    )
    npz = out / "rliable.npz"
    tmp = npz.with_name(f".{npz.name}.tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    tmp.replace(npz)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=EXPORT_FIELDS, lineterminator="\n")
    w.writeheader()
    for row in export_rows(res):
        w.writerow({**row, "score": f"{row['score']:.10g}"})
    table = out / "rliable.csv"
    atomic_write_text(table, buf.getvalue())
    return [npz, table]
