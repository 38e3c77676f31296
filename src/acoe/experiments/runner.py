"""Run a grid's cells on a local process pool (default) or on Ray, resumably.

Cells are registered in the results database first; a rerun skips the ``done`` ones and runs
the rest again (failed, pending, or left ``running`` by a killed grid). A cell starts as soon
as the cells it needs are done (an evaluation its training run, a learned attack its
adversary); training cells go first, the longest first. Workers write to the database
themselves (SQLite WAL, immediate transactions); on Ray the database path and the run
directories must be on storage every node sees.

Progress: each worker writes its cell's progress (training steps, or evaluation episodes of the
cell's whole suite) to a small file under ``OUT/GRID/.progress/`` (`acoe.core.progress`), replaced
atomically about once a second; the grid polls those files and shows, live on a terminal or as
one plain line every 30 s otherwise, the cells done, each running cell's units done of total
and rate, and the grid's ETA (`grid_eta`).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from ..core.errors import AcoeError
from ..core.progress import FileReporter, Progress, Throttle, fmt_duration, fmt_rate, is_terminal, read_progress
from ..core.threads import DEFAULT_THREADS, check_threads
from .cells import build_cells, describe, execute, registered, slug
from .cost import (
    ADVERSARY_STEP_COST,
    curve_units,
    eval_units,
    evaluations,
    grid_cost,
    measured_lengths,
    train_cost,
)
from .spec import GridSpec

PHASES = ("train", "adversary", "eval", "certify", "curve")
REPORT_EVERY = 1.0  # seconds between a worker's progress-file updates


@dataclass
class GridOutcome:
    cells: int
    skipped: int
    done: int
    failed: list[tuple[str, str]] = field(default_factory=list)  # (description, error)
    busy: int = 0  # training cells another process was running, with the cells that need them
    wall: float = 0.0


# -- progress ---------------------------------------------------------------------------------
def _suite_episodes(cell: dict) -> int | None:
    """Episodes an evaluation cell plays in all (its `worst` members included), None if unknown."""
    played = evaluations(cell)
    return None if played is None else len(played) * int(cell["episodes"])


@contextmanager
def _reporting(cell: dict, path: Path) -> Iterator[None]:
    """While a cell runs in this process, keep its progress file `path` current: a training cell's
    steps (`counting_steps`), an evaluation cell's episodes (`counting_episodes`)."""
    if cell["kind"] == "train" and not cell.get("wrap"):
        from ..runs.training import counting_steps

        reporter = FileReporter(path, int(cell["steps"]), "steps", every=REPORT_EVERY)
        started = False

        def steps(done: int) -> None:
            nonlocal started
            if not started:  # the first call is the run's own start (0, or where it resumes)
                reporter.start(done)
                started = True
            else:
                reporter.update(done)

        try:
            with counting_steps(steps):
                yield
        finally:
            reporter.remove()
    elif cell["kind"] in ("eval", "certify", "curve"):
        from ..envs.episodes import counting_episodes

        total = (
            _suite_episodes(cell)
            if cell["kind"] == "eval"
            else int(cell["episodes"]) * int(cell["points"])
            if cell["kind"] == "curve"
            else int(cell["episodes"])
        )
        reporter = FileReporter(path, total, "episodes", every=REPORT_EVERY)
        try:
            with counting_episodes(reporter.add):
                yield
        finally:
            reporter.remove()
    else:  # learned adversaries: the grid shows their time so far
        yield


