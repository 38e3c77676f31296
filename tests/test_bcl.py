"""BCL's curriculum over ε: the phase ε, the skip rule, bootstrapping from the best run, the run
that owns its phase runs, and its resume."""

from __future__ import annotations

import json

import pytest
import torch

import acoe
from acoe.core.errors import AcoeError
from acoe.runs.config import resolve_config
from acoe.runs.curriculum import next_phase, phase_eps
from acoe.runs.rundir import RunDir
from acoe.runs.training import resume, train

FAST = {
    "learning_starts": "100",
    "train_freq": "4",
    "gradient_steps": "1",
    "target_update_interval": "100",
    "buffer_size": "2000",
    "bcl_phases": "2",
    "bcl_runs": "2",
    "bcl_episodes": "1",
    "bcl_attack": "random",
}


def _cfg(steps=300, **over):
    return resolve_config(
        "CartPole-v1",
        "bcl-dqn",
        overrides={**FAST, **{k: str(v) for k, v in over.items()}},
        extra={"steps": steps, "seed": 0},
    )


def test_phase_eps_and_skip_rule_hand_computed():
    assert phase_eps(0.06, 3) == pytest.approx([0.02, 0.04, 0.06])
    # phase 1 holds 95% at phase 2's ε but only 50% at phase 3's: jump to 2 ... i.e. no skip
    assert next_phase({1: 100.0, 2: 95.0, 3: 50.0}, 1, 3, 0.9) == 2
    # holds phase 3's ε too: phase 2 is skipped and the curriculum ends
    assert next_phase({1: 100.0, 2: 95.0, 3: 92.0}, 1, 4, 0.9) == 3
    assert next_phase({1: 100.0, 2: 95.0, 3: 92.0}, 1, 3, 0.9) == 4
    assert next_phase({1: 100.0, 2: 80.0, 3: 95.0}, 1, 3, 0.9) == 4  # the largest ε held counts
    assert next_phase({1: -100.0, 2: -105.0}, 1, 2, 0.9) == 3  # negative returns: ≥ −111
    assert next_phase({1: -100.0, 2: -120.0}, 1, 2, 0.9) == 2


@pytest.fixture(scope="module")
def bcl_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("bcl") / "run"
    train(_cfg(bcl_skip="none"), path, progress=False)
    return path


def test_a_curriculum_run_owns_its_phase_runs_and_bootstraps_from_the_best(bcl_run):
    state = json.loads((bcl_run / "curriculum.json").read_text())
    assert state["done"] and state["eps"] == pytest.approx([0.025, 0.05]) and state["skips"] == []
    p1, p2 = state["phases"]["1"], state["phases"]["2"]
    best1 = max(range(2), key=lambda j: (p1["runs"][str(j)]["score"], -j))
    assert p1["best"] == best1 and p1["start_from"] is None
    assert p2["start_from"] == f"phases/p1-r{best1}"
    for j in range(2):
        sub = RunDir.open(bcl_run / "phases" / f"p2-r{j}")
        assert sub.config.algo == "radial-dqn" and sub.finished and sub.meta["warm_start"] == f"p1-r{best1}"
        assert sub.config.hp.radial_eps == pytest.approx(0.05) and sub.config.hp.radial_eps_start == pytest.approx(
            0.025
        )
    first = RunDir.open(bcl_run / "phases" / "p1-r0").config.hp
    assert (first.radial_eps, first.radial_eps_start) == (pytest.approx(0.025), 0.0)
    # the run's own model is the final best's network
    agent = acoe.load(bcl_run)
    final = acoe.load(bcl_run / "phases" / f"p2-r{p2['best']}")
    for a, b in zip(agent.model.policy.parameters(), final.model.policy.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert RunDir.open(bcl_run).meta["final_phase_run"] == f"phases/p2-r{p2['best']}"


def test_bcl_trains_evaluates_and_certifies_through_the_cli(cli, tmp_path):
    over = [f"--set={k}={v}" for k, v in {**FAST, "bcl_attack": "none", "bcl_phases": "3"}.items()]
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "bcl-dqn", "--steps", "300", "--out", "r", "--no-progress", *over
    )
    assert code == 0, err
    state = json.loads((tmp_path / "r" / "curriculum.json").read_text())
    # scored clean, every ε holds phase 1's return: the opportunistic curriculum ends after phase 1
    assert list(state["phases"]) == ["1"] and state["skips"] == [{"from": 1, "to": 3, "ended": True}]
    code, _, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err
    code, _, err = cli("certify", "r", "--eps", "0.05", "--episodes", "1")
    assert code == 0, err


def test_a_killed_curriculum_resumes_without_redoing_a_phase_run(tmp_path):
    cfg = _cfg(bcl_skip="none")

    def stop(run):
        state = run.path / "curriculum.json"
        if (
            run.meta["status"] == "running"
            and state.is_file()
            and len(json.loads(state.read_text())["phases"].get("1", {}).get("runs", {})) == 1
        ):
            raise KeyboardInterrupt

    with pytest.raises(AcoeError, match="interrupted"):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=stop)
    assert RunDir.open(tmp_path / "run").meta["status"] == "interrupted"
    first = RunDir.open(tmp_path / "run" / "phases" / "p1-r0")
    uid, updated = first.uid, first.meta["updated_at"]
    resume(tmp_path / "run", progress=False)
    state = json.loads((tmp_path / "run" / "curriculum.json").read_text())
    assert state["done"] and sorted(state["phases"]) == ["1", "2"]
    again = RunDir.open(tmp_path / "run" / "phases" / "p1-r0")
    assert (again.uid, again.meta["updated_at"]) == (uid, updated)  # phase 1, run 0 was not retrained
    assert RunDir.open(tmp_path / "run").finished
    with pytest.raises(AcoeError, match="already finished"):
        resume(tmp_path / "run", progress=False)


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("bcl_skip", "always", "unknown bcl_skip"),
        ("bcl_phases", "0", "bcl_phases must be at least 1, got 0"),
        ("bcl_runs", "0", "bcl_runs must be at least 1, got 0"),
        ("bcl_episodes", "-2", "bcl_episodes must be at least 1, got -2"),
        ("bcl_tolerance", "1.5", "bcl_tolerance must be in"),
        ("bcl_attack", "pgdd", "unknown attack"),
        ("bcl_eps", "-1", "ε"),
    ],
)
def test_bad_bcl_settings_are_refused_before_training(cli, tmp_path, key, value, match):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "bcl-dqn",
        "--steps",
        "64",
        "--set",
        f"{key}={value}",
        "--out",
        "r",
        "--no-progress",
    )
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_a_warm_started_phase_run_killed_before_its_first_checkpoint_starts_again_warm(bcl_run, tmp_path):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(bcl_run, run)
    state = json.loads((run / "curriculum.json").read_text())
    del state["phases"]["2"]["runs"]["0"]
    state["phases"]["2"]["best"] = None
    state.update(phase=2, done=False)
    (run / "curriculum.json").write_text(json.dumps(state))
    sub = RunDir.open(run / "phases" / "p2-r0")
    shutil.rmtree(sub.path / "checkpoints")
    sub.save_meta(status="running", steps_done=0)
    top = RunDir.open(run)
    shutil.rmtree(top.path / "checkpoints")
    top.save_meta(status="interrupted")
    resume(run, progress=False)
    again = RunDir.open(run / "phases" / "p2-r0")
    assert (
        again.finished
        and again.uid != sub.uid
        and again.meta["warm_start"] == state["phases"]["2"]["start_from"].split("/")[-1]
    )
    assert json.loads((run / "curriculum.json").read_text())["done"] and RunDir.open(run).finished
