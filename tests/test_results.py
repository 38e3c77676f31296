"""The committed results/ folder: every run its databases name is there, inside the folder, with
a verified last checkpoint; runs of different methods load and replay their stored episodes."""

import json
import sqlite3
from pathlib import Path

import pytest
import torch

from acoe.core.paths import resolve

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATABASES = sorted(RESULTS.glob("*.db")) + sorted(RESULTS.glob("bench/**/*.db"))


def _read(db: Path, query: str, args=()) -> list[sqlite3.Row]:
    """Rows of `query` on `db`, opened read-only (the committed file is left untouched)."""
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    conn.row_factory = sqlite3.Row
    try:
        return conn.execute(query, args).fetchall()
    finally:
        conn.close()


def test_the_committed_databases_name_only_paths_inside_results():
    from acoe.runs.rundir import RunDir

    assert DATABASES, "no results database committed"
    for db in DATABASES:
        assert _read(db, "PRAGMA user_version")[0][0] >= 5  # paths relative from version 5 on
        for row in _read(db, "SELECT name, path FROM runs"):
            assert not Path(row["path"]).is_absolute(), (db.name, row["path"])
            run = RunDir.open(resolve(row["path"], db.parent))
            assert run.path.resolve().is_relative_to(RESULTS) and run.path.name == row["name"]
            run.latest_checkpoint()  # verified against its manifest
        for row in _read(db, "SELECT spec, result FROM cells"):
            for data in (json.loads(row["spec"]), json.loads(row["result"] or "{}")):
                assert not Path(data.get("path", "")).is_absolute(), (db.name, data["path"])
        for row in _read(db, "SELECT attack_params FROM evaluations WHERE attack_params LIKE '%path%'"):
            params = json.loads(row["attack_params"])
            adv = resolve(params["path"], db.parent)
            assert (adv / "adversary.json").is_file() and (adv / "model.zip").is_file()
            assert all((adv / "levels" / f"level-{k}" / "model.zip").is_file() for k in range(1, 6))
            assert resolve(params["adversary"]["victim_path"], db.parent).is_dir()


# (database, run name): a MuJoCo PPO run and a highway RAD run, a few seconds each
REPLAYED = [("mujoco.db", "hopper-v5_ppo_s0_c633ae"), ("highway.db", "highway-fast-v0_rad_s0_304f72")]


@pytest.mark.slow
@pytest.mark.parametrize("db_name, run_name", REPLAYED)
def test_a_committed_run_loads_and_replays_its_first_clean_episodes(db_name, run_name):
    import acoe
    from acoe.evaluation.suite import run_suite

    db = RESULTS / db_name
    (run,) = _read(db, "SELECT uid, path FROM runs WHERE name = ?", (run_name,))
    evaluation = _read(
        db,
        "SELECT e.id, e.seed, c.spec FROM evaluations e JOIN cells c ON c.key = e.cell_key "
        "WHERE e.run_uid = ? AND e.attack = 'none' ORDER BY e.id LIMIT 1",
        (run["uid"],),
    )[0]
    stored = [
        (r["return"], r["length"])
        for r in _read(
            db, "SELECT return, length FROM episodes WHERE evaluation_id = ? ORDER BY idx LIMIT 2", (evaluation["id"],)
        )
    ]
    spec = json.loads(evaluation["spec"])
    agent = acoe.load(resolve(run["path"], db.parent), device="cpu")
    # the cell's own number of envs, one episode each: the policy sees batches of the same shape as
    # when the cell ran (a batch of 2 moves Hopper's returns by ~1e-3 relative), so the numbers are exact
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the grid ran its cells
    try:
        (entry,) = run_suite(
            agent,
            ["none"],
            None,
            spec["n_envs"],
            seed=evaluation["seed"],
            n_envs=spec["n_envs"],
            eps_preset=spec["eps_preset"],
        )
    finally:
        torch.set_num_threads(threads)
    assert [(e.ret, e.length) for e in entry.result.episodes[:2]] == stored