def _execute(cell: dict, db_path: str, threads: int | None, progress_dir: str | None) -> dict:
    """`cells.execute` in a worker, reporting progress to ``progress_dir/KEY.json`` when given."""
    if progress_dir is None:
        return execute(cell, db_path, threads)
    with _reporting(cell, Path(progress_dir) / f"{cell['key']}.json"):
        return execute(cell, db_path, threads)


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def grid_eta(
    running: list[tuple[dict, float, Progress | None]],
    pending: list[dict],
    finished: list[tuple[dict, float, float | None]],
    slots: int,
) -> tuple[float | None, int, str]:
    """(seconds left, cells without an estimate, what the estimate is based on).

    `running`: (cell, seconds since it started, its progress or None); `finished`: (cell, wall
    seconds, its last steps/s or None) of the cells done in this grid run. A cell's time left:
    a running cell's units left over its own rate; a training cell otherwise its steps over the
    mean steps/s of this algorithm's cells on its env, or, where it has none yet, over the
    cost-weighted rate of the env's other training cells (each rate × its method's registered
    cost, over this method's cost: the registry's cost table); an evaluation cell nothing has
    timed yet (a curve cell: `curve_units`) its `eval_units` over that env's cost-weighted rate, scaled by how long the
    finished evaluations took against the same prior; a learned adversary nothing has timed yet
    its steps × `ADVERSARY_STEP_COST` over that rate; another cell the mean wall time of its
    kind (finished cells, and running ones' projections) less its time so far (none once it has
    run longer than that). The ETA is the largest of: the longest running cell's time left, the
    total time left over the `slots` workers, and each training cell's time left plus that of
    the cells that need it over the workers (they cannot start before it ends).
    """
    rates: dict[tuple[str, str], list[float]] = {}
    weighted: dict[str, list[float]] = {}  # env -> rate × cost: PPO/DQN-equivalent steps/s
    walls: dict[str, list[float]] = {}
    n_rates = 0

    def add_rate(cell: dict, rate: float) -> None:
        rates.setdefault((cell["env"], cell["algo"]), []).append(rate)
        weighted.setdefault(cell["env"], []).append(rate * train_cost(cell))

    for cell, wall, rate in finished:
        if cell["kind"] == "train":
            rate = rate if rate else (cell["steps"] / wall if wall > 0 else None)
            if rate:
                add_rate(cell, rate)
        else:
            walls.setdefault(cell["kind"], []).append(wall)
    for cell, elapsed, prog in running:
        if prog is not None and prog.rate:
            n_rates += 1
            if cell["kind"] == "train":
                add_rate(cell, prog.rate)
            elif prog.remaining_s is not None:
                walls.setdefault(cell["kind"], []).append(elapsed + prog.remaining_s)
    every_weighted = [r for rs in weighted.values() for r in rs]

    def reference(env: str) -> float | None:
        return _mean(weighted.get(env, [])) or _mean(every_weighted)

    every = [c for c, _, _ in finished] + [c for c, _, _ in running] + list(pending)
    elsewhere = frozenset(
        (c.get("train"), spec, e)
        for c in every
        if c["kind"] == "eval" and not c["attack"].startswith("worst")
        for spec, e in (evaluations(c) or [])
    )

    def eval_prior(cell: dict) -> float | None:
        units = curve_units(cell) if cell["kind"] == "curve" else eval_units(cell, elsewhere)
        ref = reference(cell["env"])
        return None if units is None or ref is None else units / ref

    scales = [
        wall / prior
        for cell, wall, _ in finished
        if cell["kind"] == "eval" and wall > 0 and (prior := eval_prior(cell))
    ]
    scale = _mean(scales) or 1.0

    def needed(cell: dict, elapsed: float, prog: Progress | None) -> float | None:
        if prog is not None and prog.remaining_s is not None:
            return prog.remaining_s
        if cell["kind"] == "train":
            rate = _mean(rates.get((cell["env"], cell["algo"]), []))
            if rate is None and (ref := reference(cell["env"])) is not None:
                rate = ref / train_cost(cell)
            done = prog.done if prog is not None else 0
            return None if rate is None else max(cell["steps"] - done, 0) / rate
        if cell["kind"] in ("eval", "curve") and (prior := eval_prior(cell)) is not None:
            return max(prior * scale - elapsed, 0.0)
        untimed = cell["kind"] == "adversary" and cell.get("steps") and "env" in cell and not walls.get("adversary")
        if untimed and (ref := reference(cell["env"])):
            # none timed yet: its victim steps at the adversary's cost, over the env's training rate
            cost = ADVERSARY_STEP_COST.get(cell.get("adversary_kind", ""), 1.0)
            return max(int(cell["steps"]) * cost / ref - elapsed, 0.0)
        wall = _mean(walls.get(cell["kind"], []))
        return None if wall is None or wall <= elapsed else wall - elapsed  # overdue: no estimate

    left = {c["key"]: needed(c, e, p) for c, e, p in running}
    longest = max((v for v in left.values() if v is not None), default=0.0)
    left.update({c["key"]: needed(c, 0.0, None) for c in pending})
    cells = [c for c, _, _ in running] + list(pending)
    known = [v for v in left.values() if v is not None]
    unknown = len(left) - len(known)
    basis = f"from {_whose(n_rates, 'running', 'rate')} and {_whose(len(finished), 'finished', 'wall time')}"
    if not known:
        return None, unknown, basis
    slots = max(slots, 1)
    eta = max(longest, sum(known) / slots)
    for c in cells:
        if c["kind"] == "train" and left[c["key"]] is not None:
            after = sum(left[d["key"]] or 0.0 for d in cells if d.get("train") == c["key"])
            eta = max(eta, cast(float, left[c["key"]]) + after / slots)  # not None (checked above)
    return eta, unknown, basis


