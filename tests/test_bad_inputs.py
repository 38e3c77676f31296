"""Every bad input a new user tried: one line `error: ...`, exit 2, no traceback, before any work,
and nothing written (the whole directory tree, database included, is byte-for-byte unchanged).
Then the two dead ends of killed runs: `--resume` must bring both to `finished`."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
from pathlib import Path

import pytest

from acoe.runs.store import ResultsDB

TINY_GRID = """\
envs: [CartPole-v1]
methods: [ppo]
steps: 256
evaluation: {{episodes: 1, attacks: [none, pgd], eps: {eps}}}
adversaries: {adversaries}
"""


def _set_meta(run: Path, **changes) -> None:
    meta = json.loads((run / "run.json").read_text())
    meta.update(changes)
    (run / "run.json").write_text(json.dumps(meta))


def _write(name: str, text: str):
    return lambda tmp: (tmp / name).write_text(text)


def _run_json(text: str):
    return lambda tmp: (tmp / "run" / "run.json").write_text(text)


def _steps_done_abc(tmp: Path) -> None:
    _set_meta(tmp / "run", steps_done="abc")


def _no_db(tmp: Path) -> None:
    (tmp / "acoe.db").unlink()


def _grid(eps: str = "null", adversaries: str = "[]"):
    return _write("grid.yaml", TINY_GRID.format(eps=eps, adversaries=adversaries))


def _box2d_missing(tmp: Path) -> None:
    if importlib.util.find_spec("Box2D") is not None:
        pytest.skip("box2d is installed here: LunarLander-v3 builds")


TRAIN = ["train", "--env", "CartPole-v1", "--steps", "256", "--no-progress", "--out", "new"]
EVAL = ["evaluate", "run", "--episodes", "1"]

# (id, setup(tmp) or None, arguments, what the one line must say)
CASES = [
    # hyperparameters SB3 would crash on (or accept) after the run directory was made
    ("n_steps=0", None, TRAIN + ["--set", "n_steps=0"], "n_steps must be positive, got 0"),
    ("n_epochs=0", None, TRAIN + ["--set", "n_epochs=0"], "n_epochs must be positive, got 0"),
    ("learning_rate=-1", None, TRAIN + ["--set", "learning_rate=-1"], "learning_rate must be positive, got -1.0"),
    ("learning_rate=inf", None, TRAIN + ["--set", "learning_rate=.inf"], "learning_rate must be a finite number"),
    ("gamma=5", None, TRAIN + ["--set", "gamma=5"], "gamma must be in (0, 1], got 5.0"),
    ("gae_lambda=0", None, TRAIN + ["--set", "gae_lambda=0"], "gae_lambda must be in (0, 1], got 0.0"),
    ("clip_range=0", None, TRAIN + ["--set", "clip_range=0"], "clip_range must be positive"),
    ("ent_coef<0", None, TRAIN + ["--set", "ent_coef=-0.01"], "ent_coef must be non-negative"),
    ("vf_coef<0", None, TRAIN + ["--set", "vf_coef=-1"], "vf_coef must be non-negative"),
    ("max_grad_norm=0", None, TRAIN + ["--set", "max_grad_norm=0"], "max_grad_norm must be positive"),
    ("n_minibatches=0", None, TRAIN + ["--set", "n_minibatches=0"], "n_minibatches must be positive"),
    (
        "minibatch of 1",
        None,
        TRAIN + ["--set", "n_envs=1", "--set", "n_steps=4", "--set", "n_minibatches=4"],
        "n_steps·n_envs/n_minibatches = 1 sample(s)",
    ),
    ("n_envs=0", None, TRAIN + ["--set", "n_envs=0"], "n_envs must be positive"),
    ("checkpoint_every=0", None, TRAIN + ["--set", "checkpoint_every=0"], "checkpoint_every must be positive"),
    ("pi_layers=[0]", None, TRAIN + ["--set", "pi_layers=[64, 0]"], "pi_layers must list positive layer sizes"),
    ("buffer_size=0", None, TRAIN + ["--algo", "dqn", "--set", "buffer_size=0"], "buffer_size must be positive"),
    # the training seam's settings and methods
    ("clip_range_vf<0", None, TRAIN + ["--set", "clip_range_vf=-1"], "clip_range_vf must be non-negative"),
    ("target_kl<0", None, TRAIN + ["--set", "target_kl=-0.1"], "target_kl must be non-negative"),
    ("delta_r_at", None, TRAIN + ["--algo", "a3b-dqn", "--set", "delta_r_at=later"], "unknown delta_r_at 'later'"),
    ("sa-ppo solver", None, TRAIN + ["--algo", "sa-ppo", "--set", "solver=lp"], "unknown solver 'lp'"),
    ("sa-ppo kappa<0", None, TRAIN + ["--algo", "sa-ppo", "--set", "kappa=-1"], "must be non-negative"),
    ("sa-dqn bound", None, TRAIN + ["--algo", "sa-dqn", "--set", "bound=lp"], "unknown bound 'lp'"),
    ("bcl_inner", None, TRAIN + ["--algo", "bcl-dqn", "--set", "bcl_inner=fgsm"], "unknown bcl_inner 'fgsm'"),
    ("at-dqn at_step", None, TRAIN + ["--algo", "at-dqn", "--set", "at_step=-1"], "at_step must be positive, got -1"),
    ("planned method", None, TRAIN + ["--algo", "example-planned"], "not implemented yet"),
    ("train --vec-env", None, TRAIN + ["--vec-env", "threads"], "unknown vec_env 'threads'"),
    ("evaluate --vec-env", None, ["evaluate", "run", "--vec-env", "threads"], "unknown vec_env 'threads'"),
    ("certify eps<0", None, ["certify", "run", "--eps", "-0.1"], "ε"),
    ("certify bound", None, ["certify", "run", "--eps", "0.1", "--bound", "lp"], "lp"),
    ("certify missing run", None, ["certify", "nowhere", "--eps", "0.1"], "nowhere"),
    ("tau=0", None, TRAIN + ["--algo", "dqn", "--set", "tau=0"], "tau must be in (0, 1]"),
    (
        "exploration_fraction",
        None,
        TRAIN + ["--algo", "dqn", "--set", "exploration_fraction=1.5"],
        "exploration_fraction must be in [0, 1]",
    ),
    (
        "target_update_interval",
        None,
        TRAIN + ["--algo", "dqn", "--set", "target_update_interval=0"],
        "target_update_interval must be positive",
    ),
    ("train_freq=0", None, TRAIN + ["--algo", "dqn", "--set", "train_freq=0"], "train_freq must be positive"),
    (
        "learning_starts<0",
        None,
        TRAIN + ["--algo", "dqn", "--set", "learning_starts=-1"],
        "learning_starts must be non-negative",
    ),
    ("batch_size=0", None, TRAIN + ["--algo", "dqn", "--set", "batch_size=0"], "batch_size must be positive"),
    (
        "robust_lambda<0",
        None,
        TRAIN + ["--algo", "a3b-ppo", "--set", "robust_lambda=-0.1"],
        "robust_lambda must be non-negative",
    ),
    ("neighbours=0", None, TRAIN + ["--algo", "a3b-ppo", "--set", "neighbours=0"], "neighbours must be positive"),
    (
        "belief_eps<0",
        None,
        TRAIN + ["--algo", "a2b-ppo", "--set", "belief_eps=-0.1"],
        "belief_eps must be non-negative",
    ),
    ("temperature=0", None, TRAIN + ["--algo", "a2b-dqn", "--set", "temperature=0"], "temperature must be positive"),
    # run-level options
    ("seed 2^40", None, TRAIN + ["--seed", "1099511627776"], "seed must be in [0, 4294967295], got 1099511627776"),
    ("device foo", None, TRAIN + ["--device", "foo"], "unknown device 'foo'"),
    ("steps 1.5", None, TRAIN + ["--steps", "1.5"], "--steps must be an integer"),
    (
        "env_kwargs",
        None,
        TRAIN + ["--set", "env_kwargs={foo: 1}"],
        "env_kwargs {'foo': 1} are not accepted by CartPole-v1",
    ),
    (
        "missing extra",
        _box2d_missing,
        ["train", "--env", "LunarLander-v3", "--steps", "256", "--out", "new"],
        'pip install "gymnasium[box2d]"',
    ),
    ("--out is a file", _write("afile", "x"), TRAIN[:-1] + ["afile"], "output directory afile is a file"),
    ("--out under a file", _write("afile", "x"), TRAIN[:-1] + ["afile/r"], "is a file, not a folder"),
    (
        "train --db in a file",
        _write("afile", "x"),
        TRAIN + ["--db", "afile/x.db"],
        "results database afile/x.db cannot be created",
    ),
    ("train --db garbage", _write("junk.db", "garbage\n"), TRAIN + ["--db", "junk.db"], "not an SQLite database"),
    # damaged run.json, on evaluation and on resume
    ("run.json null", _run_json("null"), EVAL, "run.json is corrupt (holds null, not a JSON object)"),
    ("run.json 42", _run_json("42"), EVAL, "run.json is corrupt (holds 42, not a JSON object)"),
    ("steps_done abc", _steps_done_abc, EVAL, "'steps_done' must be an integer, got \"abc\""),
    ("resume run.json null", _run_json("null"), ["train", "--resume", "run"], "holds null, not a JSON object"),
    ("resume run.json 42", _run_json("42"), ["train", "--resume", "run"], "holds 42, not a JSON object"),
    ("resume steps_done abc", _steps_done_abc, ["train", "--resume", "run"], "'steps_done' must be an integer"),
    ("resume --device foo", None, ["train", "--resume", "run", "--device", "foo"], "unknown device 'foo'"),
    # evaluation: every check before the first episode
    ("evaluate --db in a file", _write("afile", "x"), EVAL + ["--db", "afile/x.db"], "cannot be created"),
    ("evaluate --db garbage", _write("junk.db", "garbage\n"), EVAL + ["--db", "junk.db"], "not an SQLite database"),
    ("evaluate --db a folder", lambda tmp: (tmp / "dir.db").mkdir(), EVAL + ["--db", "dir.db"], "is a directory"),
    ("bad --eps-preset", None, EVAL + ["--attack", "pgd", "--eps-preset", "foo"], "no ε preset 'foo' for CartPole-v1"),
    ("bad --eps-preset, clean", None, EVAL + ["--eps-preset", "foo"], "no ε preset 'foo' for CartPole-v1"),
    ("evaluate --device foo", None, EVAL + ["--device", "foo"], "unknown device 'foo'"),
    ("render --device foo", None, ["render", "run", "--device", "foo"], "unknown device 'foo'"),
    ("episodes 1.5", None, ["evaluate", "run", "--episodes", "1.5"], "--episodes must be an integer"),
    ("rounds abc", None, EVAL + ["--rounds", "abc"], "--rounds must be an integer"),
    ("rounds 2.5", None, EVAL + ["--rounds", "2.5"], "--rounds must be an integer"),
    # every integer option: one line, not click's usage block
    ("train --seed abc", None, TRAIN + ["--seed", "abc"], "--seed must be an integer"),
    ("train --threads abc", None, TRAIN + ["--threads", "abc"], "--threads must be an integer"),
    ("train --threads 0", None, TRAIN + ["--threads", "0"], "--threads must be at least 1, got 0"),
    ("evaluate --seed abc", None, EVAL + ["--seed", "abc"], "--seed must be an integer"),
    ("evaluate --n-envs abc", None, EVAL + ["--n-envs", "abc"], "--n-envs must be an integer"),
    (
        "certify --n-envs abc",
        None,
        ["certify", "run", "--eps", "0.1", "--n-envs", "abc"],
        "--n-envs must be an integer",
    ),
    ("render --fps abc", None, ["render", "run", "--fps", "abc"], "--fps must be an integer"),
    ("render --max-steps abc", None, ["render", "run", "--max-steps", "abc"], "--max-steps must be an integer"),
    ("render --every 1.5", None, ["render", "run", "--every", "1.5"], "--every must be an integer"),
    ("bench --workers abc", None, ["bench", "quick", "--workers", "abc"], "--workers must be an integer"),
    ("bench --seeds abc", None, ["bench", "quick", "--seeds", "abc"], "--seeds must be an integer"),
    ("bench --seed abc", None, ["bench", "quick", "--seed", "abc"], "--seed must be an integer"),
    (
        "adversary at another ε",
        None,
        EVAL + ["--attack", "none", "--attack", "rs:path=adv", "--eps", "0.3"],
        "was trained at ε 0.1, not 0.3",
    ),
    # report
    ("report, no database", _no_db, ["report"], "does not exist; run acoe bench quick first"),
    ("report, 0-byte database", _write("zero.db", ""), ["report", "--db", "zero.db"], "is empty (0 bytes)"),
    ("report, empty database", None, ["report"], "holds no results of grid quick"),
    # grid specs
    ("grid eps: [abc]", _grid(eps="[abc]"), ["bench", "grid.yaml"], "grid.yaml.evaluation.eps[0]: expected a"),
    (
        "grid adversary eps: abc",
        _grid(adversaries="[{kind: rs, steps: 100, eps: abc}]"),
        ["bench", "grid.yaml"],
        "grid.yaml.adversaries[0].eps: expected a non-negative number",
    ),
    ("bench --steps 1.5", _grid(), ["bench", "grid.yaml", "--steps", "1.5"], "--steps must be an integer"),
    (
        "bench --db garbage",
        lambda tmp: (_grid()(tmp), (tmp / "junk.db").write_text("no")),
        ["bench", "grid.yaml", "--db", "junk.db"],
        "not an SQLite database",
    ),
]
if os.geteuid() != 0:  # root may write anywhere
    CASES.append(
        (
            "unwritable --db",
            lambda tmp: (tmp / "ro").mkdir(mode=0o555),
            EVAL + ["--db", "ro/x.db"],
            "ro is not writable",
        )
    )


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under `root` → 'dir' or the SHA-256 of the file's bytes."""
    out = {}
    for p in sorted(root.rglob("*")):
        out[str(p.relative_to(root))] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def adversary(cartpole_run, tmp_path_factory):
    """A Robust-Sarsa adversary trained at ε 0.1 against the shared CartPole run."""
    import acoe
    from acoe.attacks.learned import train_adversary

    return train_adversary(
        acoe.load(cartpole_run, device="cpu"), "rs", 200, tmp_path_factory.mktemp("adv") / "adv", eps=0.1
    )


