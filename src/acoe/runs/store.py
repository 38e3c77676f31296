"""The results database: one SQLite file for runs, evaluations and their episodes.

Default path ``runs/acoe.db``; ``$ACOE_DB`` or an explicit path overrides it. The schema is
versioned with ``PRAGMA user_version`` and migrated forward by `ResultsDB` on open; a file
from a newer acoe is refused rather than touched. Writes are single ``BEGIN IMMEDIATE``
transactions in WAL mode with a generous busy timeout, so several processes can record at
once without losing rows.

Schema (version 1)::

    runs(uid PK, name, path, env, family, algo, seed, steps, steps_done, status,
         config JSON, package_version, git_revision, created_at, updated_at)
    evaluations(id PK, run_uid → runs, attack, attack_params JSON, eps, seed, episodes,
                deterministic, mean_return, std_return, mean_length, package_version,
                created_at)
    episodes(evaluation_id → evaluations, idx, return, length, extras JSON;
             PK (evaluation_id, idx))

Version 2 adds the benchmark grid's units of work and ties evaluations to them::

    cells(key PK, grid, kind ∈ {train, adversary, eval}, spec JSON, status ∈ {pending,
          running, done, failed}, error, attempts, run_uid, result JSON, started_at,
          finished_at)
    evaluations.cell_key → cells (NULL for evaluations run by hand)

Version 3 records the units ε is stated in (rows from before it are policy-input units)::

    evaluations.eps_units ∈ {policy, raw}

Version 4 adds certified robustness (`acoe.evaluation.certify`), one row per (run, ε, units, bound method,
episodes, seed), written by upsert (recording the same certification again replaces it)::

    certifications(id PK, run_uid → runs, eps, eps_units, bound ∈ {ibp, crown-ibp}, episodes,
                   seed, kind ∈ {discrete, continuous}, states, acr, width_mean, width_max,
                   kl_mean, kl_max, wall_time, extras JSON, cell_key → cells, package_version,
                   created_at; UNIQUE (run_uid, eps, eps_units, bound, episodes, seed))

(`cells.kind` gains ``certify``.) `acr` (discrete actions) is the fraction of states whose greedy
action is certified; widths (continuous) are in action units, KL bounds in nats.

Version 5 changes no table: it stores every path relative to the results folder, the folder
holding the database file (`acoe.core.paths`), so the folder can be copied or cloned elsewhere and
still read. The paths are ``runs.path``, the ``path`` of a cell's spec and result JSON, and an
evaluation's ``attack_params`` ``path`` (a learned adversary's directory) and
``adversary.victim_path``. A path outside the results folder stays absolute. The migration
rewrites the absolute paths of older rows that lie in the results folder, or whose layout exists
there (``/old/results/bench/g/run`` → ``bench/g/run`` where that exists), or that lie in a folder
the found ones were written in (``/old/results/bench/g/not-run-yet``); on read, a relative
path is joined to the results folder and an absolute one that no longer exists is looked for
there the same way.

Version 6 adds learning curves (`acoe curve`): each kept checkpoint of a run evaluated clean, one
row per (run, checkpoint step, seed, episodes, deterministic), written by upsert::

    curve_points(run_uid → runs, step, seed, episodes, deterministic, mean_return, std_return,
                 mean_length, returns JSON, lengths JSON, cell_key → cells, package_version,
                 created_at; PK (run_uid, step, seed, episodes, deterministic))

(`cells.kind` gains ``curve``.) They are apart from `evaluations`, whose rows are of a run's final
checkpoint: no table or comparison reads a curve point as the run's result.

Version 7 records the ball each evaluation's attack perturbed in (rows from before it are L∞)::

    evaluations.norm ∈ {linf, l2, l1}
"""

from __future__ import annotations

import json
import math
import os
import random
import sqlite3
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..core.errors import AcoeError, AcoeWarning, check_creatable
from ..core.paths import relocate_all, resolve, stored
from ..core.version import __version__

DEFAULT_DB = Path("runs") / "acoe.db"
SCHEMA_VERSION = 7


def _param_paths(params: dict[str, Any], fn) -> dict[str, Any]:
    """`params` (an evaluation's attack parameters) with `fn` applied to the paths they name: a
    learned adversary's ``path`` and its ``adversary.victim_path``."""
    out = dict(params)
    if isinstance(out.get("path"), str) and out["path"]:
        out["path"] = fn(out["path"])
    adv = out.get("adversary")
    if isinstance(adv, dict) and isinstance(adv.get("victim_path"), str) and adv["victim_path"]:
        out["adversary"] = {**adv, "victim_path": fn(adv["victim_path"])}
    return out