def _whose(n: int, which: str, what: str) -> str:
    """``1 running cell's rate``, ``2 running cells' rates``."""
    return f"1 {which} cell's {what}" if n == 1 else f"{n} {which} cells' {what}s"


def _short(cell: dict) -> str:
    if cell["kind"] == "train":
        return f"train {cell['env']} {cell['method']} s{cell['seed']}"
    what = (
        cell["attack"]
        if cell["kind"] == "eval"
        else f"{cell['bound']} certification"
        if cell["kind"] == "certify"
        else "clean curve"
        if cell["kind"] == "curve"
        else cell["adversary_kind"] + " adversary"
    )
    return f"{cell['kind']} {cell['env']} {cell['method']} s{cell.get('run_seed')} {what}"


@dataclass
class _Running:
    cell: dict
    started: float
    progress: Progress | None = None


class GridProgress:
    """What a running grid shows: cells done of those to run, each running cell's progress (read
    from its worker's progress file) and the ETA (`grid_eta`) — live when `terminal`, else one
    plain line through `write` every `every` seconds (`progress.PLAIN_EVERY`). Thread-safe: a
    ticker thread refreshes it."""

    def __init__(
        self,
        name: str,
        total: int,
        slots: int,
        progress_dir: str | Path | None,
        terminal: bool,
        write: Callable[[str], None],
        every: float | None = None,
        clock: Callable[[], float] = time.time,
    ):
        self.name, self.total, self.slots, self.terminal, self.write = name, total, slots, terminal, write
        self.dir = Path(progress_dir) if progress_dir is not None else None
        self.clock, self.t0 = clock, clock()
        self.throttle = Throttle(every, clock)
        self.lock = threading.RLock()
        self.running: dict[str, _Running] = {}
        self.finished: list[tuple[dict, float, float | None]] = []
        self.pending: list[dict] = []
        self.done = self.failed = 0
        self.live = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- bookkeeping (the grid's loop) ------------------------------------------------------
    def start(self, cell: dict) -> None:
        with self.lock:
            self.running[cell["key"]] = _Running(cell, self.clock())

    def finish(self, cell: dict, result: dict) -> None:
        with self.lock:
            r = self.running.pop(cell["key"], None)
            if result.get("status") == "done":
                self.done += 1
                if not result.get("elsewhere"):
                    rate = r.progress.rate if r is not None and r.progress is not None else None
                    self.finished.append((cell, float(result.get("wall", 0.0)), rate))
            elif result.get("status") != "busy":
                self.failed += 1
            if self.dir is not None:
                (self.dir / f"{cell['key']}.json").unlink(missing_ok=True)

    def poll(self) -> None:
        """Read every running cell's progress file (keeping the last good reading)."""
        if self.dir is None:
            return
        with self.lock:
            for key, r in self.running.items():
                r.progress = read_progress(self.dir / f"{key}.json") or r.progress

    # -- what is shown ----------------------------------------------------------------------
    def eta(self) -> tuple[float | None, int, str]:
        now = self.clock()
        with self.lock:
            running = [(r.cell, now - r.started, r.progress) for r in self.running.values()]
            return grid_eta(running, list(self.pending), list(self.finished), self.slots)

    def _eta_parts(self) -> tuple[str, str]:
        """(``ETA ≥ 5m 10s``, what it is based on), or ("finishing", "") when nothing is left."""
        if not self.running and not self.pending:
            return "finishing", ""
        eta, unknown, based = self.eta()
        more = f"; {unknown} cell{'s' if unknown != 1 else ''} not yet estimable" if unknown else ""
        if eta is None:
            return "ETA unknown until a cell reports", ""
        return f"ETA {'≥ ' if unknown else ''}{fmt_duration(eta)}", based + more

    def _eta_text(self) -> str:
        eta, based = self._eta_parts()
        return f"{eta} ({based})" if based else eta

    def _cell_text(self, r: _Running, now: float) -> str:
        p = r.progress
        if p is None or p.total is None:
            return f"{_short(r.cell)}: {fmt_duration(now - r.started)} so far"
        out = f"{_short(r.cell)}: {p.done:,}/{p.total:,} {p.unit} ({100 * p.done / max(p.total, 1):.0f}%"
        return out + (f", {fmt_rate(p.rate)} {p.unit}/s)" if p.rate else ")")

    def _head(self, now: float) -> str:
        failed = f", {self.failed} failed" if self.failed else ""
        return (
            f"bench {self.name}, {fmt_duration(now - self.t0)}: {self.done} of {self.total} cells done{failed}, "
            f"{len(self.running)} running, {len(self.pending)} waiting"
        )

    def line(self) -> str:
        """The plain line: cells finished, each running cell's progress, the ETA."""
        now = self.clock()
        with self.lock:
            cells = "; ".join(self._cell_text(r, now) for r in self.running.values())
            return f"{self._head(now)}{': ' + cells if cells else ''} — {self._eta_text()}"

    def renderable(self):
        from rich.console import Group
        from rich.text import Text

        now = self.clock()
        with self.lock:
            eta, based = self._eta_parts()
            lines = [Text(f"{self._head(now)} — {eta}")]
            lines += [Text("  " + self._cell_text(r, now)) for r in self.running.values()]
            if based:
                lines.append(Text(f"  (ETA {based})", style="dim"))
        return Group(*lines)

    def tick(self) -> None:
        """Poll the progress files; refresh the live view, or write a plain line when one is due."""
        with self.lock:
            self.poll()
            if self.live is not None:
                self.live.update(self.renderable(), refresh=True)
            elif self.throttle.due():
                self.write(self.line())

    def print(self, line: str) -> None:
        """A log line (a cell done or failed), above the live view where there is one."""
        with self.lock:
            if self.live is not None:
                self.live.console.print(line, markup=False, highlight=False)
            else:
                self.write(line)

    def __enter__(self):
        if self.terminal:
            from rich.console import Console
            from rich.live import Live

            self.live = Live(self.renderable(), console=Console(stderr=True), auto_refresh=False, transient=True)
            self.live.start()
        self._thread = threading.Thread(target=self._run, name="acoe-grid-progress", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(1.0):
            try:
                self.tick()
            except Exception:  # progress must never stop the grid
                pass

    def __exit__(self, *exc) -> None:
        """Stop the thread and the live view (again: a no-op)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with self.lock:
            if self.live is not None:
                self.live.stop()
                self.live = None


def _exit_with_parent(parent: int, every: float = 1.0) -> None:
    """A pool worker's initializer: end this worker once the grid process that spawned it is
    gone (killed by a signal, which runs no clean-up), instead of training on, orphaned, into
    a run directory the next grid will take over. A killed cell resumes from its checkpoint."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every)
        os._exit(143)  # what SIGTERM's default action reports

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class LocalPool:
    """`workers` processes (spawned; torch threads `threads` each, default `DEFAULT_THREADS`);
    1 worker runs in-process, with the same default. A worker ends within a second of the grid
    process that spawned it (`_exit_with_parent`)."""

    def __init__(self, workers: int, threads: int | None = None):
        if workers < 1:
            raise AcoeError(f"--workers must be at least 1, got {workers}")
        self.workers, self.threads = workers, check_threads(threads)
        self.executor = None
        self.progress_dir: str | None = None
        self._inline: list[dict] = []

    def __enter__(self):
        if self.workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.executor = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context("spawn"),
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
            )
        return self

    def __exit__(self, *exc):
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)

    def submit(self, cell: dict, db_path: str):
        if self.executor is None:
            self._inline.append(cell)
            return cell["key"]
        return self.executor.submit(_execute, cell, db_path, self.threads or DEFAULT_THREADS, self.progress_dir)

    def wait_any(self, handles: list, db_path: str) -> tuple[Any, dict]:
        if self.executor is None:
            cell = self._inline.pop(0)
            return cell["key"], _execute(cell, db_path, self.threads or DEFAULT_THREADS, self.progress_dir)
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        handle = next(iter(done))
        return handle, handle.result()


