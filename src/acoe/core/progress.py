"""Progress of long work: live on a terminal, one plain line every `PLAIN_EVERY` seconds otherwise.

* `Throttle` — says when the next plain line is due (first `every` seconds after the start).
* `write_progress` / `read_progress` — the channel from a worker process to the one that shows
  progress: a small JSON file, replaced atomically, holding units done of the total and where
  the current stretch of work began (so a reader gets the rate, units per second).
* `FileReporter` — a worker's writer of that file, at most once a second.
* `CountProgress` — one job counted in units (an evaluation suite's episodes): a tqdm bar on a
  terminal, else a plain line every `PLAIN_EVERY` s with the ETA from its own mean rate.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

PLAIN_EVERY = 30.0  # seconds between plain progress lines (output not a terminal)


def is_terminal(stream=None) -> bool:
    stream = stream if stream is not None else sys.stderr
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def fmt_duration(seconds: float) -> str:
    """``35 s``, ``9m 05s``, ``2h 03m``."""
    s = max(int(round(seconds)), 0)
    if s < 60:
        return f"{s} s"
    m, s = divmod(s, 60)
    if m < 60:
        return f"{m}m {s:02d}s"
    h, m = divmod(m, 60)
    return f"{h}h {m:02d}m"


def fmt_rate(rate: float) -> str:
    """Units per second with 3 significant figures below 100: ``410``, ``12.5``, ``0.83``."""
    if rate >= 100:
        return f"{rate:,.0f}"
    return f"{rate:.1f}" if rate >= 10 else f"{rate:.2f}"


class Throttle:
    """`due()` is true at most once every `every` seconds (default `PLAIN_EVERY`) of `clock`, the
    first time `every` seconds after creation (so short work prints nothing)."""

    def __init__(self, every: float | None = None, clock: Callable[[], float] = time.monotonic):
        self.every, self.clock = PLAIN_EVERY if every is None else every, clock
        self.next = clock() + self.every

    def due(self) -> bool:
        now = self.clock()
        if now < self.next:
            return False
        self.next = now + self.every
        return True


@dataclass
class Progress:
    """Units done of `total` (None: unknown) and the rate (units/s since the work last started)."""

    done: int
    total: int | None
    unit: str
    rate: float | None = None

    @property
    def remaining_s(self) -> float | None:
        """Seconds left at the current rate (None without a rate or a total)."""
        if self.total is None or not self.rate:
            return None
        return max(self.total - self.done, 0) / self.rate


def write_progress(
    path: str | Path, done: int, total: int | None, unit: str, since_done: int, since: float, now: float | None = None
) -> None:
    """Replace the progress file `path` (atomically): `done` of `total` `unit`s, the stretch of
    work having begun at wall time `since` with `since_done` units done."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    data = {
        "done": int(done),
        "total": None if total is None else int(total),
        "unit": unit,
        "since_done": int(since_done),
        "since": float(since),
        "t": float(time.time() if now is None else now),
    }
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def read_progress(path: str | Path) -> Progress | None:
    """The progress in file `path`, or None where there is none (yet) or it cannot be read."""
    try:
        data = json.loads(Path(path).read_text())
        done, total = int(data["done"]), data["total"]
        span, gained = float(data["t"]) - float(data["since"]), done - int(data["since_done"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    rate = gained / span if span > 0 and gained > 0 else None
    return Progress(done, None if total is None else int(total), str(data.get("unit", "")), rate)


class FileReporter:
    """A worker's progress file: `update(done)` writes it at most every `every` seconds (and
    always at `total`); `start(done)` marks where the current stretch of work begins."""

    def __init__(
        self, path: str | Path, total: int | None, unit: str, every: float = 1.0, clock: Callable[[], float] = time.time
    ):
        self.path, self.total, self.unit, self.every, self.clock = Path(path), total, unit, every, clock
        self.done = 0
        self.start(0)

    def start(self, done: int) -> None:
        self.since_done, self.since, self.last = int(done), self.clock(), float("-inf")
        self.update(done, force=True)

    def add(self, n: int) -> None:
        self.update(self.done + n)

    def update(self, done: int, force: bool = False) -> None:
        self.done = int(done)
        now = self.clock()
        if force or now - self.last >= self.every or (self.total is not None and self.done >= self.total):
            self.last = now
            try:
                write_progress(self.path, self.done, self.total, self.unit, self.since_done, self.since, now)
            except OSError:  # progress is never worth failing the work for
                pass

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)


class CountProgress:
    """Progress of `total` units of one job, shown live (tqdm) when `terminal`, else as a plain
    line through `write` every `every` seconds. `stage(text)` names what runs now; `add(n)`
    counts n more units (n may be 0: just a chance to print)."""

    def __init__(
        self,
        total: int,
        unit: str,
        label: str,
        terminal: bool | None = None,
        write: Callable[[str], None] | None = None,
        every: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.total, self.unit, self.label, self.clock = int(total), unit, label, clock
        self.done, self.now_doing, self.t0 = 0, "", clock()
        self.terminal = is_terminal() if terminal is None else terminal
        self.write = write or (lambda line: print(line, file=sys.stderr, flush=True))
        self.throttle = Throttle(every, clock)
        self.bar = None
        if self.terminal:
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, unit=unit, desc=label, dynamic_ncols=True, leave=False)

    def stage(self, text: str) -> None:
        self.now_doing = text
        if self.bar is not None:
            self.bar.set_postfix_str(text, refresh=True)

    def add(self, n: int = 0) -> None:
        self.done += n
        if self.bar is not None:
            if n:
                self.bar.update(n)
        elif self.throttle.due():
            self.write(self.line())

    def line(self) -> str:
        """``evaluate: 120/500 episodes (24%), now pgd ε 0.1 (3 of 10), 2.00 episodes/s, ETA 3m 10s (…)``."""
        elapsed = self.clock() - self.t0
        pct = f" ({100 * self.done / self.total:.0f}%)" if self.total else ""
        out = f"{self.label}: {self.done:,}/{self.total:,} {self.unit}{pct}"
        if self.now_doing:
            out += f", now {self.now_doing}"
        if self.done > 0 and elapsed > 0:
            rate = self.done / elapsed
            out += (
                f", {fmt_rate(rate)} {self.unit}/s, ETA {fmt_duration((self.total - self.done) / rate)}"
                f" (at the mean rate of the {fmt_duration(elapsed)} so far)"
            )
        else:
            out += f", {fmt_duration(elapsed)} elapsed"
        return out

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