@pytest.mark.parametrize("setup, args, message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_in_one_line_before_any_work(
    cli, tmp_path, monkeypatch, cartpole_run, adversary, setup, args, message
):
    import acoe.runs.agent
    import acoe.runs.training

    shutil.copytree(cartpole_run, tmp_path / "run")
    shutil.copytree(adversary, tmp_path / "adv")
    with ResultsDB(tmp_path / "acoe.db"):
        pass  # an existing (empty) database: it must come out byte-for-byte the same
    if setup is not None:
        setup(tmp_path)

    def work(*a, **k):
        raise AssertionError("work started before the bad input was refused")

    monkeypatch.setattr(acoe.runs.training, "_learn", work)
    monkeypatch.setattr(acoe.runs.agent.Agent, "evaluate", work)
    before = _snapshot(tmp_path)
    code, out, err = cli(*args)
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (out, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert message in lines[0], lines[0]
    assert "Traceback" not in out + err
    assert _snapshot(tmp_path) == before


def test_the_same_adversary_is_accepted_at_its_own_eps_or_as_a_transfer_attack(cli, cartpole_run, adversary):
    for attack, eps in ((f"rs:path={adversary}", "0.1"), (f"rs:path={adversary},transfer=true", "0.3")):
        code, _, err = cli("evaluate", cartpole_run, "--episodes", "1", "--attack", attack, "--eps", eps)
        assert code == 0, err


def _tiny_config(**extra):
    from acoe.runs.config import parse_set, resolve_config

    return resolve_config(
        "CartPole-v1",
        "ppo",
        overrides=parse_set(["n_envs=1", "n_steps=64", "n_minibatches=2"]),
        extra={"steps": 128, **extra},
    )


def test_resume_marks_a_run_killed_after_its_final_checkpoint_finished(cli, cartpole_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    final = json.loads((run / "run.json").read_text())["steps_done"]
    # killed after the final checkpoint was renamed into place, before run.json said so
    _set_meta(run, status="running", steps_done=0)
    code, out, err = cli("train", "--resume", run)
    assert code == 0, err
    assert f"already had its final checkpoint ({final} steps); marked it finished" in out
    meta = json.loads((run / "run.json").read_text())
    assert (meta["status"], meta["steps_done"]) == ("finished", final)
    with ResultsDB(tmp_path / "acoe.db") as db:
        assert [(r["status"], r["steps_done"]) for r in db.runs()] == [("finished", final)]
    code, _, err = cli("train", "--resume", run)
    assert code == 2 and "already finished" in err


def test_a_grid_cell_on_a_run_killed_after_its_final_checkpoint_succeeds(cli, tmp_path):
    _grid()(tmp_path)
    code, _, err = cli("bench", "grid.yaml", "--no-progress")
    assert code == 0, err
    (run,) = [p.parent for p in (tmp_path / "runs" / "bench").rglob("run.json")]
    _set_meta(run, status="running")
    with ResultsDB(tmp_path / "acoe.db") as db:  # the cell was running when its process died
        db.conn.execute("UPDATE cells SET status = 'running' WHERE kind = 'train'")
    code, _, err = cli("bench", "grid.yaml", "--no-progress")
    assert code == 0, err
    assert json.loads((run / "run.json").read_text())["status"] == "finished"
    with ResultsDB(tmp_path / "acoe.db") as db:
        assert {r["status"] for r in db.cells()} == {"done"}


def test_resume_restarts_a_run_killed_before_its_first_checkpoint(cli, tmp_path, monkeypatch):
    """Interrupted before its first checkpoint, `train` says to resume it; `--resume` trains it
    from step 0 and drops what the first attempt logged; so does a run killed (no message) then."""
    from acoe.core.errors import AcoeError
    from acoe.runs.rundir import RunDir
    from acoe.runs.training import RunCallback, train

    on_step = RunCallback._on_step

    def ctrl_c_at_step_32(self):
        if self.num_timesteps >= 32:
            raise KeyboardInterrupt
        return on_step(self)

    with monkeypatch.context() as m:
        m.setattr(RunCallback, "_on_step", ctrl_c_at_step_32)
        with pytest.raises(
            AcoeError,
            match=r"interrupted before the first checkpoint — start it again from "
            r"step 0 with: acoe train --resume .*r1",
        ):
            train(_tiny_config(), tmp_path / "r1", progress=False)
    assert json.loads((tmp_path / "r1" / "run.json").read_text())["status"] == "interrupted"
    # a SIGKILL at the same point: status running, no checkpoint, a partial curve and TB log, and
    # a run.json from before run.json had versions
    run = RunDir.create(tmp_path / "r2", _tiny_config())
    meta = dict(run.meta, status="running")
    del meta["versions"]
    (run.path / "run.json").write_text(json.dumps(meta))
    (run.path / "curve.csv").write_text("step,episode,return,length,wall_time\n50,1,-1.0,50,0.1\n")
    (run.path / "tb" / "train_1").mkdir(parents=True)
    (run.path / "tb" / "train_1" / "events.out.tfevents.stale").write_text("old")
    for name in ("r1", "r2"):
        code, out, err = cli("train", "--resume", tmp_path / name, "--no-progress")
        assert code == 0, err
        assert "trained ppo on CartPole-v1 for 128 steps" in out
        meta = json.loads((tmp_path / name / "run.json").read_text())
        assert (meta["status"], meta["steps_done"]) == ("finished", 128)
        assert meta["versions"]["acoe"] and meta["versions"]["torch"]
        assert [p.name for p in (tmp_path / name / "checkpoints").iterdir() if p.name != ".gitignore"] == [
            "step-000000000128"
        ]
    rows = (tmp_path / "r2" / "curve.csv").read_text().splitlines()
    assert "-1.0" not in "".join(rows) and rows[1].split(",")[1] == "1"
    assert not (tmp_path / "r2" / "tb" / "train_1" / "events.out.tfevents.stale").exists()
    assert json.loads((tmp_path / "r2" / "run.json").read_text())["uid"] == run.uid


def test_a_dry_run_leaves_a_zero_byte_database_alone(cli, tmp_path):
    (tmp_path / "zero.db").write_bytes(b"")
    code, out, err = cli("bench", "quick", "--dry-run", "--db", str(tmp_path / "zero.db"))
    assert code == 0, err
    assert "18 cells, 0 done" in out
    assert (tmp_path / "zero.db").stat().st_size == 0 and not (tmp_path / "zero.db-wal").exists()


def test_attacks_refuse_policies_with_discrete_observations(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "FrozenLake-v1",
        "--steps",
        "256",
        "--out",
        "fl",
        "--no-progress",
        "--set",
        "n_steps=64",
        "--set",
        "n_envs=2",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=1",
    )
    assert code == 0, err
    code, _, err = cli("evaluate", "fl", "--attack", "mad", "--episodes", "1")
    assert code == 2 and "Box" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