class RayPool:
    """The same cells as Ray tasks: a local Ray (`address` None) or a cluster at `address`; each
    task takes one CPU and `threads` torch threads (default `DEFAULT_THREADS`)."""

    def __init__(self, address: str | None, workers: int, threads: int | None = None):
        try:
            import ray
        except ImportError:
            raise AcoeError("Ray is not installed: pip install 'acoe[ray]'") from None
        self.ray = ray
        self.address, self.workers, self.threads = address, workers, check_threads(threads)
        self.progress_dir: str | None = None

    def __enter__(self):
        ray = self.ray
        try:
            if self.address:
                ray.init(address=self.address, ignore_reinit_error=True, log_to_driver=False)
            else:
                # Ray nices its workers to 15; a local grid's cells are the work, not background
                os.environ.setdefault("RAY_worker_niceness", "0")
                ray.init(num_cpus=self.workers, ignore_reinit_error=True, log_to_driver=False, include_dashboard=False)
        except Exception as exc:  # connection errors come in many types
            raise AcoeError(f"cannot reach the Ray cluster at {self.address or 'local'}: {exc}") from None
        self.remote = self.ray.remote(num_cpus=1)(_execute)
        return self

    def __exit__(self, *exc):
        self.ray.shutdown()

    def submit(self, cell: dict, db_path: str):
        return self.remote.remote(cell, db_path, self.threads or DEFAULT_THREADS, self.progress_dir)

    def wait_any(self, handles: list, db_path: str) -> tuple[Any, dict]:
        ready, _ = self.ray.wait(handles, num_returns=1)
        return ready[0], self.ray.get(ready[0])


