import json
import shutil

import pytest
import yaml

import acoe
from acoe.errors import AcoeError
from acoe.rundir import RunDir, atomic_write_text


def _copy(src, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def _latest(run):
    return sorted((run / "checkpoints").iterdir())[-1]


def test_run_directory_holds_everything(cartpole_run):
    meta = json.loads((cartpole_run / "run.json").read_text())
    assert meta["env"] == "CartPole-v1" and meta["algo"] == "ppo" and meta["seed"] == 0
    assert meta["status"] == "finished" and meta["steps_done"] >= 2048
    assert meta["package_version"] == acoe.__version__ and meta["git_revision"]
    cfg = yaml.safe_load((cartpole_run / "config.yaml").read_text())
    assert cfg["env"] == "CartPole-v1" and cfg["learning_rate"] == 1e-3 and cfg["preset"] == "ppo-classic"
    assert (cartpole_run / "curve.csv").read_text().startswith("step,episode,return,length,wall_time")
    ckpt = _latest(cartpole_run)
    assert {"model.zip", "manifest.json"} <= {p.name for p in ckpt.iterdir()}
    assert any((cartpole_run / "tb").rglob("events.out.tfevents*"))


def test_load_returns_an_agent_that_acts(cartpole_run):
    agent = acoe.load(cartpole_run)
    venv = agent.make_env(n_envs=3, seed=1)
    actions = agent.act(venv.reset())
    assert actions.shape == (3,) and set(actions) <= {0, 1}


@pytest.mark.parametrize("damage, message", [
    (lambda run: (run / "run.json").unlink(), "not an acoe run directory"),
    (lambda run: (run / "run.json").write_text("{trunc"), "run.json is corrupt"),
    (lambda run: (run / "config.yaml").unlink(), "incomplete (no config.yaml)"),
    (lambda run: shutil.rmtree(run / "checkpoints"), "has no checkpoint yet"),
    (lambda run: (_latest(run) / "manifest.json").unlink(), "incomplete (no manifest.json)"),
    (lambda run: (_latest(run) / "model.zip").write_bytes((_latest(run) / "model.zip").read_bytes()[:500]),
     "model.zip does not match its checksum"),
    (lambda run: (run / "config.yaml").write_text(
        (run / "config.yaml").read_text().replace("env: CartPole-v1", "env: Acrobot-v1")),
     "config.yaml is for env 'Acrobot-v1' but run.json says 'CartPole-v1'"),
])
def test_damaged_run_is_refused_with_the_reason(cartpole_run, tmp_path, damage, message):
    run = _copy(cartpole_run, tmp_path)
    damage(run)
    with pytest.raises(AcoeError) as exc:
        acoe.load(run)
    assert message in str(exc.value)


def test_missing_run_directory(tmp_path):
    with pytest.raises(AcoeError, match="run directory not found"):
        acoe.load(tmp_path / "nope")


def test_unfinished_checkpoint_directories_are_ignored(cartpole_run, tmp_path):
    run = _copy(cartpole_run, tmp_path)
    (run / "checkpoints" / ".tmp-abc").mkdir()
    (run / "checkpoints" / ".tmp-abc" / "model.zip").write_bytes(b"half")
    assert acoe.load(run).steps == json.loads((run / "run.json").read_text())["steps_done"]


def test_create_refuses_a_used_directory(cartpole_run):
    with pytest.raises(AcoeError, match="exists and is an acoe run"):
        RunDir.create(cartpole_run, RunDir.open(cartpole_run).config)


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "f.txt"
    target.write_text("old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(target, "new")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_a_run_being_trained_is_not_trained_twice(tmp_path, hold_lock):
    """While another process holds train.lock a resume is refused, naming it; once that process
    is gone (killed: the kernel drops its lock) the run resumes; the lock is free after training."""
    import socket

    from acoe.config import resolve_config
    from acoe.locks import holder
    from acoe.rundir import LOCK_FILE
    from acoe.training import resume, train

    cfg = resolve_config("CartPole-v1", "ppo", overrides={"n_steps": "64", "n_envs": "1", "checkpoint_every": "64"},
                         extra={"steps": 256})

    def stop(run):
        if run.meta["steps_done"] >= 128 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    with pytest.raises(AcoeError, match="interrupted"):
        train(cfg, tmp_path / "r", progress=False, on_checkpoint=stop)
    lock = tmp_path / "r" / LOCK_FILE
    assert holder(lock) is None
    proc = hold_lock(lock)
    with pytest.raises(AcoeError, match=rf"being trained by process {proc.pid} on {socket.gethostname()}; wait"):
        resume(tmp_path / "r", progress=False)
    assert RunDir.open(tmp_path / "r").meta["steps_done"] == 128  # nothing touched
    proc.kill()
    proc.wait()
    assert holder(lock) is None
    result = resume(tmp_path / "r", progress=False)
    assert result.agent.model.num_timesteps == 256 and holder(lock) is None
