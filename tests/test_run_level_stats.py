"""Robust statistics with the training run as the unit (rliable's definitions), the ≥ 3-runs
rule, the rliable export, and the terminal table's bold."""

import csv
import io
from dataclasses import dataclass, field

import numpy as np
import pytest

from acoe.experiments.cells import build_cells
from acoe.experiments.spec import parse_spec
from acoe.reporting.stats import eval_noise_ci, iqm, probability_of_improvement, stratified_bootstrap_ci
from acoe.reporting.tables import collect, robust_table, robust_to_csv, robust_to_latex, robust_to_markdown
from acoe.runs.store import ResultsDB

GRID = {
    "version": 1,
    "name": "runs",
    "mirrors": "a test grid",
    "envs": ["CartPole-v1"],
    "methods": [{"name": "PPO", "algo": "ppo"}, {"name": "A2B", "algo": "a2b-ppo"}],
    "seeds": 3,
    "steps": 512,
    "set": {"n_envs": 2, "n_steps": 128},
    "evaluation": {"episodes": 2, "seed": 0, "n_envs": 2, "attacks": ["none", "mad"]},
}


@dataclass
class Ep:
    ret: float
    length: int = 10
    extras: dict = field(default_factory=dict)


def _fill(spec, db_path, out, returns):
    """A database holding `spec`'s cells, evaluation returns from `returns(cell, ε)`; a cell whose
    `returns` is None is left pending (that run has no result in that column)."""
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
            if c["kind"] != "eval":
                continue
            epss = [0.0] if c["attack"] == "none" else c["eps"] or [0.15]
            values = [returns(c, e) for e in epss]
            if any(v is None for v in values):
                continue
            rows = [
                {
                    "run_uid": c["train"],
                    "seed": 0,
                    "attack": c["attack"].split(":")[0],
                    "eps": e,
                    "episodes": [Ep(float(r)) for r in v],
                }
                for e, v in zip(epss, values)
            ]
            db.finish_cell(c["key"], run_uid=c["train"], evaluations=rows)


def _db(tmp_path, returns, **changes):
    spec = parse_spec({**GRID, **changes}, "runs")
    _fill(spec, tmp_path / "r.db", tmp_path / "bench", returns)
    return spec, tmp_path / "r.db", tmp_path / "bench"


def _by(rows):
    return {(r.env, r.column, r.method): r for r in rows}


# -- the pure functions, hand-computed ------------------------------------------------------------
def test_iqm_of_run_scores_and_of_a_runs_by_tasks_matrix():
    assert iqm([15.0, 30.0, 22.5]) == 22.5  # 3 runs: ⌊3/4⌋ = 0 cut, the mean
    m = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0]])  # [runs 4, tasks 2]
    assert iqm(m) == (3 + 4 + 10 + 20) / 4  # all 8 run × task scores, 2 cut each end
    assert iqm([1.0, np.nan, 3.0]) == 2.0  # a run without a result is left out


def test_bootstrap_resamples_runs_within_each_task():
    # identical runs: every resample is the same → a zero-width CI
    assert stratified_bootstrap_ci(np.array([[7.0, 3.0]] * 3)) == (5.0, 5.0)  # IQM of 3 3 3 7 7 7 = 5
    # strata are the tasks (columns); were rows resampled instead, [1, 5] rows would mix
    assert stratified_bootstrap_ci([[1.0, 1.0, 1.0], [5.0, 5.0, 5.0]]) == (3.0, 3.0)
    # one task, runs [0, 0, 1]: a resample's IQM (= mean of 3) is 0 with P 8/27 and 1 with P 1/27 > 2.5%
    assert stratified_bootstrap_ci([[0.0, 0.0, 1.0]], reps=4000) == (0.0, 1.0)


def test_bootstrap_matches_a_direct_computation_with_the_same_rng():
    scores = np.array([[1.0, 10.0], [4.0, 20.0], [9.0, 70.0]])  # [runs 3, tasks 2]
    rng = np.random.default_rng(3)
    idx = [rng.integers(0, 3, size=(7, 3)) for _ in range(2)]  # per task, in task order
    values = [iqm(np.concatenate([scores[idx[0][k], 0], scores[idx[1][k], 1]])) for k in range(7)]
    want = tuple(np.percentile(values, [2.5, 97.5]))
    assert stratified_bootstrap_ci(scores, reps=7, seed=3) == pytest.approx(want, abs=1e-12)