def _with_path(data: dict[str, Any], fn) -> dict[str, Any]:
    """A cell's spec or result dict with `fn` applied to its ``path`` (if it has one)."""
    return {**data, "path": fn(data["path"])} if isinstance(data.get("path"), str) and data["path"] else data


def _relative_paths(conn: sqlite3.Connection, root: Path) -> None:
    """Migration 5: rewrite the stored paths relative to the results folder `root` where they
    lie in it or their layout exists there, or they lie in the folder the found ones were
    written in (`paths.relocate_all`); others stay as they are."""
    runs = conn.execute("SELECT uid, path FROM runs").fetchall()
    cells = [
        (k, json.loads(s), None if r is None else json.loads(r))
        for k, s, r in conn.execute("SELECT key, spec, result FROM cells").fetchall()
    ]
    evals = [(i, json.loads(p)) for i, p in conn.execute("SELECT id, attack_params FROM evaluations").fetchall()]
    values: list[str] = [p for _, p in runs]

    def collect(v: str) -> str:
        values.append(v)
        return v

    for _, spec, result in cells:
        _with_path(spec, collect)
        _with_path(result or {}, collect)
    for _, params in evals:
        _param_paths(params, collect)
    new = relocate_all(values, root)
    fix = new.__getitem__
    for uid, path in runs:
        if new[path] != path:
            conn.execute("UPDATE runs SET path = ? WHERE uid = ?", (new[path], uid))
    for key, spec, result in cells:
        spec2, result2 = _with_path(spec, fix), None if result is None else _with_path(result, fix)
        if spec2 != spec or result2 != result:
            conn.execute(
                "UPDATE cells SET spec = ?, result = ? WHERE key = ?",
                (
                    json.dumps(spec2, sort_keys=True),
                    None if result2 is None else json.dumps(result2, sort_keys=True),
                    key,
                ),
            )
    for eid, params in evals:
        params2 = _param_paths(params, fix)
        if params2 != params:
            conn.execute(
                "UPDATE evaluations SET attack_params = ? WHERE id = ?", (json.dumps(params2, sort_keys=True), eid)
            )


MIGRATIONS: dict[int, Any] = {
    1: """
    CREATE TABLE runs (
        uid TEXT PRIMARY KEY,
        name TEXT NOT NULL,
        path TEXT NOT NULL,
        env TEXT NOT NULL,
        family TEXT,
        algo TEXT NOT NULL,
        seed INTEGER NOT NULL,
        steps INTEGER NOT NULL,
        steps_done INTEGER NOT NULL DEFAULT 0,
        status TEXT NOT NULL,
        config TEXT,
        package_version TEXT,
        git_revision TEXT,
        created_at REAL NOT NULL,
        updated_at REAL NOT NULL
    );
    CREATE TABLE evaluations (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        run_uid TEXT NOT NULL REFERENCES runs(uid),
        attack TEXT NOT NULL DEFAULT 'none',
        attack_params TEXT NOT NULL DEFAULT '{}',
        eps REAL NOT NULL DEFAULT 0,
        seed INTEGER NOT NULL,
        episodes INTEGER NOT NULL,
        deterministic INTEGER NOT NULL,
        mean_return REAL NOT NULL,
        std_return REAL NOT NULL,
        mean_length REAL NOT NULL,
        package_version TEXT,
        created_at REAL NOT NULL
    );
    CREATE INDEX evaluations_run ON evaluations(run_uid);
    CREATE TABLE episodes (
        evaluation_id INTEGER NOT NULL REFERENCES evaluations(id) ON DELETE CASCADE,
        idx INTEGER NOT NULL,
        return REAL NOT NULL,
        length INTEGER NOT NULL,
        extras TEXT NOT NULL DEFAULT '{}',
        PRIMARY KEY (evaluation_id, idx)
    );
    """,
    2: """
    CREATE TABLE cells (
        key TEXT PRIMARY KEY,
        grid TEXT NOT NULL,
        kind TEXT NOT NULL,
        spec TEXT NOT NULL,
        status TEXT NOT NULL DEFAULT 'pending',
        error TEXT,
        attempts INTEGER NOT NULL DEFAULT 0,
        run_uid TEXT,
        result TEXT,
        started_at REAL,
        finished_at REAL
    );
    CREATE INDEX cells_grid ON cells(grid);
    ALTER TABLE evaluations ADD COLUMN cell_key TEXT REFERENCES cells(key);
    CREATE INDEX evaluations_cell ON evaluations(cell_key);
    """,
    3: """
    ALTER TABLE evaluations ADD COLUMN eps_units TEXT NOT NULL DEFAULT 'policy';
    """,
    4: """
    CREATE TABLE certifications (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        run_uid TEXT NOT NULL REFERENCES runs(uid),
        eps REAL NOT NULL,
        eps_units TEXT NOT NULL DEFAULT 'policy',
        bound TEXT NOT NULL,
        episodes INTEGER NOT NULL,
        seed INTEGER NOT NULL,
        kind TEXT NOT NULL,
        states INTEGER NOT NULL,
        acr REAL,
        width_mean REAL,
        width_max REAL,
        kl_mean REAL,
        kl_max REAL,
        wall_time REAL NOT NULL,
        extras TEXT NOT NULL DEFAULT '{}',
        cell_key TEXT REFERENCES cells(key),
        package_version TEXT,
        created_at REAL NOT NULL,
        UNIQUE (run_uid, eps, eps_units, bound, episodes, seed)
    );
    CREATE INDEX certifications_run ON certifications(run_uid);
    CREATE INDEX certifications_cell ON certifications(cell_key);
    """,
    5: _relative_paths,
    6: """
    CREATE TABLE curve_points (
        run_uid TEXT NOT NULL REFERENCES runs(uid),
        step INTEGER NOT NULL,
        seed INTEGER NOT NULL,
        episodes INTEGER NOT NULL,
        deterministic INTEGER NOT NULL,
        mean_return REAL NOT NULL,
        std_return REAL NOT NULL,
        mean_length REAL NOT NULL,
        returns TEXT NOT NULL,
        lengths TEXT NOT NULL,
        cell_key TEXT REFERENCES cells(key),
        package_version TEXT,
        created_at REAL NOT NULL,
        PRIMARY KEY (run_uid, step, seed, episodes, deterministic)
    );
    """,
    7: """
    ALTER TABLE evaluations ADD COLUMN norm TEXT NOT NULL DEFAULT 'linf';
    """,
}
CERT_KINDS = ("discrete", "continuous")
#: what a certification row stores per kind (the others stay NULL)
CERT_FIELDS = {"discrete": ("acr",), "continuous": ("width_mean", "width_max", "kl_mean", "kl_max")}
CELL_STATUSES = ("pending", "running", "done", "failed")


