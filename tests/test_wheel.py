"""The built wheel installs (not editable) and runs: the CLI, a tiny train and evaluate, and every
shipped preset, from a fresh virtualenv outside the source tree."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Run inside the installed package: every grid preset and every training preset loads.
PRESETS = """
from importlib import resources
import acoe
from acoe.algorithms import methods
from acoe.experiments import load_spec, preset_names
from acoe.runs.config import _preset_path, load_preset

assert acoe.__file__.startswith(__import__("sys").prefix), acoe.__file__
bench = preset_names()
for n in bench:
    assert load_spec(n).name == n
envs = {"classic": "CartPole-v1", "mujoco": "Hopper-v5", "atari": "ALE/Pong-v5", "highway": "highway-fast-v0"}
train = {p.name for p in (resources.files("acoe") / "presets" / "train").iterdir() if p.name.endswith(".yaml")}
loaded = set()
for algo, spec in methods().items():
    for family, env in envs.items():
        path = _preset_path(spec.preset, family)
        if path.is_file():
            assert load_preset(algo, env)[2]
            loaded.add(path.name)
assert loaded == train, sorted(train - loaded)
print(f"presets {len(bench)} {len(train)}")
"""


def _sources(dst: Path) -> Path:
    """The files a build reads, copied to `dst` (so building writes nothing into the checkout)."""
    dst.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, dst / name)
    shutil.copytree(ROOT / "src", dst / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    return dst


@pytest.mark.slow
def test_the_wheel_installs_and_runs_outside_the_source_tree(tmp_path):
    pytest.importorskip("build")
    pytest.importorskip("wheel")
    started = time.perf_counter()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "ACOE_DB")}
    src = _sources(tmp_path / "src")
    subprocess.run(
        [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(tmp_path / "dist"), str(src)],
        check=True,
        capture_output=True,
        env=env,
    )
    (wheel,) = (tmp_path / "dist").glob("acoe-*.whl")
    names = subprocess.run(
        [sys.executable, "-m", "zipfile", "-l", str(wheel)], check=True, capture_output=True, text=True
    ).stdout
    shipped = sorted(
        p.relative_to(ROOT / "src").as_posix() for p in (ROOT / "src" / "acoe" / "presets").rglob("*.yaml")
    )
    assert shipped and all(name in names for name in shipped)

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", str(wheel)],
        check=True,
        capture_output=True,
        env=env,
    )
    # acoe's dependencies come from the interpreter running the tests (its site-packages after the
    # new venv's own, and without processing their .pth files: an editable acoe there stays out)
    (purelib,) = (venv / "lib").glob("python*/site-packages")
    (purelib / "test_dependencies.pth").write_text("\n".join(site.getsitepackages()) + "\n")

    outside = tmp_path / "elsewhere"
    outside.mkdir()

    def acoe(*args: str) -> str:
        done = subprocess.run(
            [str(venv / "bin" / "acoe"), *args], cwd=outside, env=env, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    where = subprocess.run(
        [str(python), "-c", "import acoe; print(acoe.__file__)"], cwd=outside, env=env, capture_output=True, text=True
    )
    assert where.stdout.strip().startswith(str(purelib)), where.stdout + where.stderr
    assert "evaluate" in acoe("--help")
    assert "a3b-ppo" in acoe("methods")
    acoe("train", "--env", "CartPole-v1", "--algo", "ppo", "--steps", "256", "--out", "run", "--db", "r.db")
    out = acoe("evaluate", "run", "--attack", "pgd", "--eps", "0.1", "--episodes", "1", "--db", "r.db", "--no-progress")
    assert "stored 1 evaluation(s)" in out
    presets = subprocess.run([str(python), "-c", PRESETS], cwd=outside, env=env, capture_output=True, text=True)
    assert presets.returncode == 0, presets.stderr
    assert presets.stdout.split()[-3:] == [
        "presets",
        str(len(list((ROOT / "src/acoe/presets/bench").glob("*.yaml")))),
        str(len(list((ROOT / "src/acoe/presets/train").glob("*.yaml")))),
    ]
    print(f"wheel built, installed and run in {time.perf_counter() - started:.1f} s")