def test_probability_of_improvement_per_env_averaged_over_envs():
    x = np.array([[3.0, 1.0], [4.0, 1.0], [5.0, 1.0]])  # [runs, envs]
    y = np.array([[1.0, 2.0], [2.0, 2.0], [3.0, 2.0]])
    # env 0: 3 beats 1, 2 and ties 3 (2.5); 4 and 5 beat all (3 + 3) → 8.5/9. env 1: never → 0.
    assert probability_of_improvement(x, y) == pytest.approx((8.5 / 9 + 0.0) / 2)
    assert probability_of_improvement(x[:, 0], y[:, 0]) == pytest.approx(8.5 / 9)
    assert probability_of_improvement(np.array([[3.0, np.nan], [4.0, 1.0]]), y) == pytest.approx((5.5 / 6 + 0) / 2)
    with pytest.raises(ValueError, match="same tasks"):
        probability_of_improvement(x, y[:, :1])


def test_eval_noise_interval_resamples_episodes_and_keeps_the_runs():
    # one run, episodes {0, 2}: its resampled mean is 0, 1 or 2 with P ¼, ½, ¼
    assert eval_noise_ci([[0.0, 2.0]], reps=4000) == (0.0, 2.0)
    # two runs: IQM of 2 run scores is their mean, (m0 + 5) / 2 ∈ {2.5, 3, 3.5}
    assert eval_noise_ci([[0.0, 2.0], [5.0, 5.0]], reps=4000) == (2.5, 3.5)


# -- the table from a database ----------------------------------------------------------------------
SCORES = {"PPO": [10.0, 20.0, 30.0], "A2B": [15.0, 20.0, 40.0]}  # Unperturbed run scores by seed


def _unperturbed_and_constant_mad(c, e):
    if c["attack"] == "none":
        s = SCORES[c["method"]][c["run_seed"]]
        return [s - 1, s + 1]
    return [20.0, 20.0]


def test_run_level_table_hand_values_and_the_chosen_baseline(tmp_path):
    spec, db, out = _db(tmp_path, _unperturbed_and_constant_mad)
    rows = _by(robust_table(collect(spec, db, out)))
    ppo, a2b = rows[("CartPole-v1", "Unperturbed", "PPO")], rows[("CartPole-v1", "Unperturbed", "A2B")]
    assert (ppo.n, ppo.episodes, ppo.iqm, a2b.iqm) == (3, 6, 20.0, 25.0)  # IQM of 3 runs: their mean
    # resampled IQM of 3 runs = their mean; all-lowest / all-highest each have P 1/27 > 2.5%
    assert (ppo.low, ppo.high) == (10.0, 30.0) and (a2b.low, a2b.high) == (15.0, 40.0)
    # A2B vs PPO runs: 15 beats 10 (1); 20 beats 10, ties 20 (1.5); 40 beats all (3) → 5.5 / 9
    assert ppo.p_improve is None and a2b.p_improve == pytest.approx(5.5 / 9)
    mad = rows[("CartPole-v1", "MAD", "A2B")]
    assert (mad.low, mad.high, mad.p_improve) == (20.0, 20.0, 0.5)  # identical runs: zero width, all ties
    rows = _by(robust_table(collect(spec, db, out, baseline="A2B")))
    assert rows[("CartPole-v1", "Unperturbed", "PPO")].p_improve == pytest.approx(3.5 / 9)
    assert rows[("CartPole-v1", "Unperturbed", "A2B")].p_improve is None


def test_fewer_than_three_runs_print_the_iqm_only_and_say_why(tmp_path):
    # A2B has a result for seed 0 only under MAD; PPO (the baseline) lacks seed 2 under Unperturbed
    def returns(c, e):
        if c["attack"] == "mad" and c["method"] == "A2B" and c["run_seed"] > 0:
            return None
        if c["attack"] == "none" and c["method"] == "PPO" and c["run_seed"] == 2:
            return None
        return _unperturbed_and_constant_mad(c, e)

    spec, db, out = _db(tmp_path, returns)
    rows = robust_table(collect(spec, db, out))
    by = _by(rows)
    one = by[("CartPole-v1", "MAD", "A2B")]
    assert (one.n, one.iqm, one.low, one.high, one.p_improve) == (1, 20.0, None, None, None)
    assert one.note == "n=1: CI and P need ≥ 3 runs per method"
    ppo = by[("CartPole-v1", "Unperturbed", "PPO")]
    assert (ppo.n, ppo.iqm, ppo.low) == (2, 15.0, None)
    a2b = by[("CartPole-v1", "Unperturbed", "A2B")]  # 3 runs: a CI, but no P against a 2-run baseline
    assert (a2b.n, a2b.low, a2b.high, a2b.p_improve) == (3, 15.0, 40.0, None)
    assert a2b.note == "PPO n=2: P needs ≥ 3 runs per method"
    md = robust_to_markdown(rows, "PPO")
    assert "| CartPole-v1 | MAD | A2B | 1 | 20.00 | — | — | [20.00, 20.00] |" in md
    assert "Unit: the training run. n = runs" in md and "here: n=1, n=2." in md
    assert "eval-noise CI (episodes)" in md and "not the variation between training runs" in md
    tex = robust_to_latex(rows, "PPO")
    assert r"CartPole-v1 & MAD & A2B & 1 & 20.00 & -- & -- & [20.00, 20.00] \\" in tex
    assert r"CI and P need $\geq$ 3 runs per method" in tex
    table = list(csv.DictReader(io.StringIO(robust_to_csv(rows))))
    mad = next(r for r in table if r["column"] == "MAD" and r["method"] == "A2B")
    assert (mad["n_runs"], mad["ci_low"], mad["p_improvement"], mad["note"]) == ("1", "", "", one.note)


