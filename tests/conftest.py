"""Shared fixtures: every test runs in its own directory with its own results database."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def _register_example_planned() -> None:
    """Every baseline is built, so no real method is planned any more: the tests of the planned-method
    path (specs may name it, tables list it as missing, training refuses it) use this stand-in."""
    from acoe.algorithms.registry import planned

    planned("example-planned", "Example planned")


_register_example_planned()


def _one_thread() -> None:
    """Tests run torch as the CLI does, on `DEFAULT_THREADS` (1): with torch's default of a thread
    per core, one 50k-step CartPole PPO test took 414 s beside one other job on 2 cores."""
    from acoe.core.threads import use_threads

    use_threads()


_one_thread()


@pytest.fixture(autouse=True)
def _isolated(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("ACOE_DB", str(tmp_path / "acoe.db"))
    yield


@pytest.fixture
def cli(capsys, monkeypatch):
    """Run the `acoe` command in-process: returns (exit code, stdout, stderr)."""
    from acoe.cli import main

    def run(*args: str):
        monkeypatch.setattr(sys, "argv", ["acoe", *map(str, args)])
        code = 0
        try:
            main()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture(scope="session")
def cartpole_run(tmp_path_factory):
    """A briefly trained PPO CartPole run directory (shared, read-only for tests)."""
    from acoe.runs.config import resolve_config
    from acoe.runs.training import train

    out = tmp_path_factory.mktemp("shared") / "cartpole-ppo"
    cfg = resolve_config("CartPole-v1", "ppo", extra={"steps": 2048, "seed": 0})
    train(cfg, out, progress=False)
    return Path(out)


_HOLD_LOCK = (
    "import sys, time; from acoe.core.locks import FileLock; FileLock(sys.argv[1]).acquire(); "
    "print('held', flush=True); time.sleep(120)"
)


@pytest.fixture
def hold_lock():
    """Start a separate process holding the lock on a path (`proc = hold_lock(path)`; kill it
    to let go); any still running are killed at teardown."""
    import subprocess
    import sys

    procs = []

    def start(path):
        proc = subprocess.Popen([sys.executable, "-c", _HOLD_LOCK, str(path)], stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stdout.readline().strip() == "held"
        return proc

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()


@pytest.fixture
def interrupted_then_resumed():
    """`run = interrupted_then_resumed(cfg, path)`: train `cfg` into `path`, kill it at its first
    checkpoint at or past half its steps (KeyboardInterrupt, as Ctrl-C), resume it, and return the
    resumed `TrainResult` (checks that the kill was reported as an interruption)."""
    from acoe.core.errors import AcoeError
    from acoe.runs.training import resume, train

    def run(cfg, path):
        half = cfg.steps // 2

        def stop(r):
            if r.meta["steps_done"] >= half and r.meta["status"] == "running":
                raise KeyboardInterrupt

        with pytest.raises(AcoeError, match="interrupted"):
            train(cfg, path, progress=False, on_checkpoint=stop)
        return resume(path, progress=False)

    return run
