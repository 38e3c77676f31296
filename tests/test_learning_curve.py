"""Learning curves from checkpoints (`acoe curve`, grid `evaluation: {curve: true}`) and the
budget rule (first step where the mean clean return over runs reaches a share of a target)."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from acoe.core.errors import AcoeError
from acoe.envs.episodes import Episode
from acoe.evaluation.learning_curve import budget, mean_curve
from acoe.runs.store import MIGRATIONS, SCHEMA_VERSION, ResultsDB


@pytest.fixture(scope="module")
def curve_run(tmp_path_factory):
    """PPO on CartPole-v1, 2,048 steps with a checkpoint every 512 (all four kept)."""
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    out = tmp_path_factory.mktemp("curve") / "cartpole-ppo"
    cfg = resolve_config(
        "CartPole-v1", "ppo", extra={"steps": 2048, "seed": 0, "checkpoint_every": 512, "keep_checkpoints": 8}
    )
    train(cfg, out, progress=False)
    return Path(out)


def test_mean_curve_and_budget_by_hand():
    curves = {0: {10: 1.0, 20: 9.0, 30: 10.0}, 1: {10: 3.0, 20: 8.0, 30: 12.0, 40: 12.0}}
    assert mean_curve(curves) == {10: 2.0, 20: 8.5, 30: 11.0}  # step 40: one run only
    assert budget(curves, target=10.0, fraction=0.85) == 20  # 8.5 ≥ 8.5
    assert budget(curves, target=10.0, fraction=0.86) == 30
    assert budget(curves, target=12.0, fraction=0.95) is None  # 11.0 < 11.4
    assert budget({0: {5: 3.0, 6: 1.0}}, target=2.0, fraction=1.0) == 5  # the first crossing, not the last
    with pytest.raises(AcoeError, match="fraction"):
        budget(curves, 10.0, fraction=0.0)
    with pytest.raises(AcoeError, match="positive"):
        budget(curves, -1.0)


def test_curve_points_upsert_and_filter(tmp_path):
    with ResultsDB(tmp_path / "a.db") as db:
        db.upsert_run(
            {
                "uid": "r",
                "env": "CartPole-v1",
                "algo": "ppo",
                "seed": 0,
                "steps": 10,
                "steps_done": 10,
                "status": "finished",
            },
            tmp_path / "r",
            {},
        )
        db.add_curve_point("r", 512, [Episode(1.0, 10), Episode(3.0, 30)], seed=0)
        db.add_curve_point("r", 512, [Episode(5.0, 50), Episode(7.0, 70)], seed=0)  # replaces
        db.add_curve_point("r", 256, [Episode(2.0, 20)], seed=0)
        db.add_curve_point("r", 512, [Episode(9.0, 90)], seed=1)
        rows = db.curve_points("r", seed=0)
        assert [(r["step"], r["episodes"], r["mean_return"], r["std_return"], r["mean_length"]) for r in rows] == [
            (256, 1, 2.0, 0.0, 20.0),
            (512, 2, 6.0, 1.0, 60.0),
        ]
        assert [r["mean_return"] for r in db.curve_points("r", seed=1)] == [9.0]
        assert len(db.curve_points(episodes=1)) == 2
        assert db.forget_run("r") is False  # its curve points refer to it
        with pytest.raises(AcoeError, match="not in the results database"):
            db.add_curve_point("nope", 1, [Episode(1.0, 1)], seed=0)
        with pytest.raises(AcoeError, match="at least one episode"):
            db.add_curve_point("r", 1, [], seed=0)


def test_a_version_5_database_gains_curve_points(tmp_path):
    path = tmp_path / "v5.db"
    conn = sqlite3.connect(path)
    conn.executescript(MIGRATIONS[1] + MIGRATIONS[2] + MIGRATIONS[3] + MIGRATIONS[4])
    conn.execute("PRAGMA user_version = 5")
    conn.commit()
    conn.close()
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        assert db.curve_points() == []


def test_load_a_kept_checkpoint_by_step(curve_run):
    from acoe.runs.agent import load
    from acoe.runs.rundir import RunDir

    assert RunDir.open(curve_run).checkpoint_steps() == [512, 1024, 1536, 2048]
    assert load(curve_run, checkpoint=1024).steps == 1024
    assert load(curve_run).steps == 2048
    with pytest.raises(AcoeError, match=r"no checkpoint at step 1000 \(it keeps 512, 1,024, 1,536, 2,048\)"):
        load(curve_run, checkpoint=1000)


def test_curve_cli_stores_points_and_resumes_them(curve_run, cli, tmp_path):
    db = tmp_path / "c.db"
    code, out, err = cli("curve", curve_run, "--episodes", "3", "--db", db, "--target", "500", "--no-progress")
    assert code == 0, err
    with ResultsDB(db) as store:
        points = store.curve_points()
    assert [p["step"] for p in points] == [512, 1024, 1536, 2048]
    assert "budget: the run (one seed) never reaches 95% of 500 (475.00) in 2,048 steps" in out
    # the last point is the run's clean evaluation: the same episodes as `acoe evaluate`
    code, ev_out, err = cli("evaluate", curve_run, "--episodes", "3", "--db", db, "--no-progress")
    assert code == 0, err
    with ResultsDB(db) as store:
        (clean,) = store.evaluations()
        assert clean["mean_return"] == points[-1]["mean_return"]
    code, again, err = cli("curve", curve_run, "--episodes", "3", "--db", db, "--no-progress")
    assert code == 0, err
    assert again.count("(stored)") == 4
    first = points[0]["mean_return"]
    code, out, err = cli(
        "curve", curve_run, "--episodes", "3", "--db", db, "--no-progress", "--target", str(first), "--fraction", "1"
    )
    assert code == 0, err
    assert "first reaches 100%" in out and "at step 512" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fraction", "0"], "--fraction must be in (0, 1]"),
        (["--target", "-3"], "--target must be a positive return"),
        (["--episodes", "0"], "--episodes must be positive"),
    ],
)
def test_curve_cli_refuses_bad_input_in_one_line(curve_run, cli, tmp_path, args, message):
    code, out, err = cli("curve", curve_run, *args, "--db", tmp_path / "x.db")
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.db").exists()


def test_curve_cli_refuses_a_run_without_checkpoints(cli, tmp_path):
    code, _, err = cli("curve", tmp_path, "--db", tmp_path / "x.db")
    assert code == 2 and "not an acoe run directory" in err


SPEC = """
version: 1
name: curve-grid
envs: [CartPole-v1]
methods:
  - {name: PPO, algo: ppo}