def test_episode_pooling_is_confident_where_runs_are_not(tmp_path):
    """2 runs × 50 episodes, one A2B run uniformly better than every PPO episode: the old
    episode-pooled statistics call A2B better with confidence; run-level statistics refuse."""
    jitter = np.linspace(-1.0, 1.0, 50)
    level = {("PPO", 0): 100.0, ("PPO", 1): 100.0, ("A2B", 0): 150.0, ("A2B", 1): 101.0}
    spec, db, out = _db(
        tmp_path,
        lambda c, e: level[(c["method"], c["run_seed"])] + jitter,
        seeds=2,
        evaluation={**GRID["evaluation"], "episodes": 50, "attacks": ["none"]},
    )
    res = collect(spec, db, out)
    col = res.columns()[0]
    base, x = res._get("CartPole-v1", "PPO", col), res._get("CartPole-v1", "A2B", col)  # {run seed: [50]}
    pooled_p = probability_of_improvement(np.concatenate([x[0], x[1]]), np.concatenate([base[0], base[1]]))
    # run 0 beats all 100 PPO episodes (5000 pairs); run 1 (101 + j_i) beats 100 + j_k unless
    # k − i ≥ 25: 2500 − 325 per PPO run → (5000 + 2 · 2175) / 10000
    assert pooled_p == pytest.approx(0.935)
    old_lo, _ = stratified_bootstrap_ci([x[0], x[1]])  # episodes resampled within each run
    assert old_lo > 120 > iqm(np.concatenate([base[0], base[1]]))
    a2b = _by(robust_table(res))[("CartPole-v1", "Unperturbed", "A2B")]
    assert (a2b.n, a2b.iqm, a2b.low, a2b.p_improve) == (2, pytest.approx(125.5), None, None)


def test_three_runs_one_far_better_give_an_honest_interval(tmp_path):
    """3 runs × 50 episodes: episode bootstraps give two narrow, disjoint intervals; the run-level
    CI of A2B spans its runs and holds PPO's IQM, and P is the hand value over runs."""
    jitter = np.linspace(-1.0, 1.0, 50)
    level = {"PPO": [100.0, 110.0, 120.0], "A2B": [95.0, 105.0, 130.0]}
    spec, db, out = _db(
        tmp_path,
        lambda c, e: level[c["method"]][c["run_seed"]] + jitter,
        evaluation={**GRID["evaluation"], "episodes": 50, "attacks": ["none"]},
    )
    res = collect(spec, db, out)
    col = res.columns()[0]
    eps_ppo = list(res._get("CartPole-v1", "PPO", col).values())  # [runs][episodes]
    eps_a2b = list(res._get("CartPole-v1", "A2B", col).values())
    old_ppo, old_a2b = stratified_bootstrap_ci(eps_ppo), stratified_bootstrap_ci(eps_a2b)
    assert old_a2b[1] < old_ppo[0]  # old: "PPO better", confidently
    rows = _by(robust_table(res))
    ppo, a2b = rows[("CartPole-v1", "Unperturbed", "PPO")], rows[("CartPole-v1", "Unperturbed", "A2B")]
    assert ppo.iqm == pytest.approx(110.0) and (a2b.low, a2b.high) == (pytest.approx(95.0), pytest.approx(130.0))
    assert a2b.low < ppo.iqm < a2b.high
    assert a2b.p_improve == pytest.approx(4 / 9)  # 95: 0; 105 beats 100: 1; 130 beats all: 3
    assert a2b.noise_high - a2b.noise_low < 1.0  # evaluation noise alone is small here


