import json
import shutil

import pytest
import yaml

import acoe
from acoe.core.errors import AcoeError
from acoe.runs.rundir import RunDir, atomic_write_text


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


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda run: (run / "run.json").unlink(), "not an acoe run directory"),
        (lambda run: (run / "run.json").write_text("{trunc"), "run.json is corrupt"),
        (lambda run: (run / "config.yaml").unlink(), "incomplete (no config.yaml)"),
        (lambda run: shutil.rmtree(run / "checkpoints"), "has no checkpoint yet"),
        (lambda run: (_latest(run) / "manifest.json").unlink(), "incomplete (no manifest.json)"),
        (
            lambda run: (_latest(run) / "model.zip").write_bytes((_latest(run) / "model.zip").read_bytes()[:500]),
            "model.zip does not match its checksum",
        ),
        (
            lambda run: (run / "config.yaml").write_text(
                (run / "config.yaml").read_text().replace("env: CartPole-v1", "env: Acrobot-v1")
            ),
            "config.yaml is for env 'Acrobot-v1' but run.json says 'CartPole-v1'",
        ),
    ],
)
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

    from acoe.core.locks import holder
    from acoe.runs.config import resolve_config
    from acoe.runs.rundir import LOCK_FILE
    from acoe.runs.training import resume, train

    cfg = resolve_config(
        "CartPole-v1", "ppo", overrides={"n_steps": "64", "n_envs": "1", "checkpoint_every": "64"}, extra={"steps": 256}
    )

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


def test_run_json_records_the_versions_that_decide_the_numbers(cartpole_run, tmp_path):
    import importlib.metadata
    import platform

    from acoe.runs.rundir import VERSIONED_PACKAGES

    versions = json.loads((cartpole_run / "run.json").read_text())["versions"]
    assert set(versions) == {"acoe", "python", *VERSIONED_PACKAGES}
    assert versions["acoe"] == acoe.__version__ and versions["python"] == platform.python_version()
    assert versions["torch"] == importlib.metadata.version("torch")
    assert versions["stable-baselines3"] == importlib.metadata.version("stable-baselines3")
    assert versions["gymnasium"] == importlib.metadata.version("gymnasium")
    # a run.json from before versions were recorded still opens
    run = _copy(cartpole_run, tmp_path)
    meta = json.loads((run / "run.json").read_text())
    del meta["versions"]
    (run / "run.json").write_text(json.dumps(meta))
    assert acoe.load(run).steps == meta["steps_done"]


@pytest.mark.parametrize("mask, file_mode, dir_mode", [(0o022, 0o644, 0o755), (0o027, 0o640, 0o750)])
def test_run_files_follow_the_umask(tmp_path, mask, file_mode, dir_mode):
    import os
    import stat

    from acoe.runs.config import resolve_config

    class Model:  # stands in for an SB3 model: save() writes a file
        def save(self, path):
            with open(path, "wb") as fh:
                fh.write(b"weights")

    old = os.umask(mask)
    try:
        run = RunDir.create(tmp_path / "r", resolve_config("CartPole-v1", "ppo"))
        run.save_meta(status="running")
        ckpt = run.save_checkpoint(Model(), 64)
    finally:
        os.umask(old)

    def mode(p):
        return stat.S_IMODE(p.stat().st_mode)

    for f in (run.path / "run.json", run.path / "config.yaml", ckpt.path / "manifest.json", ckpt.model):
        assert mode(f) == file_mode, f
    for d in (run.path, run.path / "checkpoints", ckpt.path):
        assert mode(d) == dir_mode, d


def test_default_run_names_differ_by_config_and_never_collide(tmp_path, monkeypatch):
    from acoe.runs.config import parse_set, resolve_config
    from acoe.runs.rundir import default_run_name

    monkeypatch.setattr("acoe.runs.rundir.time.strftime", lambda fmt: "20260101-120000")
    a = resolve_config("CartPole-v1", "ppo", overrides=parse_set(["learning_rate=1e-3"]))
    b = resolve_config("CartPole-v1", "ppo", overrides=parse_set(["learning_rate=2e-3"]))
    assert default_run_name(a) != default_run_name(b)
    assert default_run_name(a) == default_run_name(
        resolve_config("CartPole-v1", "ppo", overrides=parse_set(["learning_rate=1e-3"]))
    )
    name = default_run_name(a)
    assert name.startswith("CartPole-v1_ppo_s0_20260101-120000_") and len(name.rsplit("_", 1)[1]) == 6
    # the same config twice in the same second: the second run gets the next free name
    first = RunDir.create(tmp_path / name, a, unique=True)
    second = RunDir.create(tmp_path / name, a, unique=True)
    assert (first.path.name, second.path.name) == (name, f"{name}-2")
    assert first.uid != second.uid and second.meta["name"] == f"{name}-2"
    with pytest.raises(AcoeError, match="exists and is an acoe run"):
        RunDir.create(tmp_path / name, a)


@pytest.mark.parametrize(
    "text, message",
    [
        ("null", "holds null, not a JSON object"),
        ("[1, 2]", "holds [1, 2], not a JSON object"),
    ],
)
def test_run_json_that_is_not_an_object_is_refused(cartpole_run, tmp_path, text, message):
    run = _copy(cartpole_run, tmp_path)
    (run / "run.json").write_text(text)
    with pytest.raises(AcoeError, match=message.replace("[", r"\[").replace("]", r"\]")):
        RunDir.open(run)


@pytest.mark.parametrize(
    "key, value",
    [("seed", "0"), ("steps", 2.5), ("status", 3), ("uid", None), ("steps_done", True), ("steps_done", -1)],
)
def test_run_json_fields_of_the_wrong_type_are_refused(cartpole_run, tmp_path, key, value):
    run = _copy(cartpole_run, tmp_path)
    meta = json.loads((run / "run.json").read_text())
    meta[key] = value
    (run / "run.json").write_text(json.dumps(meta))
    with pytest.raises(AcoeError, match=rf"run.json is corrupt: '{key}'"):
        RunDir.open(run)


def test_only_the_newest_checkpoint_is_left_to_version_control(tmp_path):
    """checkpoints/.gitignore names the newest checkpoint after each save: git sees it (model,
    optimizer state and all) and not the older ones, which stay on disk."""
    import subprocess

    from acoe.runs.config import resolve_config

    class Model:
        def save(self, path):
            with open(path, "wb") as fh:
                fh.write(b"weights")

    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    run = RunDir.create(tmp_path / "r", resolve_config("CartPole-v1", "ppo"))
    for steps in (64, 128, 192):
        run.save_checkpoint(Model(), steps, keep=3)
    assert [p.name for p in run.checkpoint_dirs()] == ["step-000000000064", "step-000000000128", "step-000000000192"]
    assert (run.path / "checkpoints" / ".gitignore").read_text().splitlines()[1:] == [
        "/*",
        "!/.gitignore",
        "!/step-000000000192/",
    ]
    seen = subprocess.run(
        ["git", "-C", str(tmp_path), "status", "--porcelain", "--untracked-files=all"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert sorted(p for p in seen if p != "??") == [
        "r/checkpoints/.gitignore",
        "r/checkpoints/step-000000000192/manifest.json",
        "r/checkpoints/step-000000000192/model.zip",
        "r/config.yaml",
        "r/run.json",
    ]
    assert run.latest_checkpoint().steps == 192
