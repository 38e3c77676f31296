"""`acoe render`: a GIF of evaluation episode 0, clean or attacked."""

import os
import subprocess
import sys

import numpy as np
from PIL import Image

import acoe


def _frames(path):
    im = Image.open(path)
    n = 0
    try:
        while True:
            n += 1
            im.seek(im.tell() + 1)
    except EOFError:
        return n, im.size


def test_render_writes_the_episode_evaluate_plays_first(cli, cartpole_run, tmp_path):
    code, out, err = cli("render", cartpole_run, "--out", tmp_path / "clean.gif", "--seed", "3")
    assert code == 0, err
    clean = acoe.load(cartpole_run).evaluate(episodes=1, seed=3)
    length = clean.episodes[0].length
    assert f"{length} frames, {length} steps, return {clean.returns[0]:.2f}" in out  # reset + all but the last step
    n, size = _frames(tmp_path / "clean.gif")
    assert 1 < n <= length and size == (600, 400)  # the GIF writer merges identical consecutive frames
    code, out, err = cli(
        "render", cartpole_run, "--out", tmp_path / "mad.gif", "--attack", "mad", "--eps", "0.3", "--every", "5"
    )
    assert code == 0, err
    assert "under mad ε 0.3" in out
    assert np.asarray(Image.open(tmp_path / "mad.gif").convert("L")).std() > 0


def test_render_prints_a_long_output_path_on_one_line(cli, cartpole_run, tmp_path):
    """Piped output is not wrapped: a path longer than the console's 160 columns stays whole."""
    path = tmp_path / ("d" * 100) / ("e" * 60) / "clean.gif"
    code, out, err = cli("render", cartpole_run, "--out", path, "--max-steps", "5")
    assert code == 0, err
    assert len(str(path)) > 160 and out.splitlines()[0].startswith(f"{path}: ")


def test_render_prints_nothing_on_stderr_without_xdg_runtime_dir(cartpole_run, tmp_path):
    """SDL's video start-up (pygame) would print "error: XDG_RUNTIME_DIR is invalid or not set" to
    the process's own stderr (not Python's): a real process shows it, in-process capture does not."""
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    (tmp_path / "tmp").mkdir()
    env["TMPDIR"] = str(tmp_path / "tmp")  # the private runtime directory goes here, and is removed
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "acoe.cli",
            "render",
            str(cartpole_run),
            "--max-steps",
            "3",
            "--out",
            str(tmp_path / "v.gif"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stderr == "" and "4 frames, 3 steps" in done.stdout
    assert list((tmp_path / "tmp").iterdir()) == []


def test_render_refusals(cli, cartpole_run, tmp_path):
    code, _, err = cli("render", cartpole_run, "--out", tmp_path / "x.avi")
    assert code == 2 and "unknown video format '.avi'" in err
    code, _, err = cli("render", cartpole_run, "--attack", "nope")
    assert code == 2 and "unknown attack 'nope'" in err
    code, _, err = cli("render", tmp_path / "missing")
    assert code == 2
    assert not (tmp_path / "x.avi").exists()


def test_highway_frames_move(cli, tmp_path):
    """highway-env draws with pygame: its frames must change from step to step (SDL's dummy video
    driver would give the same blank frame every time)."""
    code, _, err = cli(
        "train",
        "--env",
        "highway-fast-v0",
        "--steps",
        "32",
        "--set",
        "n_envs=1",
        "--set",
        "n_steps=32",
        "--out",
        "hw",
        "--no-progress",
    )
    assert code == 0, err
    code, out, err = cli("render", "hw", "--max-steps", "8", "--out", tmp_path / "hw.gif")
    assert code == 0, err
    n, size = _frames(tmp_path / "hw.gif")
    assert size == (600, 150) and n > 2


def test_render_attacks_in_the_ball_it_is_given(cli, cartpole_run, tmp_path):
    """`--norm l2` renders the episode `evaluate` plays first under the same L2 attack, and names
    the ball in the default file name; a bad norm is refused before anything is written."""
    from acoe.attacks import make_attack

    agent = acoe.load(cartpole_run)
    code, out, err = cli("render", cartpole_run, "--attack", "random", "--eps", "0.8", "--norm", "l2", "--seed", "2")
    assert code == 0, err
    attack = make_attack("random", agent.threat(0.8).with_norm("l2"), seed=2)
    played = agent.evaluate(episodes=1, seed=2, attack=attack)
    linf = agent.evaluate(episodes=1, seed=2, attack=make_attack("random", agent.threat(0.8), seed=2))
    assert played.returns[0] != linf.returns[0]  # the ball changes the episode, so the check below can fail
    assert f"return {played.returns[0]:.2f} under random ε 0.8 (l2 ball)" in out
    video = cartpole_run / "videos" / "random-eps0.8-l2-s2.gif"
    assert video.is_file()
    video.unlink()
    code, _, err = cli("render", cartpole_run, "--attack", "random", "--norm", "l3", "--out", tmp_path / "n.gif")
    assert code == 2 and err.count("\n") == 1 and not (tmp_path / "n.gif").exists()
