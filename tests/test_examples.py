"""The scripts in examples/ run: the worked examples of CONTRIBUTING.md (examples/contributing/)
and the any-policy examples (examples/*.py, in their --quick form).

Each script registers a new attack, method or env family, so each runs in a process of its own:
nothing it registers reaches the other tests."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples" / "contributing"

#: script → a line its last step prints (the checks before it are the script's own asserts)
EXPECTED = {
    "add_attack.py": "pgd-margin   actions changed",
    "add_method.py": "noise-ppo, attack mad",
    "add_env_family.py": "a2b-dqn: mad ε 0.3",
}


def test_every_example_is_run_here():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("script", sorted(EXPECTED))
def test_example_runs_and_passes_its_checks(script, tmp_path):
    env = {**os.environ, "ACOE_DB": str(tmp_path / "acoe.db"), "PYTHONUNBUFFERED": "1"}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert EXPECTED[script] in done.stdout, done.stdout
    assert not (tmp_path / "runs").exists()  # the script trains in a temporary directory of its own


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES.parent / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", ["ppo_cartpole", "dqn_cartpole"])
def test_example_trains_evaluates_under_attack_and_fine_tunes(name, capsys):
    out = _load(name).main(["--quick"])
    for stage in ("before", "after"):
        s = out[stage]
        assert {"none", "mad", "worst", "random", "pgd"} <= set(s)
        # per episode the lowest member return: its mean is at most every member's mean
        assert s["worst"] <= min(v for k, v in s.items() if k not in ("none", "worst"))
        assert all(1 <= v <= 500 for v in s.values())  # CartPole returns
    printed = capsys.readouterr().out
    assert "before fine-tuning" in printed and "against PGD" in printed
