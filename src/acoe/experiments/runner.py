"""Run a grid's cells on a local process pool (default) or on Ray, resumably.

Cells are registered in the results database first; a rerun skips the ``done`` ones and runs
the rest again (failed, pending, or left ``running`` by a killed grid). A cell starts as soon
as the cells it needs are done (an evaluation its training run, a learned attack its
adversary); training cells go first, the longest first. Workers write to the database
themselves (SQLite WAL, immediate transactions); on Ray the database path and the run
directories must be on storage every node sees.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import AcoeError
from .cells import build_cells, describe, execute
from .spec import GridSpec

PHASES = ("train", "adversary", "eval")


@dataclass
class GridOutcome:
    cells: int
    skipped: int
    done: int
    failed: list[tuple[str, str]] = field(default_factory=list)  # (description, error)
    busy: int = 0  # training cells another process was running, with the cells that need them
    wall: float = 0.0


def _threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


class LocalPool:
    """`workers` processes (spawned, torch threads split between them); 1 worker runs in-process."""

    def __init__(self, workers: int):
        if workers < 1:
            raise AcoeError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        self.executor = None
        self._inline: list[dict] = []

    def __enter__(self):
        if self.workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self.executor = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"))
        return self

    def __exit__(self, *exc):
        if self.executor is not None:
            self.executor.shutdown(wait=True, cancel_futures=True)

    def submit(self, cell: dict, db_path: str):
        if self.executor is None:
            self._inline.append(cell)
            return cell["key"]
        return self.executor.submit(execute, cell, db_path, _threads_per_worker(self.workers))

    def wait_any(self, handles: list, db_path: str) -> tuple[Any, dict]:
        if self.executor is None:
            cell = self._inline.pop(0)
            return cell["key"], execute(cell, db_path, None)
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        handle = next(iter(done))
        return handle, handle.result()


class RayPool:
    """The same cells as Ray tasks: a local Ray (`address` None) or a cluster at `address`."""

    def __init__(self, address: str | None, workers: int):
        try:
            import ray
        except ImportError:
            raise AcoeError("Ray is not installed: pip install 'acoe[ray]'") from None
        self.ray = ray
        self.address, self.workers = address, workers

    def __enter__(self):
        ray = self.ray
        try:
            if self.address:
                ray.init(address=self.address, ignore_reinit_error=True, log_to_driver=False)
            else:
                # Ray nices its workers to 15; a local grid's cells are the work, not background
                os.environ.setdefault("RAY_worker_niceness", "0")
                ray.init(num_cpus=self.workers, ignore_reinit_error=True, log_to_driver=False,
                         include_dashboard=False)
        except Exception as exc:  # connection errors come in many types
            raise AcoeError(f"cannot reach the Ray cluster at {self.address or 'local'}: {exc}") from None
        self.remote = self.ray.remote(num_cpus=1)(execute)
        return self

    def __exit__(self, *exc):
        self.ray.shutdown()

    def submit(self, cell: dict, db_path: str):
        return self.remote.remote(cell, db_path, 1)

    def wait_any(self, handles: list, db_path: str) -> tuple[Any, dict]:
        ready, _ = self.ray.wait(handles, num_returns=1)
        return ready[0], self.ray.get(ready[0])


def _priority(cell: dict) -> tuple:
    """Training first (longest first, δ-methods counted heavier), then adversaries, then evaluations."""
    if cell["kind"] == "train":
        return (0, -cell["steps"] * (1.0 if cell["algo"] in ("ppo", "dqn") else 1.4))
    return (PHASES.index(cell["kind"]), 0)


def _needs(cell: dict) -> tuple:
    """The keys of the cells `cell` depends on (its training run, its adversary; None where none)."""
    return cell.get("train"), cell.get("adversary")


def run_grid(spec: GridSpec, db_path: str | Path, out_root: str | Path = "runs/bench", workers: int = 1,
             ray: bool = False, ray_address: str | None = None, progress: bool = True,
             log: Callable[[str], None] | None = None,
             only: Callable[[dict], bool] | None = None) -> GridOutcome:
    """Run every cell of `spec` not yet done (of those `only` keeps; see `cells.selection`), each
    as soon as the cells it needs are done (an evaluation needs its training run, a learned
    attack its adversary)."""
    from ..store import ResultsDB

    db_path = str(Path(db_path).resolve())
    log = log or (lambda line: print(line, file=sys.stderr))
    cells = build_cells(spec, Path(out_root).resolve())
    with ResultsDB(db_path) as db:
        db.register_cells(spec.name, [(c["key"], c["kind"], c) for c in cells])
        status = {r["key"]: r["status"] for r in db.cells(spec.name)}
    if only is not None:
        cells = [c for c in cells if only(c)]
    todo = sorted((c for c in cells if status.get(c["key"]) != "done"), key=_priority)
    outcome = GridOutcome(cells=len(cells), skipped=len(cells) - len(todo), done=0)
    if not todo:
        log(f"grid {spec.name}: all {len(cells)} cells are done")
        return outcome
    where = f"Ray ({ray_address or 'local'})" if ray or ray_address else f"{workers} local worker(s)"
    log(f"grid {spec.name}: {len(todo)} of {len(cells)} cells to run ({outcome.skipped} already done) on {where}")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="cell", dynamic_ncols=True, desc=f"bench {spec.name}",
                   mininterval=0.5 if sys.stderr.isatty() else 30.0)

    def report(line: str) -> None:
        if bar is not None:
            bar.write(line, file=sys.stderr)
            bar.update(1)
        else:
            log(line)

    done_keys = {k for k, v in status.items() if v == "done"}
    failed_keys: set[str] = set()
    busy_keys: set[str] = set()  # being trained by another process: its dependents wait for a rerun
    pending = list(todo)
    t0 = time.time()
    pool = RayPool(ray_address, workers) if ray or ray_address else LocalPool(workers)
    slots = 1 if isinstance(pool, LocalPool) and workers == 1 else max(workers, 1)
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
                        error = f"skipped: its {'training' if bad[0] == c.get('train') else 'adversary'} cell failed"
                        with ResultsDB(db_path) as db:
                            db.fail_cell(c["key"], error)
                        failed_keys.add(c["key"])
                        outcome.failed.append((describe(c), error))
                        report(f"FAILED {describe(c)}: {error}")
                ready = [c for c in pending if all(d is None or d in done_keys for d in _needs(c))]
                while ready and len(running) < slots:
                    c = ready.pop(0)
                    pending.remove(c)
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
    finally:
        if bar is not None:
            bar.close()
    outcome.wall = time.time() - t0
    log(f"grid {spec.name}: {outcome.done} cells done, {len(outcome.failed)} failed, "
        + (f"{outcome.busy} left to another process, " if outcome.busy else "")
        + f"{outcome.skipped} already done, {outcome.wall:.0f} s")
    return outcome
