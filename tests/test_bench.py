"""Benchmark grids: spec validation, local pool and Ray runs, resume, tables, statistics, report."""

import json
import re
import sqlite3
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from acoe.core.errors import AcoeError, AcoeWarning
from acoe.experiments import load_spec, preset_names, run_grid
from acoe.experiments.cells import build_cells, registered
from acoe.experiments.spec import parse_spec
from acoe.reporting.report import write_report
from acoe.reporting.stats import iqm, probability_of_improvement, stratified_bootstrap_ci
from acoe.reporting.tables import collect, results_table, robust_table, to_csv, to_latex, to_markdown
from acoe.runs.store import ResultsDB

TINY = {
    "version": 1,
    "name": "tiny",
    "mirrors": "a test grid",
    "envs": ["CartPole-v1"],
    "methods": [
        {"name": "PPO", "algo": "ppo"},
        {"name": "A2B", "algo": "a2b-ppo", "set": {"neighbours": 3}},
        {"name": "Example", "algo": "example-planned"},
    ],
    "seeds": 2,
    "steps": 512,
    "set": {"n_envs": 2, "n_steps": 128},
    "evaluation": {"episodes": 2, "seed": 0, "n_envs": 2, "attacks": ["none", "mad"]},
}


# -- specs ----------------------------------------------------------------------------------
def test_every_preset_loads_and_names_what_it_mirrors():
    names = preset_names()
    assert {
        "quick",
        "paper-highway",
        "paper-atari",
        "paper-mujoco",
        "ablation-eps",
        "ablation-lambda",
        "ablation-neighbours",
        "lstm",
        "long-horizon",
        "cacoe-hopper",
        "cacoe-hopper-5m",
    } <= set(names)
    for n in names:
        spec = load_spec(n)
        assert spec.mirrors and spec.methods and spec.envs
        assert spec.name == n  # its run directories and report go under OUT/<name>
    quick = load_spec("quick")
    assert [m.algo for m in quick.methods] == ["ppo", "a2b-ppo", "a3b-ppo"] and quick.steps == 300_000
    assert [m.name for m in load_spec("paper-mujoco").methods if m.missing] == []
    assert [m.name for m in load_spec("paper-atari").methods if m.missing] == []


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(envs=["CartPole-v1", "NoSuchEnv-v0"]), "tiny.envs[1]: unknown env 'NoSuchEnv-v0'"),
        (lambda d: d["methods"].append({"algo": "ppo2"}), "tiny.methods[3].algo: unknown method 'ppo2'"),
        (lambda d: d.update(colour="red"), "tiny.colour: unknown key"),
        (lambda d: d["evaluation"].update(attacks=["none", "mdd"]), "tiny.evaluation.attacks[1]: unknown attack 'mdd'"),
        (lambda d: d["methods"][1]["set"].update(neighbours=0), "tiny.methods[1] on CartPole-v1: neighbours must be"),
        (lambda d: d.update(seeds=0), "tiny.seeds: expected an integer ≥ 1"),
        (lambda d: d.update(columns=["pgd"]), "tiny.columns[0]: 'pgd' is not one of the grid's attacks"),
    ],
)
def test_bad_specs_are_refused_with_the_path_of_the_bad_entry(change, message):
    import copy

    data = copy.deepcopy(TINY)
    change(data)
    with pytest.raises(AcoeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        parse_spec(data, "tiny")


def test_dqn_on_a_continuous_env_is_refused_before_any_work():
    data = {**TINY, "envs": ["Pendulum-v1"], "methods": [{"name": "DQN", "algo": "dqn"}]}
    with pytest.raises(
        AcoeError, match=r"tiny.methods\[0\]: dqn needs a Discrete action space, but Pendulum-v1 has Box"
    ):
        parse_spec(data, "tiny")


def test_benchmarks_doc_names_every_method_of_baselines_cartpole():
    row = next(
        line
        for line in (Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md").read_text().splitlines()
        if line.startswith("| `baselines-cartpole` |")
    )
    spec = load_spec("baselines-cartpole")
    assert [m.name for m in spec.methods if m.name not in row] == []
    assert f"× {len(spec.seeds)} seeds" in row


def test_bench_cli_refusals(cli, tmp_path):
    code, _, err = cli("bench", "no-such-preset")
    assert code == 2 and "no preset or spec file 'no-such-preset'" in err
    code, out, _ = cli("bench", "--list")
    assert code == 0 and "paper-mujoco" in out and "Table 3" in out
    assert "missing (planned, not built): example-planned" in out  # only the tests' stand-in
    # each table once: one header each, one row per preset and per method
    from acoe.algorithms import methods

    first = [line.split("│")[1].strip() for line in out.splitlines() if line.startswith("│")]
    assert [line.split("┃")[1].strip() for line in out.splitlines() if line.startswith("┃")] == ["preset", "method"]
    names = [n for n in first if n]
    assert names == preset_names() + list(methods()) + ["example-planned"]
    assert out.count("methods; missing (planned, not built)") == 1
    code, _, err = cli("report", "--preset", "quick", "--db", str(tmp_path / "none.db"))
    assert code == 2 and "does not exist" in err
    code, _, err = cli("bench", "quick", "--threads", "0", "--db", str(tmp_path / "t.db"))
    assert code == 2 and "--threads must be at least 1, got 0" in err and not (tmp_path / "t.db").exists()
    code, _, err = cli("report", "--preset", "quick", "--format", "docx", "--db", str(tmp_path / "none.db"))
    assert code == 2 and "unknown table format 'docx'" in err


# -- statistics (hand-computed) ---------------------------------------------------------------
def test_iqm_cuts_a_quarter_from_each_end():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == 4.5  # mean of 3, 4, 5, 6
    assert iqm([8, 1, 100, 2, 3, -50, 4, 5]) == 3.5  # sorted: -50 1 2 3 4 5 8 100 → 2, 3, 4, 5
    assert iqm([1, 2, 3]) == 2.0  # ⌊3/4⌋ = 0 cut: the mean


def test_stratified_bootstrap_ci_hand_cases():
    # one stratum {0, 1}: resampled means are 0, 0.5 or 1 with probabilities ¼, ½, ¼ → 95% CI [0, 1]
    assert stratified_bootstrap_ci([[0.0, 1.0]], reps=4000) == (0.0, 1.0)
    # strata keep their sizes: always three 1s and three 5s → IQM of 1 1 1 5 5 5 cut 1 each end = 3
    assert stratified_bootstrap_ci([[5, 5, 5], [1, 1, 1]], reps=500) == (3.0, 3.0)
    lo, hi = stratified_bootstrap_ci([np.arange(50.0)], reps=2000, seed=1)
    assert lo < iqm(np.arange(50.0)) < hi


def test_probability_of_improvement():
    assert probability_of_improvement([2, 3], [1, 2]) == pytest.approx((1 + 1 + 1 + 0.5) / 4)
    assert probability_of_improvement([5], [1, 2, 3]) == 1.0
    assert probability_of_improvement([1, 1], [1, 1]) == 0.5


# -- tables from a fixture database -------------------------------------------------------------
@dataclass
class Ep:
    ret: float
    length: int = 10
    extras: dict = field(default_factory=dict)


RETURNS = {
    ("PPO", 0, "none"): [10, 20],
    ("PPO", 1, "none"): [30, 30],
    ("PPO", 0, "mad"): [5, 5],
    ("PPO", 1, "mad"): [7, 9],
    ("A2B", 0, "none"): [20, 20],
    ("A2B", 1, "none"): [24, 26],
    ("A2B", 0, "mad"): [18, 20],
    ("A2B", 1, "mad"): [21, 21],
}

GOLDEN_MD = """| Method | CartPole-v1 · Unperturbed | CartPole-v1 · MAD |
|:---|---:|---:|
| PPO | **22.50 ± 7.50** | 6.50 ± 1.50 |
| A2B | **22.50 ± 2.50** | **20.00 ± 1.00** |
| Example | — | — |

— not implemented yet: Example.
"""

GOLDEN_TEX = r"""\begin{tabular}{lrr}
\toprule
 & \multicolumn{2}{c}{CartPole-v1} \\
\cmidrule(lr){2-3}
Method & Unperturbed & MAD \\
\midrule
PPO & \textbf{22.50$\pm$7.50} & 6.50$\pm$1.50 \\
A2B & \textbf{22.50$\pm$2.50} & \textbf{20.00$\pm$1.00} \\
Example & -- & -- \\
\bottomrule
\end{tabular}
% — not implemented yet: Example.
"""


def _fill(spec, db_path, out, returns):
    """A database holding `spec`'s cells as done, evaluation returns from `returns(cell, ε)`."""
    cells = build_cells(spec, out)
    with ResultsDB(db_path) as db:
        db.register_cells(spec.name, [(c["key"], c["kind"], c) for c in cells])
        for c in cells:
            if c["kind"] == "train":
                meta = {
                    "uid": c["key"],
                    "env": c["env"],
                    "algo": c["algo"],
                    "seed": c["seed"],
                    "steps": 512,
                    "steps_done": 512,
                    "status": "finished",
                }
                db.upsert_run(meta, c["path"], {})
                db.finish_cell(c["key"], run_uid=c["key"], result={"path": c["path"]})
        for c in cells:
            if c["kind"] == "eval":
                rows = [
                    {
                        "run_uid": c["train"],
                        "seed": 0,
                        "attack": c["attack"].split(":")[0],
                        "eps": e,
                        "episodes": [Ep(r) for r in returns(c, e)],
                    }
                    for e in ([0.0] if c["attack"] == "none" else c["eps"] or [0.15])
                ]
                db.finish_cell(c["key"], run_uid=c["train"], evaluations=rows)


def test_eps_sweeps_and_attack_settings_get_their_own_columns_and_plots(tmp_path):
    data = {
        **TINY,
        "evaluation": {
            "episodes": 2,
            "attacks": ["none", "mad", "timed:budget=10", "timed:budget=20"],
            "eps": [0.1, 0.2],
        },
    }
    spec = parse_spec(data, "tiny")

    def returns(c, e):
        budget = {"timed:budget=10": 10, "timed:budget=20": 20}.get(c["attack"], 0)
        return [100 - 100 * e - budget + c["run_seed"], 100 - 100 * e - budget - c["run_seed"]]

    _fill(spec, tmp_path / "s.db", tmp_path / "bench", returns)
    res = collect(spec, tmp_path / "s.db", tmp_path / "bench")
    labels = [c.label for c in res.columns()]
    assert labels == [
        "Unperturbed",
        "MAD ε 0.1",
        "MAD ε 0.2",
        "Timed budget=10 ε 0.1",
        "Timed budget=10 ε 0.2",
        "Timed budget=20 ε 0.1",
        "Timed budget=20 ε 0.2",
    ]
    cols, rows = results_table(res)
    assert [c.text for c in rows[0][1]] == [
        "100 ± 0",
        "90.00 ± 0.00",
        "80.00 ± 0.00",
        "80.00 ± 0.00",
        "70.00 ± 0.00",
        "70.00 ± 0.00",
        "60.00 ± 0.00",
    ]
    from acoe.reporting import plots

    names = {p.name for p in plots.all_plots(res, tmp_path / "plots")}
    assert {"eps-cartpole-v1-mad.png", "strength-cartpole-v1-timed-budget.png", "training-cartpole-v1.png"} - names == {
        "training-cartpole-v1.png"
    }  # no curve.csv in a fixture


@pytest.fixture
def fixture_db(tmp_path):
    spec = parse_spec(TINY, "tiny")
    _fill(
        spec,
        tmp_path / "fixture.db",
        tmp_path / "bench",
        lambda c, e: RETURNS[(c["method"], c["run_seed"], c["attack"])],
    )
    return spec, tmp_path / "fixture.db", tmp_path / "bench"


def test_golden_markdown_latex_and_bold(fixture_db):
    spec, db_path, out = fixture_db
    res = collect(spec, db_path, out)
    assert to_markdown(res) == GOLDEN_MD
    assert to_latex(res) == GOLDEN_TEX
    cols, rows = results_table(res)
    assert [[c.bold for c in cells] for _, cells in rows] == [[True, False], [True, True], [False, False]]
    lines = to_csv(res).splitlines()
    assert lines[0] == "env,method,column,attack,eps,seeds,mean,std,bold,status"
    assert "CartPole-v1,A2B,MAD,mad,0.15,2,20,1,1,ok" in lines
    assert "CartPole-v1,Example,MAD,mad,0.15,0,,,0,missing" in lines


def test_a_greyed_row_is_never_best_and_is_shown_greyed(tmp_path):
    data = {
        **TINY,
        "methods": [
            {"name": "PPO", "algo": "ppo"},
            {"name": "A2B", "algo": "a2b-ppo", "grey": True, "set": {"neighbours": 3}},
        ],
    }
    spec = parse_spec(data, "tiny")
    _fill(spec, tmp_path / "g.db", tmp_path / "bench", lambda c, e: RETURNS[(c["method"], c["run_seed"], c["attack"])])
    res = collect(spec, tmp_path / "g.db", tmp_path / "bench")
    cols, rows = results_table(res)
    # A2B has the best MAD mean (20 > 6.5) but is greyed: PPO is marked best in both columns
    assert [[c.bold for c in cells] for _, cells in rows] == [[True, True], [False, False]]
    md = to_markdown(res)
    assert "| *A2B* | *22.50 ± 2.50* | *20.00 ± 1.00* |" in md and "greyed (never marked best): A2B." in md
    assert r"\textcolor{gray}{A2B}" in to_latex(res)
    with pytest.raises(AcoeError, match=r"tiny.methods\[1\].grey: expected true or false"):
        parse_spec({**data, "methods": [data["methods"][0], {**data["methods"][1], "grey": "yes"}]}, "tiny")


def test_cells_with_fewer_seeds_than_the_grid_say_how_many(fixture_db):
    spec, db_path, out = fixture_db
    spec3 = parse_spec({**TINY, "seeds": 3}, "tiny")  # same cells plus a seed 2 that has no results yet
    cols, rows = results_table(collect(spec3, db_path, out))
    assert [c.text for c in rows[0][1]] == ["22.50 ± 7.50 (2/3)", "6.50 ± 1.50 (2/3)"]
    cols, rows = results_table(collect(spec, db_path, out))
    assert rows[0][1][0].text == "22.50 ± 7.50"


def test_report_and_plots_from_the_fixture_database(fixture_db, tmp_path):
    spec, db_path, out = fixture_db
    paths = write_report(collect(spec, db_path, out), tmp_path / "report")
    page = (tmp_path / "report" / "report.html").read_text()
    assert "<b>20.00 ± 1.00</b>" in page and "not implemented yet: Example" in page and "data:image/png;base64," in page
    assert {p.name for p in paths["plots"]} >= {"robustness-cartpole-v1.png", "robustness-cartpole-v1.pdf"}
    assert (tmp_path / "report" / "robust.md").read_text().count("CartPole-v1") == 4
    assert (
        "![robustness-cartpole-v1](plots/robustness-cartpole-v1.png)" in (tmp_path / "report" / "report.md").read_text()
    )


def test_steps_labels_are_engineering_notation():
    from acoe.reporting.plots import steps_label

    assert [steps_label(x) for x in (0, 500, 2_000, 250_000, 1_000_000, 1_500_000, 2.5e7, 3e9)] == [
        "0",
        "500",
        "2k",
        "250k",
        "1M",
        "1.5M",
        "25M",
        "3B",
    ]


@pytest.mark.parametrize("end", [512, 300_000, 997_376, 5_000_000])
def test_training_plot_step_labels_do_not_touch(fixture_db, tmp_path, monkeypatch, end):
    from acoe.reporting import plots

    spec, db_path, out = fixture_db
    res = collect(spec, db_path, out)
    for paths in res.run_paths.values():
        for p in paths:
            Path(p).mkdir(parents=True, exist_ok=True)
            rows = [f"{int(end * i / 49)},{i + 1},{i % 7}.0,10,0.1" for i in range(50)]
            (Path(p) / "curve.csv").write_text("step,episode,return,length,wall_time\n" + "\n".join(rows) + "\n")
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, where, stem: figures.append(fig) or [])
    plots.training_curves(res, tmp_path / "plots")
    (fig,) = figures
    ax = fig.axes[0]
    fig.canvas.draw()
    lo, hi = ax.get_xlim()
    ticks = [(x, t) for x, t in zip(ax.get_xticks(), ax.get_xticklabels()) if lo <= x <= hi]
    assert 4 <= len(ticks) <= 7 and ticks[0][1].get_text() == "0"
    assert [t.get_text() for _, t in ticks] == [plots.steps_label(x) for x, _ in ticks]
    shown = [(t.get_text(), t.get_window_extent()) for _, t in ticks]
    gaps = [b.x0 - a.x1 for (_, a), (_, b) in zip(shown, shown[1:])]
    assert min(gaps) >= 2 * fig.dpi / 10  # at least 0.2 inch of white between neighbouring labels
    assert ax.xaxis.get_offset_text().get_text() == ""  # no "1e6" multiplier in the corner


def test_probability_of_improvement_is_measured_against_the_chosen_baseline(fixture_db, tmp_path):
    spec, db_path, out = fixture_db
    # the training run is the unit: 2 runs per method → IQM of run scores only, no CI, no P
    # (Unperturbed run scores: PPO [15, 30], A2B [20, 25]; P with 3 runs: tests/test_run_level_stats.py)
    rows = robust_table(collect(spec, db_path, out))
    assert {(r.column, r.method): (r.iqm, r.n, r.low, r.p_improve) for r in rows} == {
        ("Unperturbed", "PPO"): (22.5, 2, None, None),
        ("Unperturbed", "A2B"): (22.5, 2, None, None),
        ("MAD", "PPO"): (6.5, 2, None, None),
        ("MAD", "A2B"): (20.0, 2, None, None),
    }
    assert all(r.note == "n=2: CI and P need ≥ 3 runs per method" for r in rows)
    res = collect(spec, db_path, out, baseline="A2B")
    assert all(r.p_improve is None for r in robust_table(res))
    write_report(res, tmp_path / "report")
    robust_md = (tmp_path / "report" / "robust.md").read_text()
    assert (
        "| Env | Column | Method | n (runs) | IQM | 95% CI (runs) | P(> A2B) | eval-noise CI (episodes) |" in robust_md
    )
    assert "CI and P need ≥ 3 runs per method on both sides" in robust_md and "here: n=2." in robust_md
    with pytest.raises(
        AcoeError, match=r"baseline 'A2C' is not an implemented method of grid tiny \(did you mean: A2B"
    ):
        collect(spec, db_path, out, baseline="A2C")
    with pytest.raises(AcoeError, match="baseline 'Example' is not an implemented method"):
        collect(spec, db_path, out, baseline="Example")


# -- running grids ----------------------------------------------------------------------------
def _counts(db_path):
    c = sqlite3.connect(db_path)
    try:
        return (
            c.execute("SELECT COUNT(*), COUNT(DISTINCT cell_key) FROM evaluations").fetchone(),
            c.execute("SELECT COUNT(*) FROM runs").fetchone()[0],
            dict(c.execute("SELECT status, COUNT(*) FROM cells GROUP BY status").fetchall()),
        )
    finally:
        c.close()


@pytest.fixture(scope="module")
def local_grid(tmp_path_factory):
    root = tmp_path_factory.mktemp("grid")
    spec = parse_spec(TINY, "tiny")
    outcome = run_grid(spec, root / "g.db", root / "bench", workers=2, progress=False, log=lambda line: None)
    return spec, root, outcome


def test_tiny_grid_on_the_local_pool(local_grid):
    spec, root, outcome = local_grid
    assert outcome.cells == 12 and outcome.done == 12 and not outcome.failed  # 4 runs + 4 × (none, mad)
    (rows, distinct), runs, status = _counts(root / "g.db")
    assert rows == distinct == 8 and runs == 4 and status == {"done": 12}
    res = collect(spec, root / "g.db", root / "bench")
    assert all(len(v) == 2 for v in res.scores.values()) and len(res.scores) == 4


def test_a_cell_finished_by_another_process_is_not_run_again(local_grid):
    from acoe.experiments.cells import execute

    spec, root, _ = local_grid
    cell = next(c for c in build_cells(spec, (root / "bench").resolve()) if c["kind"] == "eval")
    with ResultsDB(root / "g.db") as db:
        before = dict(db.cell(cell["key"]))
    result = execute(cell, str(root / "g.db"))
    assert result["status"] == "done" and result["elsewhere"]
    with ResultsDB(root / "g.db") as db:
        assert dict(db.cell(cell["key"])) == before  # not restarted: same attempts, same times


def test_a_training_cell_another_process_runs_is_left_to_it(tmp_path, hold_lock):
    from pathlib import Path

    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    train_cell = next(c for c in build_cells(spec, (tmp_path / "bench").resolve()) if c["kind"] == "train")
    path = Path(train_cell["path"])
    proc = hold_lock(path.with_name(f".{path.name}.lock"))
    lines: list[str] = []
    outcome = run_grid(spec, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lines.append)
    proc.kill()
    proc.wait()
    assert outcome.busy == 3 and outcome.done == 0 and not outcome.failed  # the run and its 2 evaluations
    assert any(line.startswith("busy") and f"process {proc.pid}" in line for line in lines)
    with ResultsDB(tmp_path / "g.db") as db:
        assert {r["status"] for r in db.cells("tiny")} == {"pending"}  # nothing marked failed
    outcome = run_grid(spec, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lambda line: None)
    assert outcome.done == 3


def test_a_grid_shares_the_cells_of_another_by_key_and_reads_them_where_they_are(local_grid, tmp_path):
    import shutil

    spec, root, _ = local_grid
    shutil.copytree(root, tmp_path / "r")  # a copy of the fixture's results folder: database and runs
    root, tmp_path = tmp_path / "r", tmp_path / "r"
    other = parse_spec(
        {
            **TINY,
            "name": "tiny-b",
            "methods": TINY["methods"][:1],
            "evaluation": {**TINY["evaluation"], "attacks": ["none", "random"]},
        },
        "tiny-b",
    )
    cells = build_cells(other, (tmp_path / "bench").resolve())
    with ResultsDB(tmp_path / "g.db") as db:
        db.register_cells(other.name, [(c["key"], c["kind"], c) for c in cells])
        rows = registered(db, cells)
    trains = [c for c in cells if c["kind"] == "train"]
    assert {rows[c["key"]]["grid"] for c in trains} == {"tiny"}  # registered first by the other grid
    assert all(c["path"].startswith(str((root / "bench" / "tiny").resolve())) for c in trains)
    outcome = run_grid(other, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lambda line: None)
    # the 2 PPO runs and their clean evaluations are the other grid's; only `random` runs here
    assert (outcome.skipped, outcome.done, outcome.failed) == (4, 2, [])
    assert not (tmp_path / "bench" / "tiny-b").exists() or not any(
        p.name.startswith("cartpole") for p in (tmp_path / "bench" / "tiny-b").iterdir()
    )
    res = collect(other, tmp_path / "g.db", tmp_path / "bench")
    assert sorted(res.run_paths[("CartPole-v1", "PPO")]) == sorted(c["path"] for c in trains)
    assert {k[2] for k in res.scores} == {"none", "random"} and all(len(v) == 2 for v in res.scores.values())


def _same_scores(a, b) -> bool:
    return a.keys() == b.keys() and all(
        a[k].keys() == b[k].keys() and all(np.array_equal(a[k][s], b[k][s]) for s in a[k]) for k in a
    )


def test_a_results_folder_copied_elsewhere_reports_the_same_numbers(local_grid, tmp_path, cli):
    import shutil
    import warnings

    import yaml

    spec, root, _ = local_grid
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every run directory is found, inside the results folder
        before = collect(spec, root / "g.db", root / "bench")
    first, second = tmp_path / "first", tmp_path / "elsewhere" / "second"
    shutil.copytree(root, first)
    shutil.copytree(first, second)
    shutil.rmtree(first)  # the folder the copy was made from is gone
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        after = collect(spec, second / "g.db", second / "bench")
    assert after.status == before.status == {"done": 12} and len(after.scores) == 4
    assert _same_scores(after.scores, before.scores) and to_markdown(after) == to_markdown(before)
    here = str(second.resolve())
    assert all(p.startswith(here) for v in after.run_paths.values() for p in v)
    assert {k: sorted(v) for k, v in after.run_paths.items()} == {
        k: sorted(p.replace(str(root.resolve()), here) for p in v) for k, v in before.run_paths.items()
    }
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    code, out, err = cli(
        "report",
        "--preset",
        str(tmp_path / "tiny.yaml"),
        "--db",
        str(second / "g.db"),
        "--out",
        str(second / "bench"),
        "--format",
        "md",
    )
    assert code == 0 and "warning" not in err, err
    report = second / "bench" / "tiny" / "report"
    assert (report / "results.md").read_text() == to_markdown(before)
    assert "training-cartpole-v1.png" in {p.name for p in (report / "plots").iterdir()}  # every run's curve.csv


def test_a_report_names_the_runs_whose_directory_is_missing(local_grid, tmp_path):
    import shutil

    from acoe.core.errors import AcoeWarning

    spec, root, _ = local_grid
    shutil.copytree(root, tmp_path / "r")
    before = collect(spec, tmp_path / "r" / "g.db", tmp_path / "r" / "bench")
    gone = before.run_paths[("CartPole-v1", "PPO")][0]
    shutil.rmtree(gone)
    with pytest.warns(AcoeWarning, match="1 run directory not found") as caught:
        res = collect(spec, tmp_path / "r" / "g.db", tmp_path / "r" / "bench")
    assert res.missing_runs == [gone] and gone in str(caught[0].message) and not res.outside_runs
    assert _same_scores(res.scores, before.scores)  # its evaluations stay in the tables
    write_report(res, tmp_path / "report")
    assert gone in (tmp_path / "report" / "report.md").read_text()


def test_killed_grid_resumes_with_one_row_per_cell(local_grid, tmp_path):
    spec, _, _ = local_grid
    seen = []

    def kill_after_six(line):
        seen.append(line)
        if sum(line.startswith("done") for line in seen) == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_grid(spec, tmp_path / "g.db", tmp_path / "bench", workers=1, progress=False, log=kill_after_six)
    (rows, _), runs, status = _counts(tmp_path / "g.db")
    assert status.get("done") == 6 and rows == 4 and runs == 2  # 2 runs, each evaluated as soon as it is done
    # a done evaluation forced back to `running` (as a kill mid-cell leaves it) runs again
    with ResultsDB(tmp_path / "g.db") as db:
        db.start_cell(next(r["key"] for r in db.cells() if r["kind"] == "eval" and r["status"] == "done"))
    outcome = run_grid(spec, tmp_path / "g.db", tmp_path / "bench", workers=1, progress=False, log=lambda line: None)
    assert not outcome.failed
    (rows, distinct), runs, status = _counts(tmp_path / "g.db")
    assert rows == distinct == 8 and runs == 4 and status == {"done": 12}
    assert run_grid(spec, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lambda line: None).skipped == 12


def test_a_run_killed_before_its_first_checkpoint_restarts_without_a_stale_row(tmp_path):
    from acoe.experiments.cells import execute
    from acoe.runs.config import resolve_config
    from acoe.runs.rundir import RunDir

    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    cell = next(c for c in build_cells(spec, (tmp_path / "bench").resolve()) if c["kind"] == "train")
    with ResultsDB(tmp_path / "g.db") as db:
        db.register_cells("tiny", [(cell["key"], cell["kind"], cell)])
        cfg = resolve_config(
            cell["env"], cell["algo"], overrides=cell["set"], extra={"steps": cell["steps"], "seed": cell["seed"]}
        )
        killed = RunDir.create(Path(cell["path"]), cfg)  # what a kill before the first checkpoint leaves
        db.upsert_run(killed.meta, killed.path, cfg.to_dict())
    assert execute(cell, str(tmp_path / "g.db"))["status"] == "done"
    with ResultsDB(tmp_path / "g.db") as db:
        rows = [r for r in db.runs() if db.run_path(r) == Path(cell["path"]).resolve()]
        assert len(rows) == 1 and rows[0]["uid"] != killed.uid and rows[0]["status"] == "finished"
        assert rows[0]["uid"] == db.cell(cell["key"])["run_uid"]
        assert not db.forget_run(rows[0]["uid"])  # a cell refers to it: kept


def test_same_table_on_a_local_ray(tmp_path):
    pytest.importorskip("ray")
    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    local = run_grid(spec, tmp_path / "l.db", tmp_path / "bench", progress=False, log=lambda line: None)
    on_ray = run_grid(
        spec, tmp_path / "r.db", tmp_path / "bench-ray", workers=2, ray=True, progress=False, log=lambda line: None
    )
    assert local.done == on_ray.done == 3 and not on_ray.failed
    table = to_markdown(collect(spec, tmp_path / "l.db", tmp_path / "bench"))
    assert "n/a" not in table
    assert to_markdown(collect(spec, tmp_path / "r.db", tmp_path / "bench-ray")) == table


def test_a_failing_cell_is_logged_and_does_not_stop_the_grid(tmp_path, monkeypatch):
    data = {**TINY, "seeds": 1, "methods": [{"name": "PPO", "algo": "ppo"}]}
    spec = parse_spec(data, "tiny")
    import acoe.experiments.cells as cells_mod

    real = cells_mod._evaluate

    def broken(cell, db):
        if cell["attack"] == "mad":
            raise RuntimeError("attack exploded")
        return real(cell, db)

    monkeypatch.setattr(cells_mod, "_evaluate", broken)
    outcome = run_grid(spec, tmp_path / "f.db", tmp_path / "bench", progress=False, log=lambda line: None)
    assert outcome.done == 2 and len(outcome.failed) == 1 and "attack exploded" in outcome.failed[0][1]
    monkeypatch.setattr(cells_mod, "_evaluate", real)
    outcome = run_grid(spec, tmp_path / "f.db", tmp_path / "bench", progress=False, log=lambda line: None)
    assert outcome.done == 1 and outcome.skipped == 2 and not outcome.failed


def test_ray_missing_names_the_extra(monkeypatch):
    import builtins

    from acoe.experiments.runner import RayPool

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(AcoeError, match=r"pip install 'acoe\[ray\]'"):
        RayPool(None, 2)


def test_ready_evaluations_start_before_training_and_training_longest_first(tmp_path):
    from acoe.experiments.runner import _priority

    data = {
        **TINY,
        "seeds": 1,
        "steps": 500,
        "set": {},
        "methods": [
            {"name": "PPO", "algo": "ppo"},
            {"name": "long PPO", "algo": "ppo", "steps": 900},
            {"name": "A2B", "algo": "a2b-ppo"},
        ],  # registered cost 1.3: 650 weighted steps
        "adversaries": [{"kind": "rs", "steps": 256, "eps": 0.1, "methods": ["PPO"]}],
        "evaluation": {"episodes": 2, "attacks": ["none"], "certify": [0.1]},
    }
    cells = build_cells(parse_spec(data, "tiny"), tmp_path)
    order = [(c["kind"], c["method"]) for c in sorted(cells, key=_priority)]
    assert order[:7] == [
        ("eval", "PPO"),
        ("eval", "PPO"),
        ("eval", "long PPO"),
        ("eval", "A2B"),
        ("certify", "PPO"),
        ("certify", "long PPO"),
        ("certify", "A2B"),
    ]
    assert order[7:] == [("train", "long PPO"), ("train", "A2B"), ("train", "PPO"), ("adversary", "PPO")]


def test_training_order_weighs_a_method_by_its_cost_for_the_cells_settings(tmp_path):
    """A3B's cost follows its profile (official 3.5, reference 2.7, paper 1.5) and SA-PPO's its
    solver (convex 2.0, SGLD 1.9): at equal steps the official recipe starts first."""
    from acoe.algorithms import get_algo
    from acoe.experiments.runner import _priority

    data = {
        **TINY,
        "envs": ["Pendulum-v1"],
        "seeds": 1,
        "steps": 500,
        "set": {},
        "methods": [
            {"name": "A3B", "algo": "a3b-ppo"},
            {"name": "SGLD", "algo": "sa-ppo"},
            {"name": "reference", "algo": "a3b-ppo", "set": {"profile": "reference"}},
            {"name": "convex", "algo": "sa-ppo", "set": {"solver": "convex"}},
            {"name": "official", "algo": "a3b-ppo", "set": {"profile": "official"}},
            {"name": "PPO", "algo": "ppo"},
        ],
        "evaluation": {"episodes": 2, "attacks": ["none"]},
    }
    cells = [c for c in build_cells(parse_spec(data, "tiny"), tmp_path) if c["kind"] == "train"]
    assert [c["method"] for c in sorted(cells, key=_priority)] == [
        "official",
        "reference",
        "convex",
        "SGLD",
        "A3B",
        "PPO",
    ]
    assert get_algo("a3b-ppo").cost_for() == 1.5 and get_algo("sa-ppo").cost_for() == 1.9  # their defaults


def test_a_spec_priority_starts_its_rows_first_seed_by_seed(tmp_path):
    """`priority: [PPO, official]`: seed 0 of PPO then of official on each env, then seed 1,
    then the other rows by cost; the cell keys are those of the spec without it."""
    from acoe.experiments.runner import _priority

    data = {
        **TINY,
        "envs": ["Pendulum-v1", "MountainCarContinuous-v0"],
        "seeds": 2,
        "steps": 500,
        "set": {},
        "methods": [
            {"name": "SGLD", "algo": "sa-ppo"},
            {"name": "official", "algo": "a3b-ppo", "set": {"profile": "official"}},
            {"name": "PPO", "algo": "ppo"},
        ],
        "evaluation": {"episodes": 2, "attacks": ["none"]},
    }
    plain = build_cells(parse_spec(data, "tiny"), tmp_path)
    cells = build_cells(parse_spec({**data, "priority": ["PPO", "official"]}, "tiny"), tmp_path)
    assert [c["key"] for c in cells] == [c["key"] for c in plain]
    train = [c for c in cells if c["kind"] == "train"]
    order = [(c["seed"], c["env"][:4], c["method"]) for c in sorted(train, key=_priority)]
    assert order[:8] == [
        (0, "Pend", "PPO"),
        (0, "Pend", "official"),
        (0, "Moun", "PPO"),
        (0, "Moun", "official"),
        (1, "Pend", "PPO"),
        (1, "Pend", "official"),
        (1, "Moun", "PPO"),
        (1, "Moun", "official"),
    ]
    assert {m for _, _, m in order[8:]} == {"SGLD"}  # the rest after, longest first
    for bad, message in (
        (["PPO", "PP0"], r"tiny.priority\[1\]: the grid has no method 'PP0'"),
        (["PPO", "PPO"], "tiny.priority: a method is named twice"),
        ("PPO", "tiny.priority: expected a list"),
    ):
        with pytest.raises(AcoeError, match=message):
            parse_spec({**data, "priority": bad}, "tiny")


def test_steps_to_go_count_every_phase_run_and_what_a_run_has_done(tmp_path):
    from acoe.experiments.cells import steps_to_go
    from acoe.runs.config import resolve_config
    from acoe.runs.rundir import RunDir

    data = {
        **TINY,
        "seeds": 1,
        "steps": 500,
        "methods": [
            {"name": "DQN", "algo": "dqn"},
            {"name": "CARRL", "algo": "carrl", "from": "DQN"},
            {"name": "BCL", "algo": "bcl-dqn", "set": {"bcl_phases": 3, "bcl_runs": 2}},
        ],
        "set": {},
        "adversaries": [{"kind": "rs", "steps": 256, "eps": 0.1, "methods": ["DQN"]}],
    }
    every = build_cells(parse_spec(data, "tiny"), tmp_path)
    assert [steps_to_go(c) for c in every if c["kind"] == "adversary"] == [256]  # no checkpoints: all of it
    cells = {c["method"]: c for c in every if c["kind"] == "train"}
    assert steps_to_go(cells["DQN"]) == 500 and steps_to_go(cells["CARRL"]) == 0  # a wrap trains nothing
    assert steps_to_go(cells["BCL"]) == 3 * 2 * 500  # every phase's every run, at most
    dqn = cells["DQN"]
    run = RunDir.create(Path(dqn["path"]), resolve_config(dqn["env"], dqn["algo"], extra={"steps": 500}))
    run.save_meta(steps_done=200)
    assert steps_to_go(dqn) == 300  # a killed run resumes: only the rest is to go
    (Path(dqn["path"]) / "run.json").write_text("{not json")
    assert steps_to_go(dqn) == 500  # an unreadable run starts over


def test_bench_cli_end_to_end(cli, tmp_path):
    import yaml

    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({**TINY, "seeds": 1}))
    code, out, err = cli("bench", "tiny.yaml", "--db", "b.db", "--out", "bench", "--no-progress")
    assert code == 0, err
    assert "PPO" in out and "Unperturbed" in out and (tmp_path / "bench" / "tiny" / "report" / "report.html").is_file()
    code, out, _ = cli("bench", "tiny.yaml", "--db", "b.db", "--out", "bench", "--dry-run", "--seeds", "2")
    assert code == 0 and out.count("done ") == 6 and out.count("new ") == 6
    assert "12 cells, 6 done; 1,024 training steps to go" in out
    # a part of the grid: only PPO's seed 1 runs, the report still covers every method
    code, out, err = cli(
        "bench",
        "tiny.yaml",
        "--db",
        "b.db",
        "--out",
        "bench",
        "--no-progress",
        "--seeds",
        "2",
        "--method",
        "PPO",
        "--seed",
        "1",
    )
    assert code == 0, err
    assert "3 of 3 cells to run" in err and "A2B" in out
    code, out, _ = cli("bench", "tiny.yaml", "--db", "b.db", "--out", "bench", "--dry-run", "--seeds", "2")
    left = [line for line in out.splitlines() if line.startswith("pending")]
    assert out.count("done ") == 9 and len(left) == 3 and all("A2B s1" in line for line in left)
    code, _, err = cli("bench", "tiny.yaml", "--db", "b.db", "--method", "PP0", "--dry-run")
    assert code == 2 and "grid tiny has no method 'PP0' (did you mean: PPO?)" in err
    code, _, err = cli("bench", "tiny.yaml", "--db", "b.db", "--seed", "3", "--dry-run")
    assert code == 2 and "grid tiny has no seed 3" in err
    code, out, err = cli("report", "--preset", "tiny.yaml", "--db", "b.db", "--out", "bench", "--format", "md")
    assert code == 0, err
    assert "results.md" in out and (tmp_path / "bench" / "tiny" / "report" / "results.md").is_file()


