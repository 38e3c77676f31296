import multiprocessing as mp
import sqlite3
from pathlib import Path

import pytest

from acoe.core.errors import AcoeError
from acoe.envs.episodes import Episode
from acoe.runs.store import SCHEMA_VERSION, ResultsDB, default_db_path

META = {
    "uid": "run-a",
    "name": "a",
    "env": "CartPole-v1",
    "family": "classic",
    "algo": "ppo",
    "seed": 0,
    "steps": 100,
    "steps_done": 100,
    "status": "finished",
}


def _writer(path, worker, n):
    with ResultsDB(path) as db:
        for k in range(n):
            db.add_evaluation("run-a", [Episode(float(worker * 1000 + k), 10 + j) for j in range(5)], seed=worker)


def test_schema_is_created_on_a_new_path(tmp_path):
    path = tmp_path / "sub" / "new.db"
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION
        tables = {r[0] for r in db.conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"runs", "evaluations", "episodes"} <= tables


def test_default_path_follows_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ACOE_DB", str(tmp_path / "x.db"))
    assert default_db_path() == tmp_path / "x.db"
    monkeypatch.delenv("ACOE_DB")
    assert str(default_db_path()) == "runs/acoe.db"


def test_evaluation_round_trip_and_statistics(tmp_path):
    with ResultsDB(tmp_path / "r.db") as db:
        db.upsert_run(META, tmp_path, {"env": "CartPole-v1"})
        eid = db.add_evaluation("run-a", [Episode(1.0, 3), Episode(3.0, 5, {"k": 1})], seed=7)
        (row,) = db.evaluations("run-a")
        assert (row["id"], row["attack"], row["eps"], row["seed"], row["episodes"]) == (eid, "none", 0.0, 7, 2)
        assert row["mean_return"] == 2.0 and row["std_return"] == 1.0 and row["mean_length"] == 4.0
        eps = db.episodes(eid)
        assert [(e["idx"], e["return"], e["length"], e["extras"]) for e in eps] == [
            (0, 1.0, 3, "{}"),
            (1, 3.0, 5, '{"k": 1}'),
        ]


def test_upsert_updates_progress(tmp_path):
    with ResultsDB(tmp_path / "r.db") as db:
        db.upsert_run({**META, "steps_done": 10, "status": "running"}, tmp_path, {})
        db.upsert_run(META, tmp_path, {})
        (row,) = db.runs()
        assert (row["steps_done"], row["status"]) == (100, "finished")


def test_evaluation_of_unknown_run_writes_nothing(tmp_path):
    with ResultsDB(tmp_path / "r.db") as db:
        with pytest.raises(AcoeError, match="not in the results database"):
            db.add_evaluation("nope", [Episode(1.0, 1)], seed=0)
        assert db.evaluations() == []
        assert db.conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 0


def test_concurrent_writers_keep_every_row(tmp_path):
    path = tmp_path / "c.db"
    with ResultsDB(path) as db:
        db.upsert_run(META, tmp_path, {})
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_writer, args=(path, w, 25)) for w in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    with ResultsDB(path) as db:
        assert len(db.evaluations()) == 100
        assert db.conn.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 500
        means = sorted(r["mean_return"] for r in db.evaluations())
    assert means == sorted(float(w * 1000 + k) for w in range(4) for k in range(25))
    assert sqlite3.connect(path).execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_concurrent_schema_creation(tmp_path):
    path = tmp_path / "fresh.db"
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=ResultsDB, args=(path,)) for _ in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION


