import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

import acoe
from acoe.core.errors import AcoeError
from acoe.runs.config import resolve_config
from acoe.runs.training import resume, train


def _params(model):
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def test_same_seed_same_training(tmp_path):
    results = []
    for name in ("a", "b"):
        cfg = resolve_config("CartPole-v1", "ppo", extra={"steps": 1024, "seed": 3})
        results.append(train(cfg, tmp_path / name, progress=False))
    a, b = (r.agent for r in results)
    assert torch.equal(_params(a.model), _params(b.model))
    np.testing.assert_array_equal(a.evaluate(episodes=3, seed=5).returns, b.evaluate(episodes=3, seed=5).returns)
    other = train(
        resolve_config("CartPole-v1", "ppo", extra={"steps": 1024, "seed": 4}), tmp_path / "c", progress=False
    )
    assert not torch.equal(_params(a.model), _params(other.agent.model))


@pytest.mark.parametrize(
    "env_id, algo, steps, extra",
    [
        ("Hopper-v5", "ppo", 4096, {}),  # normalization statistics travel with the model
        ("CartPole-v1", "dqn", 1500, {"learning_starts": 500}),
    ],
)
def test_save_load_evaluate_matches_in_memory(tmp_path, env_id, algo, steps, extra):
    cfg = resolve_config(env_id, algo, overrides=extra, extra={"steps": steps})
    result = train(cfg, tmp_path / "run", progress=False)
    in_memory = result.agent.evaluate(episodes=3, seed=11, n_envs=2)
    loaded = acoe.load(tmp_path / "run").evaluate(episodes=3, seed=11, n_envs=2)
    np.testing.assert_array_equal(in_memory.returns, loaded.returns)
    np.testing.assert_array_equal(in_memory.lengths, loaded.lengths)
    if cfg.normalize_obs:
        assert not np.allclose(result.agent.obs_rms.mean, 0.0)  # statistics were learned, not default


def test_interrupt_keeps_last_checkpoint_and_resume_finishes(tmp_path):
    cfg = resolve_config("CartPole-v1", "ppo", overrides={"checkpoint_every": "512"}, extra={"steps": 2048})

    def stop_after_first(run):
        if run.meta["steps_done"] > 0 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    with pytest.raises(AcoeError, match="interrupted; last checkpoint at step 512 is intact"):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=stop_after_first)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert (meta["status"], meta["steps_done"]) == ("interrupted", 512)
    assert acoe.load(tmp_path / "run").steps == 512
    result = resume(tmp_path / "run", progress=False)
    assert result.run.meta["status"] == "finished"
    assert result.agent.model.num_timesteps == 2048
    assert acoe.load(tmp_path / "run").steps == 2048
    curve_steps = [int(line.split(",")[0]) for line in (tmp_path / "run" / "curve.csv").read_text().splitlines()[1:]]
    assert curve_steps == sorted(curve_steps) and curve_steps[-1] <= 2048
    with pytest.raises(AcoeError, match="already finished"):
        resume(tmp_path / "run", progress=False)


def test_dqn_resume_restores_replay_buffer(tmp_path):
    cfg = resolve_config(
        "CartPole-v1",
        "dqn",
        overrides={"checkpoint_every": "600", "learning_starts": "100", "train_freq": "4", "gradient_steps": "1"},
        extra={"steps": 1200},
    )

    def stop(run):
        if run.meta["steps_done"] > 0 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    with pytest.raises(AcoeError, match="interrupted"):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=stop)
    ckpt = sorted((tmp_path / "run" / "checkpoints").iterdir())[-1]
    assert (ckpt / "replay_buffer.pkl").exists()
    result = resume(tmp_path / "run", progress=False)
    assert result.agent.model.num_timesteps == 1200
    assert result.agent.model.replay_buffer.size() == 1200


def _default_sigint():
    # a runner started in the background (`make test &`) ignores SIGINT, and children inherit that
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _acoe(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "acoe.cli", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
        **kw,
    )


def _wait_for_checkpoint(run, proc, timeout=120):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if run.exists() and any(p.name.startswith("step-") for p in (run / "checkpoints").iterdir()):
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_cli_run_resumes_to_the_same_total(tmp_path, sig):
    run = tmp_path / "run"
    proc = _acoe(
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "12000",
        "--out",
        run,
        "--no-progress",
        "--set",
        "checkpoint_every=1024",
    )
    _wait_for_checkpoint(run, proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130, err
        assert "acoe train --resume" in err
        assert json.loads((run / "run.json").read_text())["status"] == "interrupted"
    else:
        assert proc.returncode == -signal.SIGKILL
    assert acoe.load(run).steps < 12000
    proc = _acoe("train", "--resume", run, "--no-progress")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    # 8 envs × 32 steps per rollout: SB3 finishes the rollout that crosses the target
    assert acoe.load(run).steps == 12032
    assert json.loads((run / "run.json").read_text())["status"] == "finished"