def _priority(cell: dict) -> tuple:
    """The order ready cells start in: evaluations and certifications first (seconds each: a
    finished run's rows fill in before the next long cell starts, so a grid stopped part-way has
    a table of what it trained), then training — stage by stage (the spec's `stages` of envs),
    and within a stage the spec's `priority` rows first, seed by seed
    (seed 0 of each on every env, in the spec's env and priority order, then seed 1, ...), then
    the others — longest first (the steps still to go, a killed
    run's rest included, weighted by its method's cost for the cell's settings,
    `MethodSpec.cost_for`), then adversaries."""
    if cell["kind"] in ("eval", "certify", "curve"):  # a `worst` cell last: it reuses its members' episodes
        return (0, PHASES.index(cell["kind"]), int(cell["kind"] == "eval" and cell["attack"].startswith("worst")))
    if cell["kind"] == "train":
        from ..algorithms import methods
        from .cells import steps_to_go, train_config

        spec = methods().get(cell["algo"])
        # the env's stage, then the spec's priority rows, seed by seed (`order`: seed, env, rank),
        # then the rest
        first = (cell.get("stage", 0), 0, *cell["order"]) if cell.get("order") else (cell.get("stage", 0), 1, 0, 0, 0)
        if spec is None or "env" not in cell or not cell["steps"]:
            return (1, *first, -cell["steps"] * (spec.cost_for() if spec is not None else 1.0))
        return (1, *first, -steps_to_go(cell) * spec.cost_for(train_config(cell).hp))
    return (2, PHASES.index(cell["kind"]), 0)


def _needs(cell: dict) -> tuple:
    """The keys of the cells `cell` depends on (its training run, its adversary, the run a wrap
    wraps; None where none)."""
    return cell.get("train"), cell.get("adversary"), cell.get("wrap")


def _provenance_mismatch(db, cells: list[dict], threads: int) -> str:
    """A sentence naming how the grid's finished cells were computed differently from the cells
    this run will compute (torch threads, CPU, BLAS: each changes float sums, so the grid's
    numbers would no longer be one machine's); '' when they agree or nothing was recorded."""
    from ..core.threads import NUMERIC_PROVENANCE, match_hint, provenance

    here = {**provenance(), "torch_threads": threads}
    seen: dict[str, dict[Any, int]] = {}
    for row in registered(db, cells).values():
        if row["status"] != "done" or not row["result"]:
            continue
        earlier = json.loads(row["result"]).get("provenance") or {}
        for key in NUMERIC_PROVENANCE:
            if key in earlier and earlier[key] != here[key]:
                seen.setdefault(key, {}).setdefault(earlier[key], 0)
                seen[key][earlier[key]] += 1
    if not seen:
        return ""
    parts = [
        f"{n} finished cell(s) ran with {key} {value}" for key, values in seen.items() for value, n in values.items()
    ]
    now = ", ".join(f"{key} {here[key]}" for key in seen)
    return (
        f"{'; '.join(parts)}, this run uses {now}: its new cells' numbers are not bit for bit what the "
        f"finished cells' setting gives ({match_hint(seen)})"
    )