seeds: 2
steps: 1024
set: {checkpoint_every: 512, keep_checkpoints: 4}
evaluation: {episodes: 3, seed: 0, attacks: [none], curve: true}
budget: {targets: {CartPole-v1: 9.0}, fraction: 0.5}
"""


def test_grid_curve_cells_report_the_budget(cli, tmp_path):
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import load_spec

    spec_file = tmp_path / "g.yaml"
    spec_file.write_text(SPEC)
    spec = load_spec(str(spec_file))
    cells = build_cells(spec, tmp_path / "out")
    assert [c["kind"] for c in cells] == ["train", "train", "eval", "eval", "curve", "curve"]
    assert [c["points"] for c in cells if c["kind"] == "curve"] == [2, 2]
    # the curve cells add cells; the others keep the keys they had without them
    spec_file.write_text(
        SPEC.replace(", curve: true", "").replace("budget: {targets: {CartPole-v1: 9.0}, fraction: 0.5}\n", "")
    )
    assert [c["key"] for c in build_cells(load_spec(str(spec_file)), tmp_path / "out")] == [
        c["key"] for c in cells if c["kind"] != "curve"
    ]
    spec_file.write_text(SPEC)
    code, out, err = cli("bench", spec_file, "--out", tmp_path / "out", "--db", tmp_path / "g.db", "--no-progress")
    assert code == 0, err
    assert "budget: CartPole-v1 PPO (2 runs): the mean clean return first reaches 50% of 9 (4.50) at step 512" in out
    page = (tmp_path / "out" / "curve-grid" / "report" / "curves.md").read_text()
    assert "| 512 | " in page and "| 1,024 | " in page and "PPO (2 runs)" in page
    assert (tmp_path / "out" / "curve-grid" / "report" / "plots" / "checkpoints-cartpole-v1.png").is_file()
    code, out, err = cli("bench", spec_file, "--out", tmp_path / "out", "--db", tmp_path / "g.db", "--no-progress")
    assert code == 0 and "all 6 cells are done" in out + err


@pytest.mark.parametrize(
    "replace, message",
    [
        (
            (
                "evaluation: {episodes: 3, seed: 0, attacks: [none], curve: true}",
                "evaluation: {episodes: 3, seed: 0, attacks: [none]}",
            ),
            "set evaluation.curve: true",
        ),
        (("CartPole-v1: 9.0", "Pendulum-v1: 9.0"), "budget.targets.Pendulum-v1: not one of the grid's envs"),
        (("CartPole-v1: 9.0", "CartPole-v1: -1"), "expected a positive return"),
        (("fraction: 0.5", "fraction: 2"), "budget.fraction: expected a number in (0, 1]"),
        (("fraction: 0.5", "fractoin: 0.5"), "budget.fractoin: unknown key"),
        (("curve: true", "curve: yes please"), "evaluation.curve: expected true or false"),
    ],
)
def test_grid_budget_is_validated(tmp_path, replace, message):
    from acoe.experiments.spec import load_spec

    spec_file = tmp_path / "g.yaml"
    spec_file.write_text(SPEC.replace(*replace))
    with pytest.raises(AcoeError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        load_spec(str(spec_file))
