"""Torch threads: every torch command takes --threads (default 1), run.json records what a run's
numbers depend on, and a resume or a grid under another thread count says so."""

import json
import re

import pytest
import torch

from acoe.core.errors import AcoeError, AcoeWarning
from acoe.core.threads import DEFAULT_THREADS, NUMERIC_PROVENANCE, provenance, use_threads
from acoe.runs.config import resolve_config
from acoe.runs.training import resume, train

TORCH_COMMANDS = (("train",), ("evaluate",), ("certify",), ("attack", "train"), ("import",), ("render",), ("bench",))


@pytest.fixture(autouse=True)
def _restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.mark.parametrize("command", TORCH_COMMANDS, ids=" ".join)
def test_every_torch_command_takes_threads(cli, command):
    code, out, _ = cli(*command, "--help")
    assert code == 0 and "--threads" in out


def test_default_is_one_thread_and_zero_is_refused():
    torch.set_num_threads(2)
    assert use_threads() == DEFAULT_THREADS == 1 and torch.get_num_threads() == 1
    assert use_threads(2) == 2 and torch.get_num_threads() == 2
    with pytest.raises(AcoeError, match="^--threads must be at least 1, got 0$"):
        use_threads(0)


def test_train_records_threads_and_provenance(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "256",
        "--set",
        "n_steps=128",
        "--out",
        tmp_path / "run",
        "--no-progress",
        "--threads",
        "2",
    )
    assert code == 0, err
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["provenance"]["torch_threads"] == 2
    assert set(NUMERIC_PROVENANCE) <= set(meta["provenance"])
    assert meta["provenance"]["blas"] not in ("", None) and meta["provenance"]["cpu"]
    code, _, err = cli("train", "--env", "CartPole-v1", "--steps", "256", "--out", tmp_path / "bad", "--threads", "0")
    assert code == 2 and err.strip() == "error: --threads must be at least 1, got 0"
    assert not (tmp_path / "bad").exists()


def _interrupted_run(path, steps: int):
    """A CartPole PPO run under 1 thread, interrupted after its first checkpoint (step 256)."""
    cfg = resolve_config(
        "CartPole-v1",
        "ppo",
        overrides={"checkpoint_every": "256", "n_steps": "128", "n_envs": "2"},
        extra={"steps": steps},
    )

    def stop_after_first(run):
        if run.meta["steps_done"] > 0 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    use_threads(1)
    with pytest.raises(AcoeError, match="interrupted"):
        train(cfg, path, progress=False, on_checkpoint=stop_after_first)


def test_resume_under_other_threads_warns_and_keeps_the_earlier_provenance(tmp_path):
    _interrupted_run(tmp_path / "run", 768)
    use_threads(2)
    with pytest.warns(
        AcoeWarning,
        match=r"resumes at step 256 with torch_threads 1 → 2: .*\(pass --threads to match the thread count\)$",
    ):
        result = resume(tmp_path / "run", progress=False)
    meta = result.run.meta
    assert meta["provenance"]["torch_threads"] == 2
    assert [(p["from_step"], p["torch_threads"]) for p in meta["provenance_earlier"]] == [(256, 1)]


def test_resume_under_the_same_threads_is_silent(tmp_path, recwarn):
    _interrupted_run(tmp_path / "run", 512)
    result = resume(tmp_path / "run", progress=False)
    assert not [w for w in recwarn if issubclass(w.category, AcoeWarning)]
    assert "provenance_earlier" not in result.run.meta


def test_grid_resumed_with_other_threads_warns(tmp_path):
    from acoe.experiments import run_grid
    from acoe.experiments.spec import parse_spec
    from acoe.runs.store import ResultsDB

    spec = parse_spec(
        {
            "version": 1,
            "name": "tiny",
            "mirrors": "a test",
            "envs": ["CartPole-v1"],
            "methods": [{"name": "PPO", "algo": "ppo"}],
            "seeds": 1,
            "steps": 256,
            "set": {"n_steps": 128},
            "evaluation": {"episodes": 2, "seed": 0, "attacks": ["none"]},
        },
        "tiny",
    )
    lines: list[str] = []
    run_grid(spec, tmp_path / "g.db", tmp_path / "bench", threads=1, progress=False, log=lines.append)
    assert not [line for line in lines if line.startswith("warning")]
    with ResultsDB(tmp_path / "g.db") as db:
        results = [json.loads(r["result"]) for r in db.cells("tiny")]
    assert results and all(r["provenance"]["torch_threads"] == 1 for r in results)
    assert all(r["provenance"]["cpu"] == provenance()["cpu"] for r in results)
    lines.clear()
    run_grid(spec, tmp_path / "g.db", tmp_path / "bench", threads=2, progress=False, log=lines.append)
    warned = [line for line in lines if line.startswith("warning")]
    assert len(warned) == 1 and re.search(
        rf"{len(results)} finished cell\(s\) ran with torch_threads 1, "
        r"this run uses torch_threads 2: .*\(pass --threads to match the thread count\)$",
        warned[0],
    )


def test_a_machine_difference_does_not_suggest_threads():
    from acoe.core.threads import match_hint

    assert match_hint(["cpu_capability"]) == "another machine's numbers; --threads cannot match them"
    assert match_hint({"cpu": 1, "cpu_capability": 2}) == "another machine's numbers; --threads cannot match them"
    assert match_hint(["torch_threads"]) == "pass --threads to match the thread count"
    assert match_hint(["cpu", "torch_threads"]) == (
        "pass --threads to match the thread count; the rest is the machine's, which --threads cannot match"
    )
