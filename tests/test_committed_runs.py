"""Every committed run still loads and reproduces its stored scores, and every committed grid
keeps its cell keys: a moved class, a renamed config key or a changed cell-key recipe would
orphan the results under results/ (their checkpoints pickle class paths; their cells are found
by key)."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from acoe.core.paths import resolve

RESULTS = Path(__file__).resolve().parents[1] / "results"
DATABASES = sorted(RESULTS.glob("*.db"))


def _read(db: Path, query: str, *args) -> list[sqlite3.Row]:
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    conn.row_factory = sqlite3.Row
    try:
        return conn.execute(query, args).fetchall()
    finally:
        conn.close()


def _clean_cells() -> dict[str, tuple[Path, dict, list[float]]]:
    """Per PPO-family algorithm, one committed run (seed 0; the first by path) and its grid's clean
    evaluation cell: (run dir, cell spec, the first 2 stored episode returns)."""
    out: dict[str, tuple[Path, dict, list[float]]] = {}
    for db in DATABASES:
        rows = _read(
            db,
            "SELECT r.algo, r.path, c.spec, e.id FROM evaluations e JOIN runs r ON r.uid = e.run_uid "
            "JOIN cells c ON c.key = e.cell_key WHERE e.attack = 'none' AND r.seed = 0 "
            "AND c.status = 'done' ORDER BY r.path, e.id",
        )
        for r in rows:
            spec = json.loads(r["spec"])
            if r["algo"] in out or spec.get("rounds") not in (None, 1):
                continue
            eps = [
                e["return"]
                for e in _read(db, "SELECT return FROM episodes WHERE evaluation_id = ? ORDER BY idx LIMIT 2", r["id"])
            ]
            out[r["algo"]] = (resolve(r["path"], db.parent), spec, eps)
    return out


CLEAN = _clean_cells()
PPO_FAMILY = ["ppo", "sa-ppo", "radial-ppo", "wocar-ppo", "rad-ppo", "protected-ppo", "carrl-ppo", "a2b-ppo", "a3b-ppo"]


def test_every_ppo_family_method_has_a_committed_run():
    assert set(PPO_FAMILY) <= set(CLEAN), sorted(set(PPO_FAMILY) - set(CLEAN))


@pytest.mark.parametrize("algo", PPO_FAMILY)
def test_a_committed_run_reproduces_its_first_two_clean_episodes(algo):
    from acoe.runs.agent import load

    path, spec, stored = CLEAN[algo]
    agent = load(path, device="cpu")
    assert agent.config.algo == algo
    if "rounds" in spec:  # a policy set: its EXP3 round first, then the scored episodes
        from acoe.evaluation.suite import adapted_suite

        (entry,) = adapted_suite(
            agent,
            ["none"],
            None,
            2,
            spec["rounds"] or int(agent.config.hp.rounds),
            seed=spec["seed"],
            n_envs=spec["n_envs"],
        )
        replayed = [e.ret for e in entry.result.episodes]
    else:
        # with the cell's n_envs: a policy batch of another size rounds differently (MKL), and a
        # MuJoCo episode turns the last bit into a different return
        replayed = [e.ret for e in agent.evaluate(2, spec["seed"], n_envs=spec["n_envs"]).episodes[:2]]
    assert replayed == pytest.approx(stored, rel=1e-9, abs=1e-9), (path.name, replayed, stored)


def _committed_grids() -> list[tuple[Path, str]]:
    from acoe.experiments.spec import preset_names

    names = set(preset_names())
    return [
        (db, g["grid"]) for db in DATABASES for g in _read(db, "SELECT DISTINCT grid FROM cells") if g["grid"] in names
    ]


@pytest.mark.parametrize("db, grid", _committed_grids(), ids=lambda v: v if isinstance(v, str) else v.name)
def test_a_committed_grid_keeps_its_cell_keys(db, grid):
    """Every finished cell the database holds for a shipped grid is a cell the grid builds today,
    so `acoe bench GRID` skips it instead of training or evaluating it again."""
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import load_spec

    built = {c["key"] for c in build_cells(load_spec(grid), RESULTS / "bench")}
    done = {r["key"] for r in _read(db, "SELECT key FROM cells WHERE grid = ? AND status = 'done'", grid)}
    excused = LEGACY.get(grid, set()) | set(_older_preset_cells(db, grid))
    assert done <= built | excused, sorted(done - built)[:5]


def _older_preset_cells(db: Path, grid: str) -> dict[str, str]:
    """{key: method} of the finished cells built on runs trained at an older version of their
    training preset (whose key therefore lacks today's ``preset_version``), and of the cells built
    on those runs: they stay as the record of that version, and the grid trains its rows again."""
    from acoe.experiments.cells import preset_revision

    cells = {
        r["key"]: json.loads(r["spec"])
        for r in _read(db, "SELECT key, spec FROM cells WHERE grid = ? AND status = 'done'", grid)
    }
    older = {
        k
        for k, c in cells.items()
        if c["kind"] == "train"
        and not c.get("existing")
        and c.get("preset_version") != preset_revision(c["algo"], c["env"]).get("preset_version")
    }
    return {k: c["method"] for k, c in cells.items() if k in older or c.get("train") in older}


def test_only_the_rows_of_a_changed_preset_are_trained_again():
    """wocar-ppo-mujoco and rad-ppo-mujoco version 2 (ε_w 0.01) retrain baselines-hopper's WocaR-PPO
    and RAD-PPO rows, every cell built on their runs with them, and nothing else."""
    from acoe.experiments.cells import build_cells, preset_revision
    from acoe.experiments.spec import load_spec

    db = RESULTS / "mujoco.db"
    older = _older_preset_cells(db, "baselines-hopper")
    assert set(older.values()) == {"WocaR-PPO", "RAD-PPO"}
    marks = ",".join("?" * len(older))
    kinds = [json.loads(r["spec"])["kind"] for r in _read(db, f"SELECT spec FROM cells WHERE key IN ({marks})", *older)]
    # per row: 3 runs; a PA-AD attacker, 12 evaluations (clean, 5 attacks in each unit, PA-AD) and 2
    # certificates per run
    assert sorted(kinds) == sorted(["train"] * 6 + ["adversary"] * 6 + ["eval"] * 72 + ["certify"] * 12)
    built = {c["key"]: c for c in build_cells(load_spec("baselines-hopper"), RESULTS / "bench")}
    assert not set(older) & set(built)  # their new cells are other cells
    rows = {(c["method"], c.get("preset_version")) for c in built.values() if c["kind"] == "train"}
    assert ("WocaR-PPO", 2) in rows and ("RAD-PPO", 2) in rows and ("PPO", None) in rows
    assert preset_revision("ppo", "Hopper-v5") == {} and preset_revision("wocar-ppo", "Hopper-v5") == {
        "preset_version": 2
    }


#: Finished cells a grid's spec no longer builds, kept on purpose: baselines-hopper's first three
#: PA-AD attackers against A3B (official), trained at SB3's defaults before the grid set the
#: directors' settings, and their evaluations (the finding in docs/results.md).
LEGACY = {
    "baselines-hopper": {
        "adversary-3e2f77616f9b8651",
        "adversary-9f34849ba4e471fc",
        "adversary-cfce9d612e870f62",
        "eval-5ef60139b70a8487",
        "eval-9aa409b4aa0616aa",
        "eval-cbeb2539c7558782",
    }
}


FIXTURES = Path(__file__).resolve().parent / "fixtures" / "runs"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


@pytest.mark.parametrize("algo", sorted(EXPECTED))
def test_a_fixture_run_reproduces_its_first_two_episodes(algo):
    """The methods no committed grid holds (the DQN family, the LSTM variants, CARRL): tiny
    CartPole-v1 runs made by tests/fixtures/make_runs.py before the package moves."""
    from acoe.evaluation.suite import run_suite
    from acoe.runs.agent import load

    agent = load(FIXTURES / algo, device="cpu")
    assert agent.config.algo == algo
    entries = run_suite(agent, ["none", "mad"], [0.1], 2, seed=0, n_envs=1)
    assert {e.attack: [ep.ret for ep in e.result.episodes] for e in entries} == EXPECTED[algo]