def run_grid(
    spec: GridSpec,
    db_path: str | Path,
    out_root: str | Path = "runs/bench",
    workers: int = 1,
    ray: bool = False,
    ray_address: str | None = None,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    only: Callable[[dict], bool] | None = None,
    threads: int | None = None,
) -> GridOutcome:
    """Run every cell of `spec` not yet done (of those `only` keeps; see `cells.selection`), each
    as soon as the cells it needs are done (an evaluation needs its training run, a learned
    attack its adversary). With `progress`, show each running cell's progress and the ETA: live
    when stderr is a terminal, else a line through `log` every `progress.PLAIN_EVERY` seconds.
    `threads`: torch threads per worker (default: see `LocalPool`, `RayPool`)."""
    from ..runs.store import ResultsDB

    check_threads(threads)
    db_path = str(Path(db_path).resolve())
    log = log or (lambda line: print(line, file=sys.stderr))
    cells = build_cells(spec, Path(out_root).resolve())
    with ResultsDB(db_path) as db:
        db.register_cells(spec.name, [(c["key"], c["kind"], c) for c in cells])
        status = {k: r["status"] for k, r in registered(db, cells).items()}
        mismatch = _provenance_mismatch(db, cells, threads or DEFAULT_THREADS)
    if mismatch:
        log(f"warning: grid {spec.name}: {mismatch}")
    if only is not None:
        cells = [c for c in cells if only(c)]
    todo = sorted((c for c in cells if status.get(c["key"]) != "done"), key=_priority)
    outcome = GridOutcome(cells=len(cells), skipped=len(cells) - len(todo), done=0)
    if not todo:
        log(f"grid {spec.name}: all {len(cells)} cells are done")
        return outcome
    where = f"Ray ({ray_address or 'local'})" if ray or ray_address else f"{workers} local worker(s)"
    log(f"grid {spec.name}: {len(todo)} of {len(cells)} cells to run ({outcome.skipped} already done) on {where}")
    pool = RayPool(ray_address, workers, threads) if ray or ray_address else LocalPool(workers, threads)
    slots = 1 if isinstance(pool, LocalPool) and workers == 1 else max(workers, 1)
    shown = None
    if progress:
        progress_dir = Path(out_root).resolve() / slug(spec.name) / ".progress"
        progress_dir.mkdir(parents=True, exist_ok=True)
        pool.progress_dir = str(progress_dir)
        shown = GridProgress(spec.name, len(todo), slots, progress_dir, is_terminal(), log)

    def report(line: str) -> None:
        if shown is not None:
            shown.print(line)
        else:
            log(line)

    done_keys = {k for k, v in status.items() if v == "done"}
    failed_keys: set[str] = set()
    busy_keys: set[str] = set()  # being trained by another process: its dependents wait for a rerun
    pending = list(todo)
    if shown is not None:
        shown.pending = pending  # the loop's own list; the progress thread only reads it
        shown.__enter__()
    t0 = time.time()
    try:
        with pool:
            running: dict[Any, dict] = {}
            while pending or running:
                for c in list(pending):  # cells whose dependency another process is training
                    if any(d in busy_keys for d in _needs(c)):
                        pending.remove(c)
                        busy_keys.add(c["key"])
                        outcome.busy += 1
                for c in list(pending):  # cells whose dependency failed cannot run
                    bad = [d for d in _needs(c) if d in failed_keys]
                    if bad:
                        pending.remove(c)
                        what = "adversary" if bad[0] == c.get("adversary") else "training"
                        error = f"skipped: its {what} cell failed"
                        with ResultsDB(db_path) as db:
                            db.fail_cell(c["key"], error)
                        failed_keys.add(c["key"])
                        outcome.failed.append((describe(c), error))
                        if shown is not None:
                            shown.finish(c, {"status": "failed"})
                        report(f"FAILED {describe(c)}: {error}")
                ready = [c for c in pending if all(d is None or d in done_keys for d in _needs(c))]
                while ready and len(running) < slots:
                    c = ready.pop(0)
                    pending.remove(c)
                    if shown is not None:
                        shown.start(c)
                    running[pool.submit(c, db_path)] = c
                if not running:
                    for c in pending:  # cannot happen with build_cells' order; never leave a cell silently
                        error = "blocked: a cell it needs is neither done nor failed"
                        with ResultsDB(db_path) as db:
                            db.fail_cell(c["key"], error)
                        outcome.failed.append((describe(c), error))
                        report(f"FAILED {describe(c)}: {error}")
                    break
                handle, result = pool.wait_any(list(running), db_path)
                cell = running.pop(handle)
                if shown is not None:
                    shown.finish(cell, result)
                took = "done by another process" if result.get("elsewhere") else f"{result['wall']:.0f} s"
                line = f"{'done  ' if result['status'] == 'done' else 'FAILED'} {describe(cell)} ({took})"
                if result["status"] == "done":
                    outcome.done += 1
                    done_keys.add(cell["key"])
                elif result["status"] == "busy":
                    outcome.busy += 1
                    busy_keys.add(cell["key"])
                    line = f"busy   {describe(cell)}: {result['error']}; left to it (rerun the grid later)"
                else:
                    failed_keys.add(cell["key"])
                    outcome.failed.append((describe(cell), result["error"]))
                    line += f": {result['error'].splitlines()[0]}"
                report(line)
            if shown is not None:  # before the pool's shutdown waits for its workers
                shown.__exit__(None, None, None)
    finally:
        if shown is not None:
            shown.__exit__(None, None, None)
            assert pool.progress_dir is not None  # set with the progress display
            _remove_empty(Path(pool.progress_dir))
    outcome.wall = time.time() - t0
    log(
        f"grid {spec.name}: {outcome.done} cells done, {len(outcome.failed)} failed, "
        + (f"{outcome.busy} left to another process, " if outcome.busy else "")
        + f"{outcome.skipped} already done, {outcome.wall:.0f} s"
    )
    return outcome