def default_db_path() -> Path:
    """``$ACOE_DB`` if set, else ``runs/acoe.db`` under the current directory."""
    return Path(os.environ.get("ACOE_DB") or DEFAULT_DB)


SQLITE_HEADER = b"SQLite format 3\x00"


def check_db_path(path: str | Path | None = None) -> Path:
    """The results database's path, refused (one line) where no database can be: a folder, a
    file that is not SQLite, a place under a file, or one this user cannot write. Writes nothing."""
    p = Path(path) if path is not None else default_db_path()
    if p.is_dir():
        raise AcoeError(f"results database {p} is a directory")
    if p.exists():
        try:
            with open(p, "rb") as fh:
                head = fh.read(len(SQLITE_HEADER))
        except OSError as exc:
            raise AcoeError(f"results database {p} cannot be read: {exc.strerror}") from None
        if head and head != SQLITE_HEADER:
            raise AcoeError(f"results database {p} cannot be opened: it is not an SQLite database")
        if not os.access(p, os.W_OK) or not os.access(p.absolute().parent, os.W_OK | os.X_OK):
            raise AcoeError(f"results database {p} is not writable")
    else:
        check_creatable(p, "results database")
    return p


def check_db_has_data(path: str | Path, hint: str) -> Path:
    """`path` if it is an existing, non-empty SQLite file; else a one-line error ending in `hint`.
    Creates nothing (a missing or 0-byte file stays as it is)."""
    p = check_db_path(path)
    if not p.exists():
        raise AcoeError(f"results database {p} does not exist; {hint}")
    if p.stat().st_size == 0:
        raise AcoeError(f"results database {p} is empty (0 bytes); {hint}")
    return p


def run_recorder(db_path: str | Path | None = None):
    """A checkpoint hook (``on_checkpoint``) that mirrors a run's metadata into the results
    database at `db_path` (default: $ACOE_DB or runs/acoe.db). A busy or unwritable database gives
    an `AcoeWarning`, never an error: the run must not die because of it."""

    def hook(run) -> None:
        try:
            with ResultsDB(db_path) as db:
                db.upsert_run(run.meta, run.path, run.config.to_dict())
        except Exception as exc:
            warnings.warn(f"could not record run in the database: {exc}", AcoeWarning, stacklevel=2)

    return hook


