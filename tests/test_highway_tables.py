"""The highway table's envs end to end: each of highway-fast-v0, merge-v0, roundabout-v0 and
intersection-v0 trains PPO a few hundred steps, then evaluates clean, under MAD and under the
per-episode worst; the Table 1 preset lists every row on all four envs."""

from __future__ import annotations

import pytest

from acoe.runs.store import ResultsDB

ENVS = ["highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0"]


@pytest.mark.parametrize("env", ENVS)
def test_each_highway_env_trains_and_evaluates_under_mad_and_worst(env, cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        env,
        "--algo",
        "ppo",
        "--steps",
        "128",
        "--out",
        "run",
        "--no-progress",
        "--set",
        "n_steps=64",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=1",
    )
    assert code == 0, err
    db = tmp_path / "h.db"
    code, out, err = cli(
        "evaluate",
        "run",
        "--episodes",
        "2",
        "--attack",
        "none",
        "--attack",
        "mad",
        "--attack",
        "worst:members=random+mad",
        "--db",
        db,
        "--no-progress",
    )
    assert code == 0, err
    with ResultsDB(db) as store:
        rows = {(r["attack"], r["eps"]) for r in store.evaluations()}
        worst = next(r for r in store.evaluations() if r["attack"] == "worst")
        mad = next(r for r in store.evaluations() if r["attack"] == "mad")
    assert rows == {("none", 0.0), ("mad", 0.15), ("random", 0.15), ("worst", 0.15)}  # the paper's MAD ε
    assert worst["mean_return"] <= mad["mean_return"] + 1e-9  # per episode the lowest member


def test_the_table_1_preset_lists_every_row_on_the_four_envs(tmp_path):
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import load_spec

    spec = load_spec("paper-highway")
    assert list(spec.envs) == ENVS
    rows = ["PPO", "CARRL (PPO, ours)", "RADIAL", "WocaR", "RAD", "A2B", "A3B"]
    assert [m.name for m in spec.methods] == rows
    train = {(c["env"], c["method"]) for c in build_cells(spec, tmp_path) if c["kind"] == "train"}
    assert train == {(e, m) for e in ENVS for m in rows}
    assert spec.priority == ["PPO", "A3B", "RADIAL", "WocaR"]