def _chromium():
    import shutil

    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def test_report_opens_in_headless_chromium_and_shows_its_tables(fixture_db, tmp_path):
    """Screenshot test: the page loads without console errors, the DOM holds both tables and
    the screenshot is not blank. (.ci/run installs Debian's chromium.)"""
    import subprocess

    from PIL import Image

    browser = _chromium()
    if browser is None:
        pytest.skip("needs Debian's chromium (apt-get install chromium; .ci/run installs it)")
    spec, db_path, out = fixture_db
    write_report(collect(spec, db_path, out), tmp_path / "report")
    page = (tmp_path / "report" / "report.html").resolve().as_uri()
    flags = [
        browser,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--hide-scrollbars",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    dom = subprocess.run(
        flags + ["--enable-logging=stderr", "--v=0", "--dump-dom", page], capture_output=True, text=True, timeout=120
    )
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert '<table class="results">' in dom.stdout and '<table class="robust">' in dom.stdout
    assert "<b>20.00 ± 1.00</b>" in dom.stdout
    assert "Uncaught" not in dom.stderr and "CONSOLE" not in dom.stderr, dom.stderr[-2000:]
    shot = tmp_path / "shot.png"
    run = subprocess.run(
        flags + [f"--screenshot={shot}", "--window-size=1200,900", page], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    img = np.asarray(Image.open(shot).convert("L"))
    assert img.shape == (900, 1200)
    dark = (img < 128).mean()
    assert 0.005 < dark < 0.5, dark  # text and table rules on a white page


def test_learned_adversaries_are_cells_and_their_levels_columns(tmp_path):
    data = {
        **TINY,
        "seeds": 1,
        "methods": [{"name": "PPO", "algo": "ppo"}],
        "evaluation": {"episodes": 2, "attacks": ["none"]},
        "adversaries": [{"kind": "rs", "steps": 256, "eps": 0.1, "levels": [1, 5]}],
    }
    spec = parse_spec(data, "tiny")
    kinds = [(c["kind"], c.get("attack")) for c in build_cells(spec, tmp_path / "bench")]
    assert kinds == [
        ("train", None),
        ("adversary", None),
        ("eval", "none"),
        ("eval", "rs:level=1"),
        ("eval", "rs:level=5"),
    ]
    outcome = run_grid(spec, tmp_path / "a.db", tmp_path / "bench", progress=False, log=lambda line: None)
    assert outcome.done == 5 and not outcome.failed, outcome.failed
    res = collect(spec, tmp_path / "a.db", tmp_path / "bench")
    assert [c.label for c in res.columns()] == ["Unperturbed", "RS level=1", "RS level=5"]
    assert all(c.text != "n/a" for _, cells in results_table(res)[1] for c in cells)
    with pytest.raises(AcoeError, match=r"tiny.adversaries\[0\].levels: attacker levels run from 1 to 5"):
        parse_spec({**data, "adversaries": [{"kind": "rs", "levels": [6]}]}, "tiny")


def test_a_learned_adversary_can_attack_only_some_rows(tmp_path):
    data = {
        **TINY,
        "seeds": 1,
        "methods": TINY["methods"][:2],
        "evaluation": {"episodes": 2, "attacks": ["none"]},
        "adversaries": [{"kind": "rs", "steps": 256, "eps": 0.1, "methods": ["A2B"]}],
    }
    spec = parse_spec(data, "tiny")
    assert spec.name == "tiny"  # the grid keeps its name (not the last method the adversary names)
    cells = build_cells(spec, tmp_path / "bench")
    assert {c["grid"] for c in cells} == {"tiny"}
    assert all(Path(c["path"]).is_relative_to(tmp_path / "bench" / "tiny") for c in cells if "path" in c)
    assert [(c["kind"], c["method"]) for c in cells if c["kind"] == "adversary"] == [("adversary", "A2B")]
    assert sorted((c["method"], c["attack"]) for c in cells if c["kind"] == "eval") == [
        ("A2B", "none"),
        ("A2B", "rs"),
        ("PPO", "none"),
    ]
    every = build_cells(
        parse_spec({**data, "adversaries": [{"kind": "rs", "steps": 256, "eps": 0.1}]}, "tiny"), tmp_path / "bench"
    )
    assert {c["key"] for c in cells} < {c["key"] for c in every}  # the same keys as without `methods`
    with pytest.raises(AcoeError, match=r"tiny.adversaries\[0\].methods\[0\]: the grid has no method 'A3B'"):
        parse_spec({**data, "adversaries": [{"kind": "rs", "methods": ["A3B"]}]}, "tiny")


def test_an_adversarys_training_settings_are_part_of_its_cell(tmp_path):
    """`set:` reaches the adversary cell and its key; without it the key is the one grids made
    before settings existed (hand-computed from the old content), so done cells stay done."""
    import hashlib
    import json

    data = {
        **TINY,
        "seeds": 1,
        "methods": [{"name": "PPO", "algo": "ppo"}],
        "evaluation": {"episodes": 2, "attacks": ["none"]},
        "adversaries": [{"kind": "paad", "steps": 256, "eps": 0.1}],
    }
    plain = next(c for c in build_cells(parse_spec(data, "tiny"), tmp_path / "b") if c["kind"] == "adversary")
    old = {"train": plain["train"], "adversary_kind": "paad", "steps": 256, "eps": 0.1, "seed": 0}
    assert plain["key"] == "adversary-" + hashlib.sha256(json.dumps(old, sort_keys=True).encode()).hexdigest()[:16]
    assert "training" not in plain
    tuned = {
        **data,
        "adversaries": [{"kind": "paad", "steps": 256, "eps": 0.1, "set": {"lr": 1e-3, "normalize_reward": True}}],
    }
    cell = next(c for c in build_cells(parse_spec(tuned, "tiny"), tmp_path / "b") if c["kind"] == "adversary")
    assert cell["training"] == {"lr": "0.001", "normalize_reward": "true"} and cell["key"] != plain["key"]
    with pytest.raises(AcoeError, match=r"tiny.adversaries\[0\].set: unknown parameter 'learning_rate'.*did you mean"):
        parse_spec({**data, "adversaries": [{"kind": "paad", "set": {"learning_rate": 1e-3}}]}, "tiny")
    with pytest.raises(AcoeError, match=r"tiny.adversaries\[0\].set: rs adversaries take no training settings"):
        parse_spec({**data, "adversaries": [{"kind": "rs", "set": {"lr": 1e-3}}]}, "tiny")


def test_a_grid_evaluates_existing_runs_without_training_them(cartpole_run, tmp_path):
    """`runs:` (e.g. from `acoe import`) stand for the grid's seeds in order: their cells record the
    run as it is, their evaluations are the grid's, and nothing is trained or written beside them."""
    import shutil

    mine = tmp_path / "mine"
    shutil.copytree(cartpole_run, mine)
    before = sorted(p.name for p in tmp_path.iterdir())
    data = {
        **TINY,
        "methods": [{"name": "Mine", "runs": [str(mine)]}],
        "seeds": 2,
        "evaluation": {**TINY["evaluation"], "attacks": ["none"]},
    }
    spec = parse_spec(data, "tiny")
    cells = build_cells(spec, tmp_path / "bench")
    assert [c["kind"] for c in cells] == ["train", "eval"]  # one run for two seeds: seed 0 only
    assert cells[0]["existing"] and cells[0]["path"] == str(mine.resolve())
    db = tmp_path / "res" / "g.db"  # its results folder does not hold the run: the report says so
    outcome = run_grid(spec, db, tmp_path / "bench", progress=False, log=lambda line: None)
    assert outcome.done == 2 and not outcome.failed
    with pytest.warns(
        AcoeWarning,
        match=f"1 run directory is read from outside the results folder {tmp_path.resolve() / 'res'}: {mine.resolve()}",
    ):
        res = collect(spec, db, tmp_path / "bench")
    assert res.outside_runs == [str(mine.resolve())] and not res.missing_runs
    with ResultsDB(db) as store:
        assert [r["path"] for r in store.runs()] == [str(mine.resolve())]  # outside: stored absolute
    (scores,) = res.scores.values()
    assert list(scores) == [0] and len(scores[0]) == 2
    assert not (mine / "checkpoints" / "step-000000004096").exists()  # not trained further
    assert not (set(p.name for p in tmp_path.iterdir()) - set(before) - {"bench", "res"})
    with pytest.raises(AcoeError, match="runs of one method|is a CartPole-v1 run|not one of the grid's envs"):
        parse_spec({**data, "methods": [{"name": "Mine", "runs": {"Acrobot-v1": [str(mine)]}}]}, "tiny")
    with pytest.raises(AcoeError, match="3 runs for 2 seeds"):
        parse_spec({**data, "methods": [{"name": "Mine", "runs": [str(mine)] * 3}]}, "tiny")
    with pytest.raises(AcoeError, match=r"methods\[0\]\.runs\.CartPole-v1\[0\]"):
        parse_spec({**data, "methods": [{"name": "Mine", "runs": [str(tmp_path / "nowhere")]}]}, "tiny")


WRAP = {
    **TINY,
    "methods": [
        {"name": "PPO", "algo": "ppo"},
        {"name": "CARRL", "algo": "carrl-ppo", "from": "PPO", "set": {"carrl_eps": 0.02}},
    ],
    "seeds": 1,
    "evaluation": {**TINY["evaluation"], "attacks": ["none"]},
}


@pytest.mark.parametrize(
    "method, message",
    [
        ({"name": "C", "algo": "carrl-ppo", "from": "DQN"}, r"tiny.methods\[1\].from: no method 'DQN' listed before"),
        ({"name": "C", "algo": "a2b-ppo", "from": "PPO"}, r"from: a2b-ppo trains its own networks"),
        ({"name": "C", "algo": "carrl", "from": "PPO"}, r"from: carrl wraps runs of dqn, but 'PPO' is ppo"),
        (
            {"name": "C", "algo": "carrl-ppo", "from": "PPO", "set": {"learning_rate": 0.1}},
            r"tiny.methods\[1\].set: .* set only carrl-ppo's own keys \(carrl_bound, carrl_eps\), not learning_rate",
        ),
        ({"name": "C", "algo": "carrl-ppo", "from": "PPO", "steps": 100}, r"tiny.methods\[1\].steps: unknown key"),
    ],
)
def test_a_method_from_another_rows_runs_is_checked_before_any_work(method, message):
    with pytest.raises(AcoeError, match=message):
        parse_spec({**WRAP, "methods": [WRAP["methods"][0], method]}, "tiny")


def test_a_method_from_another_rows_runs_wraps_them_and_trains_nothing(tmp_path):
    """CARRL `from: PPO`: its training cell needs the PPO cell and wraps that run (same weights, no
    steps of its own); the grid's `set` reaches it only in its own keys; `--method CARRL` brings
    the PPO training cell (not PPO's evaluations) along."""
    import torch

    from acoe.experiments.cells import selection
    from acoe.runs.agent import load

    spec = parse_spec(WRAP, "tiny")
    cells = build_cells(spec, (tmp_path / "bench").resolve())
    ppo, carrl = [c for c in cells if c["kind"] == "train"]
    assert carrl["wrap"] == ppo["key"] and carrl["steps"] == 0 and carrl["set"] == {"carrl_eps": "0.02"}
    keep = selection(spec, ["CARRL"])
    assert [c["key"] for c in cells if keep(c)] == [ppo["key"], carrl["key"]] + [
        c["key"] for c in cells if c["kind"] == "eval" and c["method"] == "CARRL"
    ]
    outcome = run_grid(spec, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lambda line: None, only=keep)
    assert outcome.done == 3 and not outcome.failed
    a, b = load(ppo["path"]), load(carrl["path"])
    assert b.run.meta["wrapped_uid"] == a.run.uid and b.config.hp.carrl_eps == 0.02
    # run.json names the wrapped run relative to its own directory
    assert b.run.meta["wrapped_from"] == f"../{Path(ppo['path']).name}" and b.run.wrapped_from == Path(ppo["path"])
    assert b.config.steps == a.config.steps and b.config.hp.n_steps == 128  # the PPO run's settings
    pa, pb = a.model.policy.state_dict(), b.model.policy.state_dict()
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    res = collect(spec, tmp_path / "g.db", tmp_path / "bench")
    assert [m for (_, m, *_) in res.scores] == ["CARRL"]
    # a new key for a changed radius, the same PPO cell
    other = parse_spec(
        {**WRAP, "methods": [WRAP["methods"][0], {**WRAP["methods"][1], "set": {"carrl_eps": 0.05}}]}, "tiny"
    )
    again = [c for c in build_cells(other, (tmp_path / "bench").resolve()) if c["kind"] == "train"]
    assert again[0]["key"] == ppo["key"] and again[1]["key"] != carrl["key"]


def test_threads_reach_every_worker(tmp_path, monkeypatch):
    """`--threads N` sets each worker's torch threads (inline and spawned); by default every
    worker, inline or spawned, runs `DEFAULT_THREADS` (1) threads, whatever the core count."""
    from acoe.core.threads import DEFAULT_THREADS
    from acoe.experiments import runner

    assert DEFAULT_THREADS == 1
    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    seen = []
    monkeypatch.setattr(
        runner,
        "execute",
        lambda cell, db, threads: (
            seen.append(threads),
            {"key": cell["key"], "status": "done", "error": None, "wall": 0.0},
        )[1],
    )
    run_grid(spec, tmp_path / "g.db", tmp_path / "bench", workers=1, threads=2, progress=False, log=lambda line: None)
    assert seen == [2, 2, 2]
    seen.clear()
    run_grid(spec, tmp_path / "h.db", tmp_path / "bench2", workers=1, progress=False, log=lambda line: None)
    assert seen == [1, 1, 1]

    class Executor:  # stands in for the process pool: what each spawned cell is given
        def submit(self, fn, cell, db_path, threads, progress_dir):
            seen.append(threads)

    for threads, expected in [(3, 3), (None, 1)]:
        seen.clear()
        pool = runner.LocalPool(2, threads)
        pool.executor = Executor()
        pool.submit({"key": "k"}, "db")
        assert seen == [expected]
    with pytest.raises(AcoeError, match="--threads must be at least 1, got 0"):
        runner.LocalPool(2, 0)


def test_a_worst_cell_reuses_its_members_finished_cells(tmp_path, monkeypatch):
    """A grid's `worst` cell takes the episodes its members' own cells stored (same run, attack
    parameters, ε, seed and episode count) and plays only the others; its rows are bit for bit
    those of playing every member."""
    from acoe.evaluation.suite import run_suite
    from acoe.runs.agent import Agent, load
    from acoe.runs.store import ResultsDB

    played = []
    original = Agent.evaluate

    def spy(self, *args, attack=None, **kwargs):
        played.append(None if attack is None else type(attack).__name__)
        return original(self, *args, attack=attack, **kwargs)

    monkeypatch.setattr(Agent, "evaluate", spy)
    data = {
        **TINY,
        "seeds": 1,
        "methods": TINY["methods"][:1],
        "evaluation": {
            "episodes": 2,
            "seed": 0,
            "n_envs": 1,
            "attacks": ["none", "random", "mad", "worst:members=random+mad+fgsm"],
        },
    }
    spec = parse_spec(data, "tiny")
    run_grid(spec, tmp_path / "g.db", tmp_path / "bench", progress=False, log=lambda line: None)
    assert played == [None, "Random", "MAD", "FGSM"]  # the worst cell played fgsm alone
    with ResultsDB(tmp_path / "g.db") as db:
        (row,) = [e for e in db.evaluations() if e["attack"] == "worst"]
        stored = [(r["return"], r["length"], json.loads(r["extras"])) for r in db.episodes(row["id"])]
        run_path = db.run_path(db.runs()[0])
    monkeypatch.setattr(Agent, "evaluate", original)
    (fresh,) = [
        e for e in run_suite(load(run_path), ["worst:members=random+mad+fgsm"], None, 2, seed=0) if e.attack == "worst"
    ]
    assert stored == [(e.ret, e.length, e.extras) for e in fresh.result.episodes]


def test_an_adversary_names_its_victim_relative_to_itself(cartpole_run, tmp_path):
    """adversary.json's victim_path is relative to the adversary's directory; an absolute one
    from older files that no longer exists is found where the same layout is, near the adversary."""
    import json
    import shutil

    import acoe
    from acoe.attacks.learned import load_adversary_meta, train_adversary

    results = tmp_path / "results"
    shutil.copytree(cartpole_run, results / "bench" / "run")
    adv = train_adversary(
        acoe.load(results / "bench" / "run"), "rs", 64, results / "bench" / "adversaries" / "a", eps=0.1, progress=False
    )
    assert json.loads((adv / "adversary.json").read_text())["victim_path"] == "../../run"
    results.rename(tmp_path / "moved")
    adv = tmp_path / "moved" / "bench" / "adversaries" / "a"
    assert load_adversary_meta(adv, "rs")["victim_path"] == str(tmp_path / "moved" / "bench" / "run")
    meta = json.loads((adv / "adversary.json").read_text())
    (adv / "adversary.json").write_text(json.dumps({**meta, "victim_path": "/gone/results/bench/run"}))
    assert load_adversary_meta(adv, "rs")["victim_path"] == str(tmp_path / "moved" / "bench" / "run")


# -- long-horizon figures ---------------------------------------------------------------------
LONG_HORIZON = {
    **TINY,
    "methods": [{"name": "PPO", "algo": "ppo"}, {"name": "A2B", "algo": "a2b-ppo", "set": {"neighbours": 3}}],
    "evaluation": {
        "episodes": 2,
        "attacks": [
            "none",
            "critical:depth=1,inner=mad",
            "critical:depth=3,inner=mad",
            "timed:budget=10",
            "timed:budget=50",
        ],
        "eps": [0.1],
    },
    "adversaries": [{"kind": "paad", "steps": 256, "eps": 0.1, "levels": [1, 3, 5]}],
    "columns": ["none", "critical", "timed", "paad"],
}


def _strength(c, e):
    """A return that falls with each attack's strength knob; seed 1's run scores 10 above seed 0's,
    so a run's mean differs by seed and a spread over runs is not zero."""
    _, params = c["attack"].split(":", 1) if ":" in c["attack"] else (c["attack"], "")
    knob = {k: float(v) for k, v in (p.split("=") for p in params.split(",") if p and "inner" not in p)}
    loss = knob.get("depth", 0) * 10 + knob.get("budget", 0) / 5 + knob.get("level", 0) * 4
    base = 100 - (0 if c["method"] == "A2B" else 2 * loss)
    return [base - loss + 10 * c["run_seed"] + 1, base - loss + 10 * c["run_seed"] - 1]


def test_report_draws_the_long_horizon_figures_and_their_table_rows(tmp_path):
    spec = parse_spec(LONG_HORIZON, "tiny")
    _fill(spec, tmp_path / "lh.db", tmp_path / "bench", _strength)
    res = collect(spec, tmp_path / "lh.db", tmp_path / "bench")
    paths = write_report(res, tmp_path / "report")
    names = {p.name for p in paths["plots"]}
    # one figure per long-horizon knob: Critical-Point depth, Strategically-Timed budget, PA-AD level
    assert {
        "strength-cartpole-v1-critical-depth.png",
        "strength-cartpole-v1-timed-budget.png",
        "strength-cartpole-v1-paad-level.png",
    } <= names
    labels = [c.label for c in res.columns()]
    assert len(labels) == 1 + 2 + 2 + 3 and labels[0] == "Unperturbed"
    cols, rows = results_table(res)
    by_label = dict(zip(labels, [c.text for c in dict(rows)["A2B"]], strict=True))
    # A2B at PA-AD level 5: its runs' means are 80 and 90
    assert [t for lab, t in by_label.items() if "level=5" in lab] == ["85.00 ± 5.00"]
    ppo = [t for lab, t in zip(labels, [c.text for c in dict(rows)["PPO"]], strict=True) if "depth" in lab]
    assert ppo == ["75.00 ± 5.00", "15.00 ± 5.00"]  # 100 - 3·10 at depth 1, 100 - 3·30 at depth 3, +5
    md = (tmp_path / "report" / "results.md").read_text()
    assert md.count("| PPO |") == 1 and "level=3" in md
    from acoe.reporting.plots import method_lines

    keys = [(f"critical:depth={d},inner=mad", 0.1, "policy") for d in (1, 3)]
    lines = {label: (list(mu), list(sd)) for label, mu, sd in method_lines(res, "CartPole-v1", keys)}
    assert lines == {"PPO": ([75.0, 15.0], [5.0, 5.0]), "A2B": ([95.0, 75.0], [5.0, 5.0])}
    del res.scores[("CartPole-v1", "A2B", keys[1][0], 0.1, "policy")][1]  # A2B's seed 1 lacks depth 3
    lines = {label: list(mu) for label, mu, _ in method_lines(res, "CartPole-v1", keys)}
    # its line: seed 0 alone at both depths (a mix of runs would give 95 at depth 1)
    assert lines == {"PPO": [75.0, 15.0], "A2B (1 of 2 runs)": [90.0, 70.0]}


@pytest.mark.parametrize("preset", ["paper-eps-hopper", "long-horizon-hopper"])
def test_hopper_sibling_presets_reuse_baselines_hopper_runs_and_attackers(preset, tmp_path):
    """A sibling grid of baselines-hopper trains nothing of its own: its training cells (and
    PA-AD attackers, whose saved levels the long-horizon figures evaluate) are baselines-hopper's."""

    def keys(name, kind):
        return {c["key"] for c in build_cells(load_spec(name), tmp_path) if c["kind"] == kind}

    assert keys(preset, "train") <= keys("baselines-hopper", "train")
    assert keys(preset, "adversary") <= keys("baselines-hopper", "adversary")
    if preset == "long-horizon-hopper":
        cells = [c for c in build_cells(load_spec(preset), tmp_path) if c["kind"] == "eval"]
        levels = {(c["method"], c["attack"]) for c in cells if c["attack"].startswith("paad")}
        victims = {"PPO", "WocaR-PPO", "RAD-PPO", "A3B (official)", "A3B (reference)"}
        assert levels == {(m, f"paad:level={k}") for m in victims for k in range(1, 6)}
        depths = sorted({c["attack"] for c in cells if c["attack"].startswith("critical")})
        assert depths == [f"critical:depth={d},inner=mad" for d in range(1, 6)]
        assert "Protected†" not in {c["method"] for c in cells}


KILLED_GRID = """
import os, sys, time
from acoe.experiments.runner import LocalPool

with LocalPool(2) as pool:
    pids = {pool.executor.submit(os.getpid).result() for _ in range(8)}
    for _ in range(2):
        pool.executor.submit(time.sleep, 120)  # two cells that outlive the grid process
    print(" ".join(map(str, sorted(pids))), flush=True)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"  # a zombie has ended
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc").exists(), reason="reads /proc")
def test_a_killed_grid_process_takes_its_workers_with_it():
    """SIGTERM to the grid process alone (as `pkill` sends it) runs no clean-up; its spawned
    workers must still end, not train on orphaned into run directories the next grid resumes."""
    import signal
    import subprocess

    proc = subprocess.Popen([sys.executable, "-c", KILLED_GRID], stdout=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        workers = [int(p) for p in line.split()]
        assert workers and all(_alive(p) for p in workers)
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        deadline = time.time() + 10
        while any(_alive(p) for p in workers) and time.time() < deadline:
            time.sleep(0.2)
        assert not [p for p in workers if _alive(p)]
    finally:
        proc.kill()


def test_a_dry_run_tells_a_killed_training_cell_from_one_that_trains(tmp_path):
    from acoe.core.locks import FileLock
    from acoe.experiments.cells import train_lock_path
    from acoe.experiments.runner import dry_run

    spec = parse_spec({**TINY, "seeds": 1}, "tiny")
    cells = [c for c in build_cells(spec, tmp_path / "bench") if c["kind"] == "train"]
    ppo, a2b = (next(c for c in cells if c["method"] == m) for m in ("PPO", "A2B"))
    with ResultsDB(tmp_path / "g.db") as db:
        db.register_cells("tiny", [(c["key"], c["kind"], c) for c in (ppo, a2b)])
        db.start_cell(ppo["key"])  # its grid was killed: the row says running, nobody holds the run
        db.start_cell(a2b["key"])
    lock = FileLock(train_lock_path(a2b))
    assert lock.acquire()  # a live process trains this one
    try:
        lines = dict((d, s) for s, d in dry_run(spec, tmp_path / "g.db", tmp_path / "bench").lines)
    finally:
        lock.release()
    assert lines["train     CartPole-v1 PPO s0: 512 steps"] == "stopped"
    assert lines["train     CartPole-v1 A2B s0: 512 steps"] == "running"
    after = dict((d, s) for s, d in dry_run(spec, tmp_path / "g.db", tmp_path / "bench").lines)
    assert after["train     CartPole-v1 A2B s0: 512 steps"] == "stopped"  # its process let go


def test_a_dry_run_estimates_what_is_left_from_the_cost_table_and_the_databases_rate(tmp_path, cli):
    """Per env: training steps × the method's registered cost, evaluations' episodes × step limit ×
    the attack's cost, and one worker's rate from finished one-attempt training cells (a resumed
    cell's wall covers only its last segment, so it is not timed)."""
    import yaml

    from acoe.algorithms import methods
    from acoe.experiments.cost import ATTACK_STEP_COST, grid_cost

    spec = parse_spec({**TINY, "seeds": 1}, "tiny")
    cells = build_cells(spec, tmp_path / "bench")
    from acoe.experiments.cells import train_config

    a2b_cell = next(c for c in cells if c["kind"] == "train" and c["method"] == "A2B")
    a2b = methods()["a2b-ppo"].cost_for(train_config(a2b_cell).hp)
    assert a2b > 1.0  # the A2B row must weigh more than PPO, or the sum below could not tell them apart
    per_run = 500 * 2 * (ATTACK_STEP_COST["none"] + ATTACK_STEP_COST["mad"])  # CartPole's 500-step limit
    cost = grid_cost(cells, {})["CartPole-v1"]
    assert cost.train == pytest.approx(512 * (1.0 + a2b)) and cost.evaluate == pytest.approx(2 * per_run)
    assert cost.rate is None and cost.seconds is None
    ppo = next(c for c in cells if c["kind"] == "train" and c["method"] == "PPO")
    done_evals = {c["key"]: "done" for c in cells if c["kind"] == "eval" and c["method"] == "PPO"}
    rows = [
        {"kind": "train", "status": "done", "attempts": 1, "started_at": 100.0, "finished_at": 102.0,
         "spec": json.dumps(ppo)},
        {"kind": "train", "status": "done", "attempts": 2, "started_at": 100.0, "finished_at": 100.5,
         "spec": json.dumps(ppo)},  # resumed: not timed
    ]  # fmt: skip
    cost = grid_cost(cells, {ppo["key"]: "done", **done_evals}, rows)["CartPole-v1"]
    assert cost.train == pytest.approx(512 * a2b) and cost.evaluate == pytest.approx(per_run)
    assert cost.rate == pytest.approx(512 / 2.0) and cost.timed == 1
    assert cost.seconds == pytest.approx((512 * a2b + per_run) / 256)
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({**TINY, "seeds": 1}))
    code, out, err = cli("bench", "tiny.yaml", "--db", "b.db", "--out", "bench", "--dry-run")
    assert code == 0, err
    assert f"  CartPole-v1: {512 * (1 + a2b) + 2 * per_run:,.0f} PPO-equivalent steps to go" in out
    assert "no finished training cell on CartPole-v1 in this database" in out


def test_the_mujoco_table_grid_has_the_issue_rows_and_trains_its_priority_rows_first(tmp_path):
    """baselines-mujoco: baselines-hopper's rows (less Protected T=100, plus A2B) on HalfCheetah,
    Walker2d and Ant at the paper's ε; its raw-unit sibling trains nothing of its own; the priority
    rows' training cells start first, seed by seed over the envs."""
    from acoe.experiments.runner import _priority

    spec = load_spec("baselines-mujoco")
    assert list(spec.envs) == ["HalfCheetah-v5", "Walker2d-v5", "Ant-v5"] and spec.steps == 1_000_000
    names = [m.name for m in spec.methods]
    hopper = [m.name for m in load_spec("baselines-hopper").methods]
    assert set(names) == (set(hopper) - {"Protected (T=100)"}) | {"A2B"} and not [m for m in spec.methods if m.missing]
    assert spec.priority == ["PPO", "WocaR-PPO", "A3B (official)", "smoothness only (SA-PPO, κ 0.1)"]
    assert spec.eps_preset == "paper" and spec.certify == [0.15]
    cells = build_cells(spec, tmp_path)
    train = [c for c in cells if c["kind"] == "train"]
    assert len(train) == 3 * 3 * (len(names) - 1)  # the Protected rows share one trained set
    first = sorted(train, key=_priority)[: 3 * 4]
    assert [(c["seed"], c["env"]) for c in first[:4]] == [(0, "HalfCheetah-v5")] * 4
    assert {c["method"] for c in first} == set(spec.priority) and {c["seed"] for c in first} == {0}
    evals = {c["attack"] for c in cells if c["kind"] == "eval" and c["method"] == "PPO"}
    assert {"none", "mad", "pgd", "worst:members=random+pgd+pgd-action+mad", "paad"} <= evals
    raw = build_cells(load_spec("baselines-mujoco-raw"), tmp_path)
    assert {c["key"] for c in raw if c["kind"] == "train"} <= {c["key"] for c in train}
    assert {c["eps_units"] for c in raw if c["kind"] == "eval"} == {"raw"}


def test_table1_highway_reuses_the_budget_runs_and_trains_its_first_stage_first(tmp_path):
    """table1-highway's PPO row is highway-budget's runs; every training cell of highway-fast and
    merge starts before any of roundabout and intersection, priority rows first within a stage;
    lambda-highway's PPO and λ 0.2 rows are table1-highway's cells."""
    from acoe.experiments.runner import _priority

    def train(name):
        return [c for c in build_cells(load_spec(name), tmp_path) if c["kind"] == "train"]

    table = train("table1-highway")
    assert {c["key"] for c in table if c["method"] == "PPO"} == {c["key"] for c in train("highway-budget")}
    assert {c["method"] for c in table} == {"PPO", "CARRL (PPO, ours)", "RADIAL", "WocaR", "RAD", "A2B", "A3B"}
    assert all(c["steps"] == 0 for c in table if c["method"].startswith("CARRL"))  # it wraps PPO's runs
    ordered = sorted(table, key=_priority)
    envs = [c["env"] for c in ordered]
    assert set(envs[:42]) == {"highway-fast-v0", "merge-v0"} and set(envs[42:]) == {"roundabout-v0", "intersection-v0"}
    assert [(c["method"], c["seed"], c["env"]) for c in ordered[:3]] == [
        ("PPO", 0, "highway-fast-v0"),
        ("A3B", 0, "highway-fast-v0"),
        ("RADIAL", 0, "highway-fast-v0"),
    ]
    assert {c["method"] for c in ordered[:24]} == {"PPO", "A3B", "RADIAL", "WocaR"}  # 4 rows × 3 seeds × 2 envs
    lam = train("lambda-highway")
    shared = {c["key"] for c in lam if c["method"] in ("PPO", "A3B")}
    assert len(shared) == 6 and shared <= {c["key"] for c in table}
    assert len({c["key"] for c in lam}) == 7 * 3


@pytest.mark.parametrize(
    "stages, message",
    [
        ([["CartPole-v0"]], "tiny.stages[0][0]: the grid has no env 'CartPole-v0' (did you mean: CartPole-v1?)"),
        ([["CartPole-v1"], ["CartPole-v1"]], "tiny.stages[1][0]: env 'CartPole-v1' is in an earlier stage"),
        (["CartPole-v1"], "tiny.stages[0]: expected a list of env ids"),
    ],
)
def test_bad_stages_are_refused_with_their_path(stages, message):
    with pytest.raises(AcoeError, match=f"^{re.escape(message)}$"):
        parse_spec({**TINY, "stages": stages}, "tiny")


def test_the_ablation_grids_train_each_default_run_once(tmp_path):
    """λ 0.2 and n 10 are A3B's defaults left unset, so ablation-lambda, ablation-neighbours and
    ablation-eps share those HalfCheetah runs; on Hopper ablation-eps trains nothing of its own
    (cacoe-hopper's A3B, baselines-hopper's PPO, Protected set and A3B official)."""

    def train(name):
        return {c["key"]: c for c in build_cells(load_spec(name), tmp_path) if c["kind"] == "train"}

    eps, lam, nbh = train("ablation-eps"), train("ablation-lambda"), train("ablation-neighbours")
    a3b = {k for k, c in eps.items() if c["method"] == "A3B" and c["env"] == "HalfCheetah-v5"}
    assert len(a3b) == 3
    assert (
        a3b
        == {k for k, c in lam.items() if c["method"] == "λ 0.2"}
        == {k for k, c in nbh.items() if c["method"] == "n 10"}
    )
    hopper = {k for k, c in eps.items() if c["env"] == "Hopper-v5"}
    assert len(hopper) == 4 * 3 and hopper <= set(train("cacoe-hopper")) | set(train("baselines-hopper"))
    assert {len(load_spec(n).seeds) for n in ("ablation-eps", "ablation-lambda", "ablation-neighbours")} == {3}


def test_a_dry_run_finds_the_runs_where_the_database_put_them(tmp_path):
    """A dry run given another --out (or none) reads each registered cell's run folder from the
    database: a run training there shows `running`, and only its rest is to go."""
    from acoe.core.locks import FileLock
    from acoe.experiments.cells import train_lock_path
    from acoe.experiments.runner import dry_run
    from acoe.runs.config import resolve_config
    from acoe.runs.rundir import RunDir

    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    (ppo,) = [c for c in build_cells(spec, tmp_path / "real") if c["kind"] == "train"]
    with ResultsDB(tmp_path / "g.db") as db:
        db.register_cells("tiny", [(ppo["key"], "train", ppo)])
        db.start_cell(ppo["key"])
    run = RunDir.create(Path(ppo["path"]), resolve_config(ppo["env"], ppo["algo"], extra={"steps": 512}))
    run.save_meta(steps_done=256)
    lock = FileLock(train_lock_path(ppo))
    assert lock.acquire()
    try:
        plan = dry_run(spec, tmp_path / "g.db", tmp_path / "elsewhere")
    finally:
        lock.release()
    assert dict((d, s) for s, d in plan.lines)["train     CartPole-v1 PPO s0: 512 steps"] == "running"
    assert plan.steps_to_go == 256 and not (tmp_path / "elsewhere").exists()


def test_the_cost_model_reads_highway_episode_lengths_and_skips_runs_that_did_not_train(tmp_path):
    from acoe.experiments.cost import ATTACK_STEP_COST, MAX_PLAUSIBLE_RATE, grid_cost, time_limit

    assert [time_limit(e) for e in ("highway-fast-v0", "roundabout-v0", "intersection-v0")] == [30, 11, 13]
    assert time_limit("Hopper-v5") == 1000 and time_limit("CartPole-v1") == 500
    spec = parse_spec({**TINY, "seeds": 1, "methods": TINY["methods"][:1]}, "tiny")
    cells = build_cells(spec, tmp_path)
    measured = grid_cost(cells, {}, lengths={"CartPole-v1": 40.0})["CartPole-v1"]
    assert measured.evaluate == pytest.approx(40 * 2 * (ATTACK_STEP_COST["none"] + ATTACK_STEP_COST["mad"]))
    (ppo,) = [c for c in cells if c["kind"] == "train"]
    row = {"kind": "train", "status": "done", "attempts": 1, "spec": json.dumps(ppo), "started_at": 100.0}
    found_done = {**row, "finished_at": 100.0 + 512 / (2 * MAX_PLAUSIBLE_RATE)}  # its run was there already
    trained = {**row, "finished_at": 104.0}
    cost = grid_cost(cells, {}, [found_done, trained])["CartPole-v1"]
    assert cost.timed == 1 and cost.rate == pytest.approx(512 / 4.0)


def test_speed_options_train_only_their_option_rows(tmp_path):
    """Every default row of speed-options-hopper is another grid's runs (cacoe-hopper's A3B,
    baselines-hopper's rows and Protected set), so only the option rows train."""

    def train(name):
        return {c["key"]: c for c in build_cells(load_spec(name), tmp_path) if c["kind"] == "train"}

    options = train("speed-options-hopper")
    elsewhere = set(train("baselines-hopper")) | set(train("cacoe-hopper"))
    own = {c["method"] for k, c in options.items() if k not in elsewhere}
    assert own == {
        "A3B (reference, pgd_steps 10)",
        "A3B (official, 10 + 10 steps)",
        "WocaR-PPO (worst_steps 10)",
        "RAD-PPO (worst_steps 10)",
        "A3B (pgd_steps 10)",
        "Protected (T=10, shared rollouts)",
    }
    assert set(load_spec("speed-options-hopper").priority) == own