# -- the rliable export -------------------------------------------------------------------------------
def test_export_rliable_writes_the_runs_by_tasks_matrix(cli, tmp_path):
    import yaml

    base = {"CartPole-v1": 100.0, "Acrobot-v1": -80.0}

    def returns(c, e):
        if c["env"] == "Acrobot-v1" and c["method"] == "A2B" and c["run_seed"] == 2 and c["attack"] == "mad":
            return None  # a run without a result yet → NaN
        s = (
            base[c["env"]]
            + 10 * c["run_seed"]
            + (5 if c["method"] == "A2B" else 0)
            - (20 if c["attack"] == "mad" else 0)
        )
        return [s - 1, s + 1]

    data = {**GRID, "envs": ["CartPole-v1", "Acrobot-v1"]}
    (tmp_path / "g.yaml").write_text(yaml.safe_dump(data))
    spec = parse_spec(data, "runs")
    _fill(spec, tmp_path / "r.db", tmp_path / "bench", returns)
    code, out, err = cli(
        "report", "--preset", "g.yaml", "--db", "r.db", "--out", "bench", "--format", "md", "--export", "rliable"
    )
    assert code == 0, err
    where = tmp_path / "bench" / "runs" / "report"
    assert "export: " in out and "rliable.npz" in out and "rliable.csv" in out
    with np.load(where / "rliable.npz") as d:
        assert list(d["tasks"]) == ["CartPole-v1", "Acrobot-v1"] and list(d["run_seeds"]) == [0, 1, 2]
        assert list(d["methods"]) == ["PPO", "A2B"] and list(d["columns"]) == ["Unperturbed", "MAD"]
        assert sorted(k for k in d.files if "|" in k) == ["A2B|MAD", "A2B|Unperturbed", "PPO|MAD", "PPO|Unperturbed"]
        np.testing.assert_array_equal(d["PPO|Unperturbed"], [[100, -80], [110, -70], [120, -60]])
        np.testing.assert_array_equal(d["A2B|MAD"], [[85, -95], [95, -85], [105, np.nan]])
        assert d["PPO|MAD"].shape == (3, 2) and d["PPO|MAD"].dtype == np.float64
    rows = list(csv.DictReader(open(where / "rliable.csv")))
    assert list(rows[0]) == [
        "env",
        "method",
        "column",
        "attack",
        "eps",
        "eps_units",
        "run_seed",
        "run_uid",
        "score",
        "episodes",
    ]
    assert len(rows) == 2 * 2 * 2 * 3 - 1
    one = next(
        r for r in rows if (r["env"], r["method"], r["column"], r["run_seed"]) == ("Acrobot-v1", "A2B", "MAD", "1")
    )
    assert (one["attack"], float(one["eps"]), float(one["score"]), one["episodes"]) == ("mad", 0.15, -85.0, "2")
    assert one["eps_units"] == "policy"  # the database's units of ε (the default here)
    train = {c["key"] for c in build_cells(spec, (tmp_path / "bench").resolve()) if c["kind"] == "train"}
    assert one["run_uid"] in train


def test_unknown_export_is_refused_before_any_work(cli, tmp_path):
    code, out, err = cli("report", "--preset", "quick", "--db", str(tmp_path / "none.db"), "--export", "rlyable")
    assert code == 2 and err.strip() == "error: unknown export format 'rlyable' (use rliable)"
    assert not (tmp_path / "runs").exists()


# -- the terminal table -------------------------------------------------------------------------------
def test_terminal_table_uses_the_terminals_bold_not_markdown(tmp_path, monkeypatch):
    from rich.console import Console

    import acoe.cli as cli_mod

    spec, db, out = _db(tmp_path, _unperturbed_and_constant_mad)
    res = collect(spec, db, out)  # Unperturbed: A2B best (25.00 ± 10.80); MAD: both 20.00 ± 0.00, both bold
    tty = Console(file=io.StringIO(), force_terminal=True, color_system="standard", width=200)
    monkeypatch.setattr(cli_mod, "console", tty)
    cli_mod._print_table(res)
    text = tty.file.getvalue()
    assert "**" not in text
    assert "\x1b[1m25.00 ± 10.80\x1b[0m" in text and "\x1b[1m20.00 ± 0.00\x1b[0m" in text
    assert "20.00 ± 8.16" in text and "\x1b[1m20.00 ± 8.16" not in text  # PPO's Unperturbed: not the best
    plain = Console(file=io.StringIO(), width=200)
    monkeypatch.setattr(cli_mod, "console", plain)
    cli_mod._print_table(res)
    text = plain.file.getvalue()
    assert "**" not in text and "\x1b[" not in text and "25.00 ± 10.80" in text