def test_newer_schema_is_refused_untouched(tmp_path):
    path = tmp_path / "future.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE other (x)")
    conn.execute("PRAGMA user_version = 99")
    conn.commit()
    conn.close()
    with pytest.raises(AcoeError, match="schema version 99, newer"):
        ResultsDB(path)
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == 99
    assert {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")} == {"other"}


def test_not_a_database_is_a_clear_error(tmp_path):
    path = tmp_path / "junk.db"
    path.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(AcoeError, match="cannot be opened"):
        ResultsDB(path)


def test_a_version_1_database_is_migrated_keeping_its_rows(tmp_path):
    from acoe.runs.store import MIGRATIONS

    path = tmp_path / "v1.db"
    conn = sqlite3.connect(path)
    conn.executescript(MIGRATIONS[1])
    conn.execute(
        "INSERT INTO runs (uid, name, path, env, algo, seed, steps, status, created_at, updated_at) "
        "VALUES ('run-a', 'a', '/x', 'CartPole-v1', 'ppo', 0, 100, 'finished', 0, 0)"
    )
    conn.execute(
        "INSERT INTO evaluations (run_uid, seed, episodes, deterministic, mean_return, std_return, "
        "mean_length, created_at) VALUES ('run-a', 0, 1, 1, 5.0, 0.0, 10, 0)"
    )
    conn.execute("PRAGMA user_version = 1")
    conn.commit()
    conn.close()
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        (ev,) = db.evaluations()
        assert ev["mean_return"] == 5.0 and ev["cell_key"] is None and ev["eps_units"] == "policy"
        db.register_cells("g", [("eval-1", "eval", {"attack": "none"})])
        db.start_cell("eval-1")
        ids = db.finish_cell(
            "eval-1", run_uid="run-a", evaluations=[{"run_uid": "run-a", "seed": 0, "episodes": [Episode(3.0, 4)]}]
        )
        # finishing again (a retried cell) replaces its rows instead of adding to them
        ids2 = db.finish_cell(
            "eval-1", run_uid="run-a", evaluations=[{"run_uid": "run-a", "seed": 0, "episodes": [Episode(4.0, 4)]}]
        )
        rows = db.conn.execute("SELECT id, mean_return FROM evaluations WHERE cell_key = 'eval-1'").fetchall()
        assert [tuple(r) for r in rows] == [(ids2[0], 4.0)] and ids != ids2
        assert db.cell("eval-1")["status"] == "done" and db.cell("eval-1")["attempts"] == 1


def test_an_interrupt_after_commit_stays_an_interrupt(tmp_path):
    """A KeyboardInterrupt that lands once the transaction has ended must reach the caller as
    itself: a failing ROLLBACK used to replace it with an OperationalError, and a training run
    then shrugged the Ctrl-C off as a database warning."""
    from acoe.runs.store import ResultsDB

    def commit_then_interrupt(conn):
        conn.execute("COMMIT")
        raise KeyboardInterrupt

    with ResultsDB(tmp_path / "x.db") as db:
        with pytest.raises(KeyboardInterrupt):
            db._write(commit_then_interrupt)
        assert not db.conn.in_transaction


# -- stored paths (schema 5) ------------------------------------------------------------------
def _v4_database(path):
    """An empty database at schema version 4, as acoe wrote before paths were relative."""
    from acoe.runs.store import MIGRATIONS

    conn = sqlite3.connect(path)
    for v in range(1, 5):
        conn.executescript(MIGRATIONS[v])
    conn.execute("PRAGMA user_version = 4")
    conn.commit()
    return conn


def test_a_version_4_database_gets_relative_paths_that_still_resolve(tmp_path):
    import json

    results = tmp_path / "results"
    run_a, adv_a = results / "bench" / "g" / "run-a", results / "bench" / "g" / "adversaries" / "adv-a"
    run_b = results / "bench" / "g" / "run-b"  # recorded at an old place that is gone
    run_c = tmp_path / "elsewhere" / "run-c"  # outside the results folder: stays absolute
    for d in (run_a, adv_a, run_b, run_c):
        d.mkdir(parents=True)
    gone = tmp_path / "gone" / "results" / "bench" / "g" / "run-b"
    conn = _v4_database(results / "r.db")
    for uid, path in (("a", run_a), ("b", gone), ("c", run_c), ("d", "/nowhere/run-d")):
        conn.execute(
            "INSERT INTO runs (uid, name, path, env, algo, seed, steps, status, created_at, updated_at) "
            "VALUES (?, ?, ?, 'Hopper-v5', 'ppo', 0, 100, 'finished', 0, 0)",
            (uid, uid, str(path)),
        )
    conn.execute(
        "INSERT INTO cells (key, grid, kind, spec, status, result) VALUES ('train-a', 'g', 'train', ?, 'done', ?)",
        (json.dumps({"path": str(run_a), "seed": 0}), json.dumps({"path": str(run_a)})),
    )
    conn.execute(
        "INSERT INTO cells (key, grid, kind, spec, status, result) VALUES ('adversary-a', 'g', "
        "'adversary', ?, 'done', ?)",
        (json.dumps({"path": str(adv_a)}), json.dumps({"path": str(adv_a), "eps": 0.075})),
    )
    conn.execute(
        "INSERT INTO cells (key, grid, kind, spec) VALUES ('eval-a', 'g', 'eval', ?)",
        (json.dumps({"attack": "paad", "train": "train-a"}),),
    )
    # a pending cell's run, made nowhere yet, in the folder run-b's old place shows the rows came from
    conn.execute(
        "INSERT INTO cells (key, grid, kind, spec) VALUES ('train-e', 'g', 'train', ?)",
        (json.dumps({"path": str(gone.with_name("run-e"))}),),
    )
    params = {"level": 5, "path": str(adv_a), "adversary": {"kind": "paad", "victim_path": str(gone)}}
    conn.execute(
        "INSERT INTO evaluations (run_uid, attack, attack_params, seed, episodes, deterministic, "
        "mean_return, std_return, mean_length, created_at, cell_key) VALUES ('a', 'paad', ?, 0, 1, 1, "
        "5.0, 0.0, 10, 0, 'eval-a')",
        (json.dumps(params),),
    )
    conn.commit()
    conn.close()

    with ResultsDB(results / "r.db") as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        raw = {r["uid"]: r["path"] for r in db.runs()}
        assert raw == {"a": "bench/g/run-a", "b": "bench/g/run-b", "c": str(run_c), "d": "/nowhere/run-d"}
        assert {r["uid"]: db.run_path(r) for r in db.runs()} == {
            "a": run_a,
            "b": run_b,
            "c": run_c,
            "d": Path("/nowhere/run-d"),
        }
        train, adv, ev = db.cell("train-a"), db.cell("adversary-a"), db.evaluations()[0]
        assert json.loads(train["spec"]) == {"path": "bench/g/run-a", "seed": 0}
        assert json.loads(adv["result"]) == {"path": "bench/g/adversaries/adv-a", "eps": 0.075}
        assert json.loads(db.cell("eval-a")["spec"]) == {"attack": "paad", "train": "train-a"}  # no path: as it was
        assert json.loads(db.cell("train-e")["spec"]) == {"path": "bench/g/run-e"}
        assert db.cell_spec(db.cell("train-e"))["path"] == str(results / "bench" / "g" / "run-e")
        assert json.loads(ev["attack_params"]) == {
            "level": 5,
            "path": "bench/g/adversaries/adv-a",
            "adversary": {"kind": "paad", "victim_path": "bench/g/run-b"},
        }
        assert db.cell_spec(train)["path"] == db.cell_result(train)["path"] == str(run_a)
        assert db.cell_result(adv) == {"path": str(adv_a), "eps": 0.075}
        assert db.attack_params(ev) == {
            "level": 5,
            "path": str(adv_a),
            "adversary": {"kind": "paad", "victim_path": str(run_b)},
        }


def test_paths_are_written_relative_to_the_results_folder(tmp_path):
    import json

    results = tmp_path / "results"
    inside, outside = results / "bench" / "run", tmp_path / "other" / "run"
    with ResultsDB(results / "r.db") as db:
        db.upsert_run(META, inside, {})
        db.upsert_run({**META, "uid": "run-b"}, outside, {})
        db.register_cells("g", [("train-1", "train", {"path": str(inside)})])
        db.finish_cell(
            "train-1",
            run_uid="run-a",
            result={"path": str(inside), "steps": 5},
            evaluations=[
                {
                    "run_uid": "run-a",
                    "seed": 0,
                    "episodes": [Episode(1.0, 1)],
                    "attack": "paad",
                    "attack_params": {"path": str(results / "adv"), "adversary": {"victim_path": str(inside)}},
                }
            ],
        )
        assert {r["uid"]: r["path"] for r in db.runs()} == {"run-a": "bench/run", "run-b": str(outside)}
        row = db.cell("train-1")
        assert json.loads(row["spec"])["path"] == json.loads(row["result"])["path"] == "bench/run"
        (ev,) = db.evaluations()
        assert json.loads(ev["attack_params"]) == {"path": "adv", "adversary": {"victim_path": "bench/run"}}
    moved = tmp_path / "moved"  # the whole results folder elsewhere: its paths come along
    results.rename(moved)
    with ResultsDB(moved / "r.db") as db:
        assert db.cell_result(db.cell("train-1"))["path"] == str(moved / "bench" / "run")
        assert db.attack_params(db.evaluations()[0])["adversary"]["victim_path"] == str(moved / "bench" / "run")


def test_resolving_a_stored_path_hand_cases(tmp_path):
    from acoe.core.paths import resolve, stored

    base = tmp_path / "results"
    (base / "bench" / "g" / "run").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    assert stored(base / "bench" / "g" / "run", base) == "bench/g/run"
    assert stored(tmp_path / "elsewhere", base) == str(tmp_path / "elsewhere")
    assert stored(tmp_path / "elsewhere", base / "bench", inside_only=False) == "../../elsewhere"
    assert resolve("bench/g/run", base) == base / "bench" / "g" / "run"
    assert resolve("../elsewhere", base) == tmp_path / "elsewhere"
    assert resolve(str(tmp_path / "elsewhere"), base) == tmp_path / "elsewhere"  # exists: as it is
    assert resolve("/old/results/bench/g/run", base) == base / "bench" / "g" / "run"  # the longest tail found
    assert resolve("/old/results/bench/g/missing", base) == Path("/old/results/bench/g/missing")
    # a run directory's own paths: also under the ancestors of its directory
    adv = base / "bench" / "g" / "adversaries" / "adv"
    assert resolve("/old/results/bench/g/run", adv, search_up=True) == base / "bench" / "g" / "run"
    assert resolve("/old/results/bench/g/run", adv) == Path("/old/results/bench/g/run")  # only under `base`


def test_the_checkpoint_recorder_mirrors_a_run_and_only_warns_when_it_cannot(cartpole_run, tmp_path):
    from acoe.core.errors import AcoeWarning
    from acoe.runs.rundir import RunDir
    from acoe.runs.store import run_recorder

    run = RunDir.open(cartpole_run)
    run_recorder(tmp_path / "r.db")(run)
    with ResultsDB(tmp_path / "r.db") as db:
        assert [r["uid"] for r in db.runs()] == [run.uid]
    (tmp_path / "not-a-db").write_text("plain text")
    with pytest.warns(AcoeWarning, match="could not record run in the database"):
        run_recorder(tmp_path / "not-a-db")(run)
