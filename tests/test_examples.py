"""The scripts in examples/ run (in their --quick form) and report what they promise."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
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
