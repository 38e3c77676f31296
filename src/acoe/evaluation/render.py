"""Render one evaluation episode of a trained run to a GIF (Pillow) or MP4 (imageio-ffmpeg),
clean or under an attack. MuJoCo renders offscreen (``MUJOCO_GL=egl`` or ``osmesa``), highway-env
and Atari from their own frames."""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.errors import AcoeError
from ..envs.episodes import AttackedPolicy
from ..envs.factory import env_info


@dataclass
class Rendered:
    path: Path
    frames: int
    episode_return: float
    length: int


def _write(frames: list[np.ndarray], path: Path, fps: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
        images[0].save(tmp, save_all=True, append_images=images[1:], duration=max(1, int(1000 / fps)), loop=0)
    elif path.suffix.lower() == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise AcoeError(
                "writing MP4 needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg (or write a .gif)"
            ) from None
        imageio.mimwrite(tmp, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps)
    else:
        raise AcoeError(f"unknown video format '{path.suffix}' (use .gif or .mp4)")
    os.replace(tmp, path)


@contextmanager
def _runtime_dir():
    """A private, empty XDG_RUNTIME_DIR while rendering when none is set. SDL's video start-up
    (pygame) probes Wayland, whose client library prints ``error: XDG_RUNTIME_DIR is invalid or
    not set in the environment.`` to the process's stderr when the variable is missing; in an
    empty directory it finds no display without a word and SDL goes on as before. A value that
    is set, valid or not, is left alone."""
    if os.environ.get("XDG_RUNTIME_DIR"):
        yield
        return
    before = os.environ.get("XDG_RUNTIME_DIR")
    path = tempfile.mkdtemp(prefix="acoe-runtime-")  # mode 0700, as the XDG spec asks
    os.environ["XDG_RUNTIME_DIR"] = path
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("XDG_RUNTIME_DIR", None)
        else:
            os.environ["XDG_RUNTIME_DIR"] = before
        shutil.rmtree(path, ignore_errors=True)


def render_episode(
    agent, out: str | Path, attack=None, seed: int = 0, max_steps: int = 1000, fps: int = 30, every: int = 1
) -> Rendered:
    """Play evaluation episode 0 of `seed` (the same episode `acoe evaluate --seed` plays first)
    and write every `every`-th frame to `out` (.gif or .mp4). An `attack` carries its threat model
    (ε and its units: build it on `agent.threat(eps, units)`)."""
    out = Path(out)
    if out.suffix.lower() not in (".gif", ".mp4"):
        raise AcoeError(f"unknown video format '{out.suffix}' (use .gif or .mp4)")
    if max_steps < 1 or fps < 1 or every < 1:
        raise AcoeError("--max-steps, --fps and --every must be positive")
    if env_info(agent.config.env).family == "mujoco":
        os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # (SDL's dummy *video* driver blanks highway-env's frames)
    policy = None
    if attack is not None:
        victim = agent.victim()
        attack.check(victim)
        policy = AttackedPolicy(victim, attack)
    with _runtime_dir():
        frames, total, length = _play(agent, policy, attack, seed, max_steps, every)
    if any(f is None for f in frames):
        raise AcoeError(f"{agent.config.env} returned no frames (is an offscreen renderer available?)")
    _write(frames, out, fps)
    return Rendered(out, len(frames), total, length)


def _play(agent, policy, attack, seed: int, max_steps: int, every: int) -> tuple[list, float, int]:
    """(frames [H, W, 3] uint8, return, length) of evaluation episode 0 of `seed`."""
    try:
        venv = agent.make_env(n_envs=1, seed=seed, render_mode="rgb_array", episodes=1)
    except Exception as exc:  # renderer back-ends fail in many ways
        raise AcoeError(f"{agent.config.env} cannot render here: {exc}") from None
    try:
        if attack is not None:
            attack.bind(venv)
        obs = venv.reset()
        if agent.recurrent:
            agent.reset(1)
        frames = [venv.get_images()[0]]
        total, length = 0.0, 0
        for _ in range(max_steps):
            action = policy(obs) if policy is not None else agent.act(obs)
            obs, reward, done, info = venv.step(action)
            length += 1
            total += float(reward[0])  # evaluation envs give raw rewards
            if done[0]:
                break
            if length % every == 0:
                frames.append(venv.get_images()[0])
    finally:
        venv.close()
    return frames, total, length
