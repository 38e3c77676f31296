"""The `acoe` command end to end: train → evaluate → runs, and every bad input's one-line error."""

import json
import os
import shutil
from pathlib import Path

import pytest

from acoe.runs.store import ResultsDB


def test_train_evaluate_runs(cli, tmp_path):
    code, out, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "512",
        "--out",
        "r1",
        "--no-progress",
        "--set",
        "n_envs=2",
        "--set",
        "n_minibatches=2",
    )
    assert code == 0, err
    assert "trained ppo on CartPole-v1 for 512 steps" in out
    code, out, err = cli("evaluate", "r1", "--episodes", "4", "--seed", "2", "--show-episodes")
    assert code == 0, err
    assert "4 episodes, deterministic, seed 2" in out and "stored 1 evaluation(s)" in out
    with ResultsDB(tmp_path / "acoe.db") as db:
        (run,) = db.runs()
        assert (run["env"], run["algo"], run["status"], run["steps_done"]) == ("CartPole-v1", "ppo", "finished", 512)
        (ev,) = db.evaluations(run["uid"])
        assert (ev["attack"], ev["eps"], ev["seed"], ev["episodes"], ev["deterministic"]) == ("none", 0.0, 2, 4, 1)
        assert len(db.episodes(ev["id"])) == 4
        assert json.loads(run["config"])["n_envs"] == 2
    code, out, _ = cli("runs")
    assert code == 0 and "r1" in out and "none 0:" in out


def test_runs_shows_certifications_like_evaluations(cli, cartpole_run, tmp_path, monkeypatch):
    import acoe.cli

    monkeypatch.setattr(acoe.cli.console, "width", 400)  # one line per run: no wrapped cells
    code, _, err = cli("certify", cartpole_run, "--eps", "0.01", "--episodes", "1", "--no-progress")
    assert code == 0, err
    with ResultsDB(tmp_path / "acoe.db") as db:
        (run,) = db.runs()
        (cert,) = db.certifications()
        db.add_certification(
            run["uid"],
            eps=0.5,
            eps_units="raw",
            bound="crown-ibp",
            episodes=3,
            seed=0,
            kind="continuous",
            states=7,
            wall_time=0.1,
            width_mean=0.01234,
            width_max=0.5,
            kl_mean=2.5,
            kl_max=3.0,
        )
    code, out, err = cli("runs")
    assert code == 0, err
    (line,) = [ln for ln in out.splitlines() if "cartpole-ppo" in ln]
    assert "certifications (bound ε: ACR or mean width, KL bound, episodes)" in out
    assert f"ibp 0.01: ACR {cert['acr']:.3f} (1); crown-ibp 0.5 (raw): width 0.0123, KL 2.5 (3)" in line


def test_run_outside_runs_dir_records_into_default_db(cli, tmp_path, monkeypatch):
    monkeypatch.delenv("ACOE_DB")
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--steps", "256", "--out", tmp_path / "elsewhere" / "r", "--no-progress"
    )
    assert code == 0, err
    with ResultsDB(tmp_path / "work" / "runs" / "acoe.db") as db:
        assert [r["name"] for r in db.runs()] == ["r"]
    code, _, err = cli("evaluate", tmp_path / "elsewhere" / "r", "--episodes", "1", "--db", tmp_path / "explicit.db")
    assert code == 0, err
    with ResultsDB(tmp_path / "explicit.db") as db:
        assert len(db.evaluations()) == 1


def test_default_run_directory_is_under_runs(cli, tmp_path):
    code, out, err = cli("train", "--env", "CartPole-v1", "--steps", "2.56e2", "--seed", "5", "--no-progress")
    assert code == 0, err
    assert "for 256 steps" in out
    (run,) = [p for p in (tmp_path / "runs").iterdir() if p.is_dir()]
    assert run.name.startswith("CartPole-v1_ppo_s5_") and len(run.name.rsplit("_", 1)[1]) == 6


DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_cli_docs_list_the_commands_and_the_run_name_format_of_the_code():
    import re

    import typer

    from acoe.cli import app
    from acoe.runs.config import resolve_config
    from acoe.runs.rundir import default_run_name

    text = (DOCS / "cli.md").read_text()
    listed = text.split("`acoe --help` lists the commands:", 1)[1].split(".\n", 1)[0]
    assert re.findall(r"`([a-z]+)`", listed) == list(typer.main.get_command(app).commands)
    name = re.compile(r"[A-Za-z0-9.-]+_[a-z0-9-]+_s\d+_\d{8}-\d{6}_[0-9a-f]{6}")
    pong = default_run_name(resolve_config("ALE/Pong-v5", "dqn"))
    assert name.fullmatch(pong) and pong.startswith("ALE-Pong-v5_dqn_s0_")
    examples = re.findall(r"runs/([^\s\"`;)]*_s\d+_\d{8}[^\s\"`;)]*)", text)
    assert len(examples) >= 4 and all(name.fullmatch(e) for e in examples), examples


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--env", "CartPol-v1"], "unknown env 'CartPol-v1' (did you mean: CartPole-v1"),
        (["train", "--env", "CartPole-v1", "--algo", "sac"], "unknown algorithm 'sac'"),
        (
            ["train", "--env", "Pendulum-v1", "--algo", "dqn"],
            "dqn needs a Discrete action space, but Pendulum-v1 has Box",
        ),
        (["train", "--env", "Hopper-v5", "--algo", "dqn"], "dqn needs a Discrete action space"),
        (["train", "--env", "CartPole-v1", "--steps", "0"], "steps must be positive"),
        (
            ["train", "--env", "CartPole-v1", "--set", "gama=0.9"],
            "unknown config key 'gama' for ppo (did you mean: gamma",
        ),
        (["train", "--env", "CartPole-v1", "--config", "missing.yaml"], "config file not found"),
        (["train"], "--env is required"),
        (["train", "--resume", "r", "--steps", "10"], "pass only --resume RUN"),
        (["train", "--resume", "nowhere"], "run directory not found"),
        (["evaluate", "nowhere"], "run directory not found"),
        (["evaluate", "nowhere", "--episodes", "0"], "--episodes must be positive"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(cli, tmp_path, args, message):
    before = sorted(p.name for p in tmp_path.iterdir())
    code, out, err = cli(*args, "--out", "newrun") if args[0] == "train" and "--resume" not in args else cli(*args)
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_train_into_existing_run_is_refused(cli, cartpole_run):
    code, _, err = cli("train", "--env", "CartPole-v1", "--steps", "256", "--out", cartpole_run)
    assert code == 2 and "exists and is an acoe run" in err and "--resume" in err


def test_resume_of_finished_run_is_refused_and_touches_nothing(cli, cartpole_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(cartpole_run, run)
    lock = run / "train.lock"
    lock.write_text("left by an earlier process")  # release() empties it: any rewrite would show
    os.utime(lock, ns=(1_000_000_000, 1_000_000_000))
    before = {p: (p.stat().st_mtime_ns, p.read_bytes() if p.is_file() else None) for p in sorted(run.rglob("*"))}
    code, _, err = cli("train", "--resume", run)
    assert code == 2 and "already finished" in err
    assert len(err.strip().splitlines()) == 1 and err.startswith("error: ")
    assert {
        p: (p.stat().st_mtime_ns, p.read_bytes() if p.is_file() else None) for p in sorted(run.rglob("*"))
    } == before


def test_attacked_evaluation_stores_full_parameters(cli, cartpole_run, tmp_path):
    code, out, err = cli(
        "evaluate",
        cartpole_run,
        "--episodes",
        "2",
        "--attack",
        "none",
        "--attack",
        "pgd:steps=3",
        "--attack",
        "worst:members=random+mad",
        "--eps",
        "0.2",
    )
    assert code == 0, err
    with ResultsDB(tmp_path / "acoe.db") as db:
        rows = db.evaluations()
    names = [(r["attack"], r["eps"]) for r in rows]
    assert names == [("none", 0.0), ("pgd", 0.2), ("random", 0.2), ("mad", 0.2), ("worst", 0.2)]
    pgd = json.loads(rows[1]["attack_params"])
    assert pgd["steps"] == 3 and pgd["objective"] == "auto" and pgd["seed"] == 0
    worst = json.loads(rows[4]["attack_params"])
    assert set(worst["members"]) == {"random", "mad"}
    assert rows[4]["mean_return"] <= min(rows[2]["mean_return"], rows[3]["mean_return"])
    assert "of clean" in out and "worst" in out


def test_default_eps_follow_the_paper(cli, cartpole_run, tmp_path):
    code, _, err = cli("evaluate", cartpole_run, "--episodes", "1", "--attack", "pgd", "--attack", "mad")
    assert code == 0, err
    with ResultsDB(tmp_path / "acoe.db") as db:
        assert [(r["attack"], r["eps"]) for r in db.evaluations()] == [("pgd", 0.1), ("mad", 0.15)]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--attack", "madd"], "unknown attack 'madd' (did you mean: mad"),
        (["--attack", "mad:stepz=2"], "unknown parameter 'stepz' for attack 'mad'"),
        (["--attack", "mad", "--eps", "-0.1"], "ε must be non-negative"),
        (["--attack", "mad", "--eps", "abc"], "--eps expects comma-separated numbers"),
        (["--attack", "worst:members=worst"], "worst:members= needs"),
        (["--attack", "optimal:path=nowhere"], "is not a trained adversary"),
        (["--attack", "critical", "--stochastic"], "--stochastic applies to clean evaluation only"),
    ],
)
def test_bad_attack_input_is_refused_before_work(cli, cartpole_run, tmp_path, args, message):
    code, _, err = cli("evaluate", cartpole_run, *args)
    assert code == 2 and message in err, err
    assert not (tmp_path / "acoe.db").exists()


def test_attack_train_cli_and_victim_check(cli, cartpole_run, tmp_path):
    code, out, err = cli(
        "attack",
        "train",
        "--victim",
        cartpole_run,
        "--kind",
        "rs",
        "--steps",
        "300",
        "--eps",
        "0.2",
        "--out",
        "adv",
        "--no-progress",
    )
    assert code == 0, err
    assert "use it with: acoe evaluate" in out
    code, _, err = cli("evaluate", cartpole_run, "--episodes", "1", "--attack", "rs:path=adv", "--eps", "0.2")
    assert code == 0, err
    code, _, err = cli("attack", "train", "--victim", cartpole_run, "--kind", "optimall")
    assert code == 2 and "unknown adversary kind 'optimall' (did you mean: optimal" in err
    code, _, err = cli("attack", "train", "--victim", cartpole_run, "--kind", "rs", "--out", "adv")
    assert code == 2 and "exists and is not empty" in err