def _remove_empty(folder: Path) -> None:
    try:
        folder.rmdir()  # only if empty: another grid process may still report there
    except OSError:
        pass


@dataclass
class DryRun:
    """What `dry_run` found: (status, description) per cell, how many are done, and the
    training steps still to go (training and adversary cells not done)."""

    lines: list[tuple[str, str]]
    done: int
    steps_to_go: int
    costs: dict[str, Any] = field(default_factory=dict)  # env -> `cost.EnvCost` of what is left


def dry_run(spec, db_path: str | Path, out_root: str | Path, only=None) -> DryRun:
    """The grid's cells (those `only` keeps) with their status in the database at `db_path`
    (``new`` where it has none; a missing or empty file is not created), without running any.
    A training cell the database says is ``running`` but whose run no process holds (its grid was
    killed) shows ``stopped``: the next run of the grid resumes it from its last checkpoint. Other
    kinds hold no lock, so theirs stay as recorded."""
    from ..core.locks import holder
    from .cells import build_cells, describe, registered, steps_to_go, train_lock_path

    cells = [c for c in build_cells(spec, Path(out_root).resolve()) if only is None or only(c)]
    status: dict[str, str] = {}
    rows: list[Any] = []
    lengths: dict[str, float] = {}
    if Path(db_path).is_file() and Path(db_path).stat().st_size > 0:
        from ..runs.store import ResultsDB

        with ResultsDB(db_path) as db:
            found = registered(db, cells)
            status = {k: r["status"] for k, r in found.items()}
            for c in cells:  # where the database says a run is, whatever --out this dry run got
                if c["key"] in found and "path" in c:
                    c["path"] = db.cell_spec(found[c["key"]]).get("path", c["path"])
            rows = db.cells()
            lengths = measured_lengths(db)
    for c in cells:
        if status.get(c["key"]) == "running" and c["kind"] == "train" and not c.get("existing"):
            if holder(train_lock_path(c)) is None:
                status[c["key"]] = "stopped"
    to_go = sum(steps_to_go(c) for c in cells if c["kind"] in ("train", "adversary") and status.get(c["key"]) != "done")
    return DryRun(
        [(status.get(c["key"], "new"), describe(c)) for c in cells],
        sum(status.get(c["key"]) == "done" for c in cells),
        to_go,
        grid_cost(cells, status, rows, lengths),
    )