class ResultsDB:
    """A connection to the results database; creates and migrates the schema on open."""

    def __init__(self, path: str | Path | None = None, timeout: float = 60.0):
        self.path = check_db_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.conn = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
            self.conn.row_factory = sqlite3.Row
            self.conn.execute(f"PRAGMA busy_timeout = {int(timeout * 1000)}")
            self._wal(timeout)
            self.conn.execute("PRAGMA foreign_keys = ON")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            raise AcoeError(f"results database {self.path} cannot be opened: {exc}") from None

    def _wal(self, timeout: float) -> None:
        """Switch to WAL journaling. The switch needs the file to itself and SQLite can answer
        'database is locked' at once, without its busy handler, while other processes open a
        fresh database too: retry until `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            try:  # WAL is a property of the file: once set, nothing to switch and no lock taken
                if str(self.conn.execute("PRAGMA journal_mode").fetchone()[0]).lower() != "wal":
                    self.conn.execute("PRAGMA journal_mode = WAL")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
                time.sleep(0.02 + 0.03 * random.random())

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> ResultsDB:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- schema -------------------------------------------------------------------------
    @property
    def schema_version(self) -> int:
        return int(self.conn.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self) -> None:
        if self.schema_version != SCHEMA_VERSION:
            self._write(self._apply_migrations)

    def _apply_migrations(self, conn: sqlite3.Connection) -> None:
        version = self.schema_version  # re-read under the write lock
        if version > SCHEMA_VERSION:
            raise AcoeError(
                f"results database {self.path} has schema version {version}, "
                f"newer than this acoe ({SCHEMA_VERSION}); upgrade acoe"
            )
        for v in range(version + 1, SCHEMA_VERSION + 1):
            if callable(MIGRATIONS[v]):  # a migration of the rows, not of the schema
                MIGRATIONS[v](conn, self.root)
            else:
                for statement in MIGRATIONS[v].split(";"):
                    if statement.strip():
                        conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {v}")

    # -- paths --------------------------------------------------------------------------
    @property
    def root(self) -> Path:
        """The results folder: the folder holding the database (a link to the file stays where it
        is), which its paths are relative to."""
        return self.path.absolute().parent.resolve()

    def stored_path(self, path: str | Path) -> str:
        """`path` as the database stores it: relative to `root` if it lies there, else absolute."""
        return stored(path, self.root)

    def resolve(self, value: str | Path) -> Path:
        """The path a stored `value` names (see `acoe.core.paths.resolve`)."""
        return resolve(value, self.root)

    def cell_spec(self, row: sqlite3.Row) -> dict[str, Any]:
        """A cell row's spec, its ``path`` resolved."""
        return _with_path(json.loads(row["spec"]), lambda v: str(self.resolve(v)))

    def cell_result(self, row: sqlite3.Row) -> dict[str, Any]:
        """A cell row's result (``{}`` if none), its ``path`` resolved."""
        return _with_path(json.loads(row["result"] or "{}"), lambda v: str(self.resolve(v)))

    def run_path(self, row: sqlite3.Row) -> Path:
        """A run row's directory, resolved."""
        return self.resolve(row["path"])

    def attack_params(self, row: sqlite3.Row) -> dict[str, Any]:
        """An evaluation row's attack parameters, the paths they name resolved."""
        return _param_paths(json.loads(row["attack_params"]), lambda v: str(self.resolve(v)))

    def _write(self, fn):
        """Run `fn(conn)` in one immediate transaction; returns its result."""
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            out = fn(self.conn)
            self.conn.execute("COMMIT")
            return out
        except BaseException:
            # A Ctrl-C can land after COMMIT or before BEGIN took effect: roll back only an open
            # transaction, so the rollback never replaces the interrupt with an error of its own.
            if self.conn.in_transaction:
                self.conn.execute("ROLLBACK")
            raise

    # -- writes -------------------------------------------------------------------------
    def upsert_run(self, meta: dict[str, Any], path: str | Path, config: dict[str, Any]) -> None:
        """Insert or update a run from its run.json `meta` and resolved `config`."""
        row = (
            meta["uid"],
            meta.get("name", Path(path).name),
            self.stored_path(path),
            meta["env"],
            meta.get("family"),
            meta["algo"],
            int(meta["seed"]),
            int(meta["steps"]),
            int(meta["steps_done"]),
            meta["status"],
            json.dumps(config, sort_keys=True),
            meta.get("package_version"),
            meta.get("git_revision"),
            float(meta.get("created_at", time.time())),
            float(meta.get("updated_at", time.time())),
        )
        self._write(
            lambda c: c.execute(
                """INSERT INTO runs (uid, name, path, env, family, algo, seed, steps, steps_done,
                                 status, config, package_version, git_revision, created_at,
                                 updated_at)
               VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
               ON CONFLICT(uid) DO UPDATE SET path=excluded.path, steps_done=excluded.steps_done,
                   status=excluded.status, config=excluded.config,
                   git_revision=excluded.git_revision, updated_at=excluded.updated_at""",
                row,
            )
        )

    def forget_run(self, run_uid: str) -> bool:
        """Delete the row of run `run_uid` if nothing recorded refers to it (no evaluation, no
        certification, no cell): the row of a run whose directory was removed to start it again.
        Returns whether a row was deleted."""

        def write(c: sqlite3.Connection) -> bool:
            cur = c.execute(
                """DELETE FROM runs WHERE uid = ?
                     AND NOT EXISTS (SELECT 1 FROM evaluations WHERE run_uid = runs.uid)
                     AND NOT EXISTS (SELECT 1 FROM certifications WHERE run_uid = runs.uid)
                     AND NOT EXISTS (SELECT 1 FROM curve_points WHERE run_uid = runs.uid)
                     AND NOT EXISTS (SELECT 1 FROM cells WHERE run_uid = runs.uid)""",
                (run_uid,),
            )
            return cur.rowcount > 0

        return self._write(write)

    def add_evaluation(
        self,
        run_uid: str,
        episodes: Sequence[Any],
        seed: int,
        deterministic: bool = True,
        attack: str = "none",
        attack_params: dict[str, Any] | None = None,
        eps: float = 0.0,
        cell_key: str | None = None,
        eps_units: str = "policy",
        norm: str = "linf",
    ) -> int:
        """Record one evaluation and all its episodes atomically; returns the evaluation id.

        `episodes` are objects with ``ret``, ``length`` and ``extras`` (see `evaluation.Episode`);
        `eps` is in `eps_units` (``policy`` | ``raw``), the radius of a `norm` ball.
        """
        return self._write(
            lambda c: self._insert_evaluation(
                c, run_uid, episodes, seed, deterministic, attack, attack_params, eps, cell_key, eps_units, norm
            )
        )

    def _insert_evaluation(
        self,
        c: sqlite3.Connection,
        run_uid: str,
        episodes: Sequence[Any],
        seed: int,
        deterministic: bool,
        attack: str,
        attack_params: dict[str, Any] | None,
        eps: float,
        cell_key: str | None,
        eps_units: str = "policy",
        norm: str = "linf",
    ) -> int:
        from ..policy.threat import check_norm, check_units

        check_units(eps_units)
        check_norm(norm)
        if not episodes:
            raise AcoeError("an evaluation needs at least one episode")
        rets = [float(e.ret) for e in episodes]
        mean = sum(rets) / len(rets)
        std = math.sqrt(sum((r - mean) ** 2 for r in rets) / len(rets))
        mean_len = sum(e.length for e in episodes) / len(episodes)

        if c.execute("SELECT 1 FROM runs WHERE uid = ?", (run_uid,)).fetchone() is None:
            raise AcoeError(f"run {run_uid} is not in the results database {self.path}")
        cur = c.execute(
            """INSERT INTO evaluations (run_uid, attack, attack_params, eps, seed, episodes,
                   deterministic, mean_return, std_return, mean_length, package_version,
                   created_at, cell_key, eps_units, norm) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)""",
            (
                run_uid,
                attack,
                json.dumps(_param_paths(attack_params or {}, self.stored_path), sort_keys=True),
                float(eps),
                int(seed),
                len(episodes),
                int(bool(deterministic)),
                mean,
                std,
                mean_len,
                __version__,
                time.time(),
                cell_key,
                eps_units,
                norm,
            ),
        )
        assert cur.lastrowid is not None  # set by the INSERT
        eval_id = int(cur.lastrowid)
        c.executemany(
            "INSERT INTO episodes (evaluation_id, idx, return, length, extras) VALUES (?, ?, ?, ?, ?)",
            [
                (eval_id, i, float(e.ret), int(e.length), json.dumps(e.extras or {}, sort_keys=True))
                for i, e in enumerate(episodes)
            ],
        )
        return eval_id

    def add_curve_point(
        self,
        run_uid: str,
        step: int,
        episodes: Sequence[Any],
        seed: int,
        deterministic: bool = True,
        cell_key: str | None = None,
    ) -> None:
        """Record (or replace) the clean evaluation of run `run_uid`'s checkpoint at `step` env
        steps: `episodes` as for `add_evaluation`, their returns and lengths kept in order."""
        if not episodes:
            raise AcoeError("a curve point needs at least one episode")
        rets = [float(e.ret) for e in episodes]
        lens = [int(e.length) for e in episodes]
        mean = sum(rets) / len(rets)
        std = math.sqrt(sum((r - mean) ** 2 for r in rets) / len(rets))

        def write(c: sqlite3.Connection) -> None:
            if c.execute("SELECT 1 FROM runs WHERE uid = ?", (run_uid,)).fetchone() is None:
                raise AcoeError(f"run {run_uid} is not in the results database {self.path}")
            c.execute(
                """INSERT OR REPLACE INTO curve_points (run_uid, step, seed, episodes, deterministic,
                       mean_return, std_return, mean_length, returns, lengths, cell_key, package_version,
                       created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)""",
                (
                    run_uid,
                    int(step),
                    int(seed),
                    len(rets),
                    int(bool(deterministic)),
                    mean,
                    std,
                    sum(lens) / len(lens),
                    json.dumps(rets),
                    json.dumps(lens),
                    cell_key,
                    __version__,
                    time.time(),
                ),
            )

        self._write(write)

    def curve_points(
        self,
        run_uid: str | None = None,
        seed: int | None = None,
        episodes: int | None = None,
        deterministic: bool = True,
    ) -> list[sqlite3.Row]:
        """Curve points (of one run, or all; of one evaluation seed and episode count, or all), by
        run and step."""
        where = ["deterministic = ?"]
        args: list[int | str] = [int(bool(deterministic))]
        for col, value in (("run_uid", run_uid), ("seed", seed), ("episodes", episodes)):
            if value is not None:
                where.append(f"{col} = ?")
                args.append(value)
        return self.conn.execute(
            f"SELECT * FROM curve_points WHERE {' AND '.join(where)} ORDER BY run_uid, step", args
        ).fetchall()

    def add_certification(
        self,
        run_uid: str,
        *,
        eps: float,
        bound: str,
        episodes: int,
        seed: int,
        kind: str,
        states: int,
        wall_time: float,
        eps_units: str = "policy",
        acr: float | None = None,
        width_mean: float | None = None,
        width_max: float | None = None,
        kl_mean: float | None = None,
        kl_max: float | None = None,
        extras: dict[str, Any] | None = None,
        cell_key: str | None = None,
    ) -> int:
        """Record (insert or replace) one certification atomically; returns its row id.

        Keyed by (run_uid, eps, eps_units, bound, episodes, seed): recording it again updates
        the row. `kind` ``discrete`` needs `acr` in [0, 1]; ``continuous`` needs the four width
        and KL statistics (all ≥ 0). `eps` is in `eps_units`; `wall_time` in seconds.
        """
        return self.add_certifications(
            run_uid,
            [
                dict(
                    eps=eps,
                    eps_units=eps_units,
                    bound=bound,
                    episodes=episodes,
                    seed=seed,
                    kind=kind,
                    states=states,
                    acr=acr,
                    width_mean=width_mean,
                    width_max=width_max,
                    kl_mean=kl_mean,
                    kl_max=kl_max,
                    wall_time=wall_time,
                    extras=extras,
                )
            ],
            cell_key=cell_key,
        )[0]

    def add_certifications(
        self, run_uid: str, rows: Sequence[dict[str, Any]], cell_key: str | None = None
    ) -> list[int]:
        """Record several certifications of one run (keyword arguments of `add_certification`
        without `run_uid`) in one transaction: all of them or none; returns their ids."""
        return self._write(
            lambda c: [self._upsert_certification(c, {**r, "run_uid": run_uid, "cell_key": cell_key}) for r in rows]
        )

    def _upsert_certification(self, c: sqlite3.Connection, row: dict[str, Any]) -> int:
        from ..bounds import METHODS
        from ..policy.threat import check_eps, check_units

        check_units(row.get("eps_units", "policy"))
        eps = check_eps(row["eps"])
        if row["bound"] not in METHODS:
            raise AcoeError(f"unknown bound method {row['bound']!r} (choose from: {', '.join(METHODS)})")
        kind = row["kind"]
        if kind not in CERT_KINDS:
            raise AcoeError(f"unknown certification kind {kind!r} (choose from: {', '.join(CERT_KINDS)})")
        if int(row["states"]) < 1 or int(row["episodes"]) < 1:
            raise AcoeError("a certification needs at least one episode and one state")
        values: dict[str, float | None] = {}
        for name in ("acr", "width_mean", "width_max", "kl_mean", "kl_max"):
            v = row.get(name)
            if name in CERT_FIELDS[kind]:
                if v is None or not math.isfinite(float(v)) or float(v) < 0 or (name == "acr" and float(v) > 1):
                    raise AcoeError(
                        f"a {kind} certification needs a finite, non-negative {name}"
                        + (" in [0, 1]" if name == "acr" else "")
                        + f", got {v!r}"
                    )
                values[name] = float(v)
            elif v is not None:
                raise AcoeError(f"a {kind} certification has no {name}")
            else:
                values[name] = None
        if c.execute("SELECT 1 FROM runs WHERE uid = ?", (row["run_uid"],)).fetchone() is None:
            raise AcoeError(f"run {row['run_uid']} is not in the results database {self.path}")
        params = (
            row["run_uid"],
            eps,
            row.get("eps_units", "policy"),
            row["bound"],
            int(row["episodes"]),
            int(row["seed"]),
            kind,
            int(row["states"]),
            values["acr"],
            values["width_mean"],
            values["width_max"],
            values["kl_mean"],
            values["kl_max"],
            float(row["wall_time"]),
            json.dumps(row.get("extras") or {}, sort_keys=True),
            row.get("cell_key"),
            __version__,
            time.time(),
        )
        c.execute(
            """INSERT INTO certifications (run_uid, eps, eps_units, bound, episodes, seed, kind, states, acr,
                   width_mean, width_max, kl_mean, kl_max, wall_time, extras, cell_key, package_version, created_at)
               VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
               ON CONFLICT(run_uid, eps, eps_units, bound, episodes, seed) DO UPDATE SET
                   kind=excluded.kind, states=excluded.states, acr=excluded.acr, width_mean=excluded.width_mean,
                   width_max=excluded.width_max, kl_mean=excluded.kl_mean, kl_max=excluded.kl_max,
                   wall_time=excluded.wall_time, extras=excluded.extras, cell_key=excluded.cell_key,
                   package_version=excluded.package_version, created_at=excluded.created_at""",
            params,
        )
        return int(
            c.execute(
                "SELECT id FROM certifications WHERE run_uid = ? AND eps = ? AND eps_units = ? AND "
                "bound = ? AND episodes = ? AND seed = ?",
                params[:6],
            ).fetchone()[0]
        )

    # -- benchmark cells ------------------------------------------------------------------
    def register_cells(self, grid: str, cells: Sequence[tuple[str, str, dict[str, Any]]]) -> None:
        """Add (key, kind, spec) cells of `grid` that are not there yet (existing ones keep their status)."""
        self._write(
            lambda c: c.executemany(
                "INSERT OR IGNORE INTO cells (key, grid, kind, spec) VALUES (?, ?, ?, ?)",
                [
                    (k, grid, kind, json.dumps(_with_path(spec, self.stored_path), sort_keys=True))
                    for k, kind, spec in cells
                ],
            )
        )

    def cell(self, key: str) -> sqlite3.Row | None:
        return self.conn.execute("SELECT * FROM cells WHERE key = ?", (key,)).fetchone()

    def cells(self, grid: str | None = None) -> list[sqlite3.Row]:
        if grid is None:
            return self.conn.execute("SELECT * FROM cells ORDER BY rowid").fetchall()
        return self.conn.execute("SELECT * FROM cells WHERE grid = ? ORDER BY rowid", (grid,)).fetchall()

    def cells_by_key(self, keys: Sequence[str]) -> dict[str, sqlite3.Row]:
        """The rows of the cells with these keys, whichever grid registered each (grids share a
        cell through its content key)."""
        keys = list(keys)
        out: dict[str, sqlite3.Row] = {}
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            q = ",".join("?" * len(chunk))
            out.update((r["key"], r) for r in self.conn.execute(f"SELECT * FROM cells WHERE key IN ({q})", chunk))
        return out

    def start_cell(self, key: str) -> None:
        self._write(
            lambda c: c.execute(
                "UPDATE cells SET status = 'running', attempts = attempts + 1, started_at = ?, error = NULL "
                "WHERE key = ?",
                (time.time(), key),
            )
        )

    def fail_cell(self, key: str, error: str) -> None:
        self._write(
            lambda c: c.execute(
                "UPDATE cells SET status = 'failed', error = ?, finished_at = ? WHERE key = ?",
                (error, time.time(), key),
            )
        )

    def note_cell(self, key: str, **fields: Any) -> None:
        """Merge `fields` into a cell's ``result`` JSON (e.g. the provenance of a finished cell)."""

        def write(c: sqlite3.Connection) -> None:
            row = c.execute("SELECT result FROM cells WHERE key = ?", (key,)).fetchone()
            if row is None:
                return
            result = {**json.loads(row["result"] or "{}"), **fields}
            c.execute("UPDATE cells SET result = ? WHERE key = ?", (json.dumps(result, sort_keys=True), key))

        self._write(write)

    def finish_cell(
        self,
        key: str,
        run_uid: str | None = None,
        result: dict[str, Any] | None = None,
        evaluations: Sequence[dict[str, Any]] = (),
        certifications: Sequence[dict[str, Any]] = (),
    ) -> list[int]:
        """Mark a cell done and, in the same transaction, replace its evaluations by `evaluations`
        (keyword arguments of `add_evaluation`) and its certifications by `certifications`
        (keyword arguments of `add_certification`), so a retried cell never leaves duplicate rows.
        Returns the evaluation ids, then the certification ids."""

        def write(c: sqlite3.Connection) -> list[int]:
            c.execute("DELETE FROM certifications WHERE cell_key = ?", (key,))
            c.execute(
                "DELETE FROM episodes WHERE evaluation_id IN (SELECT id FROM evaluations WHERE cell_key = ?)", (key,)
            )
            c.execute("DELETE FROM evaluations WHERE cell_key = ?", (key,))
            ids = [
                self._insert_evaluation(
                    c,
                    e["run_uid"],
                    e["episodes"],
                    e["seed"],
                    e.get("deterministic", True),
                    e.get("attack", "none"),
                    e.get("attack_params"),
                    e.get("eps", 0.0),
                    key,
                    e.get("eps_units", "policy"),
                    e.get("norm", "linf"),
                )
                for e in evaluations
            ]
            ids += [self._upsert_certification(c, {**r, "cell_key": key}) for r in certifications]
            c.execute(
                "UPDATE cells SET status = 'done', run_uid = ?, result = ?, finished_at = ?, error = NULL "
                "WHERE key = ?",
                (run_uid, json.dumps(_with_path(result or {}, self.stored_path), sort_keys=True), time.time(), key),
            )
            return ids

        return self._write(write)

    # -- reads --------------------------------------------------------------------------
    def runs(self) -> list[sqlite3.Row]:
        return self.conn.execute("SELECT * FROM runs ORDER BY created_at").fetchall()

    def evaluations(self, run_uid: str | None = None) -> list[sqlite3.Row]:
        if run_uid is None:
            return self.conn.execute("SELECT * FROM evaluations ORDER BY id").fetchall()
        return self.conn.execute("SELECT * FROM evaluations WHERE run_uid = ? ORDER BY id", (run_uid,)).fetchall()

    def certifications(self, run_uid: str | None = None) -> list[sqlite3.Row]:
        """Certification rows (of one run, or all), oldest first."""
        if run_uid is None:
            return self.conn.execute("SELECT * FROM certifications ORDER BY id").fetchall()
        return self.conn.execute("SELECT * FROM certifications WHERE run_uid = ? ORDER BY id", (run_uid,)).fetchall()

    def _finished_rows(
        self, run_uid: str, attack: str, eps: float, eps_units: str, seed: int, episodes: int
    ) -> list[sqlite3.Row]:
        """(id, attack_params) of the deterministic evaluations of finished grid cells with these
        settings, newest first."""
        return self.conn.execute(
            "SELECT e.id, e.attack_params FROM evaluations e JOIN cells c ON c.key = e.cell_key "
            "WHERE c.status = 'done' AND e.run_uid = ? AND e.attack = ? AND e.eps = ? AND e.eps_units = ? "
            "AND e.seed = ? AND e.episodes = ? AND e.deterministic = 1 ORDER BY e.id DESC",
            (run_uid, attack, float(eps), eps_units, int(seed), int(episodes)),
        ).fetchall()

    def finished_evaluation(
        self,
        run_uid: str,
        attack: str,
        attack_params: dict[str, Any],
        eps: float,
        eps_units: str,
        seed: int,
        episodes: int,
    ) -> int | None:
        """The id of the newest evaluation of a finished grid cell with exactly these settings
        (deterministic actions), or None."""
        wanted = json.dumps(attack_params or {}, sort_keys=True)
        rows = self._finished_rows(run_uid, attack, eps, eps_units, seed, episodes)
        return next((int(r["id"]) for r in rows if r["attack_params"] == wanted), None)

    def finished_adaptation(
        self,
        run_uid: str,
        attack: str,
        attack_params: dict[str, Any],
        eps: float,
        eps_units: str,
        seed: int,
        episodes: int,
        rounds: int,
    ) -> tuple[int, dict[str, Any]] | None:
        """`finished_evaluation` for a test-time adaptation (a policy set's EXP3 rounds): (id, its
        stored params) of the newest row whose params are `attack_params` plus an ``adaptation``
        record of `rounds` rounds, or None."""
        for row in self._finished_rows(run_uid, attack, eps, eps_units, seed, episodes):
            stored = json.loads(row["attack_params"] or "{}")
            params = {k: v for k, v in stored.items() if k != "adaptation"}
            record = stored.get("adaptation")
            if record is not None and record.get("rounds") == rounds and params == (attack_params or {}):
                return int(row["id"]), stored
        return None

    def episodes(self, evaluation_id: int) -> list[sqlite3.Row]:
        return self.conn.execute(
            "SELECT * FROM episodes WHERE evaluation_id = ? ORDER BY idx", (evaluation_id,)
        ).fetchall()
