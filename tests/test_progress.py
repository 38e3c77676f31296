"""Progress of long work: the plain line and its throttle, the worker → grid channel, the ETA."""

import json

import pytest

import acoe.core.progress as P
from acoe.core.progress import CountProgress, FileReporter, Progress, Throttle, read_progress, write_progress
from acoe.experiments.runner import GridProgress, _reporting, _suite_episodes, grid_eta


class Clock:
    def __init__(self, t=0.0):
        self.t = t

    def __call__(self):
        return self.t


def _train(key="train-a", steps=3000, algo="ppo", method="PPO"):
    return {
        "key": key,
        "kind": "train",
        "env": "CartPole-v1",
        "method": method,
        "seed": 0,
        "steps": steps,
        "algo": algo,
    }


def _eval(key, train="train-a", attack="mad"):
    return {
        "key": key,
        "kind": "eval",
        "env": "CartPole-v1",
        "method": "PPO",
        "run_seed": 0,
        "attack": attack,
        "train": train,
        "eps": None,
        "episodes": 2,
        "eps_preset": "paper",
    }


def test_throttle_first_line_after_the_interval_then_every_interval():
    clock = Clock(100.0)
    t = Throttle(30.0, clock)
    seen = []
    for now in (110.0, 129.9, 130.0, 145.0, 159.9, 160.0, 161.0, 200.0):
        clock.t = now
        seen.append(t.due())
    assert seen == [False, False, True, False, False, True, False, True]


def test_count_progress_plain_line_and_its_30_s_throttle():
    clock, lines = Clock(), []
    shown = CountProgress(100, "episodes", "evaluate", terminal=False, write=lines.append, clock=clock)
    shown.stage("pgd ε 0.1 (2 of 4)")
    clock.t = 10.0
    shown.add(10)
    clock.t = 29.0
    shown.add(0)
    assert lines == []  # nothing in the first 30 s
    clock.t = 30.0
    shown.add(15)
    assert lines == [
        "evaluate: 25/100 episodes (25%), now pgd ε 0.1 (2 of 4), 0.83 episodes/s, "
        "ETA 1m 30s (at the mean rate of the 30 s so far)"
    ]
    clock.t = 59.0
    shown.add(5)
    assert len(lines) == 1
    clock.t = 60.0
    shown.add(0)
    assert lines[-1].startswith("evaluate: 30/100 episodes (30%), now pgd ε 0.1 (2 of 4), 0.50 episodes/s, ETA 2m 20s")


def test_progress_file_round_trip_and_bad_files(tmp_path):
    path = tmp_path / "cell.json"
    assert read_progress(path) is None
    # resumed at step 500 at t = 100; at t = 110 it has done 1500 of 3000: 100 steps/s, 15 s left
    write_progress(path, 1500, 3000, "steps", since_done=500, since=100.0, now=110.0)
    assert read_progress(path) == Progress(1500, 3000, "steps", 100.0)
    assert read_progress(path).remaining_s == 15.0
    assert not list(tmp_path.glob(".*.tmp"))  # written through a temporary file and a rename
    write_progress(path, 500, 3000, "steps", since_done=500, since=100.0, now=100.0)
    assert read_progress(path).rate is None  # nothing done yet in this stretch: no rate
    path.write_text("{not json")
    assert read_progress(path) is None
    path.write_text(json.dumps({"done": "x"}))
    assert read_progress(path) is None


def test_file_reporter_writes_at_most_once_a_second(tmp_path):
    clock = Clock(10.0)
    path = tmp_path / "p.json"
    r = FileReporter(path, 4, "episodes", clock=clock)
    assert read_progress(path).done == 0
    clock.t = 10.5
    r.add(1)
    assert read_progress(path).done == 0  # throttled
    clock.t = 11.0
    r.add(1)
    assert read_progress(path) == Progress(2, 4, "episodes", 2.0)
    clock.t = 11.2
    r.add(2)
    assert read_progress(path).done == 4  # the total is always written
    r.remove()
    assert not path.exists()


def test_grid_line_from_a_fake_running_cell(tmp_path):
    clock, lines = Clock(100.0), []
    shown = GridProgress("g", 3, 2, tmp_path, terminal=False, write=lines.append, every=30.0, clock=clock)
    cell = _train()
    shown.pending = [
        {
            "key": f"adv-{k}",
            "kind": "adversary",
            "train": "train-a",
            "env": "CartPole-v1",
            "method": "PPO",
            "run_seed": 0,
            "adversary_kind": "optimal",
        }
        for k in "bc"
    ]  # no estimate
    shown.start(cell)
    write_progress(tmp_path / "train-a.json", 1500, 3000, "steps", since_done=500, since=100.0, now=110.0)
    clock.t = 129.0
    shown.tick()
    assert lines == []
    clock.t = 130.0
    shown.tick()
    assert lines == [
        "bench g, 30 s: 0 of 3 cells done, 1 running, 2 waiting: "
        "train CartPole-v1 PPO s0: 1,500/3,000 steps (50%, 100 steps/s) — "
        "ETA ≥ 15 s (from 1 running cell's rate and 0 finished cells' wall times; "
        "2 cells not yet estimable)"
    ]
    clock.t = 140.0
    shown.tick()
    assert len(lines) == 1
    import io

    from rich.console import Console

    live = Console(file=io.StringIO(), width=200)  # what a terminal shows instead
    live.print(shown.renderable())
    assert live.file.getvalue().splitlines() == [
        "bench g, 40 s: 0 of 3 cells done, 1 running, 2 waiting — ETA ≥ 15 s",
        "  train CartPole-v1 PPO s0: 1,500/3,000 steps (50%, 100 steps/s)",
        "  (ETA from 1 running cell's rate and 0 finished cells' wall times; 2 cells not yet estimable)",
    ]
    shown.finish(cell, {"status": "done", "wall": 40.0})
    assert not (tmp_path / "train-a.json").exists() and shown.done == 1
    assert shown.finished == [(cell, 40.0, 100.0)]  # its last rate, for the cells to come


def test_grid_eta_hand_case():
    a, d = _train("train-a", steps=300), _train("train-d", steps=300)
    running = [
        (a, 10.0, Progress(100, 300, "steps", 10.0)),  # 20 s left at its own rate
        (_eval("eval-b", train="train-d"), 2.0, None),
    ]  # evals take 5 s: 3 s left
    pending = [
        _train("train-c", steps=300),  # ppo at (10 + 6)/2 = 8 steps/s: 37.5 s
        _train("train-e", steps=200, algo="a2b-ppo"),  # no a2b rate yet: PPO's 8 / cost 1.3 → 32.5 s
        _eval("eval-f"),
        _eval("eval-g"),  # 5 s each
        {"key": "adv-h", "kind": "adversary", "train": "train-c"},
    ]  # no estimate
    finished = [
        (d, 50.0, None),
        (_eval("eval-x", train="train-d"), 4.0, None),
        (_eval("eval-y", train="train-d"), 6.0, None),
    ]  # train-d: 300 steps in 50 s = 6/s
    # each mad eval's prior: 2 episodes × 500 steps × 0.73 / 8 PPO steps/s = 91.25 s; the two
    # finished took 5 s on average, so every prior is scaled by 5 / 91.25
    from acoe.algorithms import methods

    assert methods()["a2b-ppo"].cost_for() == 1.3
    eta, unknown, basis = grid_eta(running, pending, finished, slots=2)
    assert eta == pytest.approx((20 + 3 + 37.5 + 32.5 + 5 + 5) / 2)
    assert unknown == 1
    assert basis == "from 1 running cell's rate and 3 finished cells' wall times"


def test_grid_eta_waits_for_the_training_its_evaluations_need():
    running = [(_train("train-a", steps=300), 10.0, Progress(100, 300, "steps", 10.0))]  # 20 s left
    pending = [_eval(f"eval-{i}") for i in range(4)]  # 4 × 5 s, after train-a
    finished = [(_eval("eval-x", train="train-z"), 5.0, None)]
    eta, unknown, _ = grid_eta(running, pending, finished, slots=2)
    assert eta == 20 + 4 * 5 / 2 and unknown == 0  # not (20 + 20) / 2 = 20: they cannot start earlier
    assert grid_eta([], [_eval("eval-0")], [], slots=2)[:2] == (None, 1)


def test_grid_eta_estimates_untimed_evaluations_from_the_attack_cost_table():
    """From the first minute: evaluations nothing has timed yet get their episodes × the env's step
    limit × the attack's cost per step, over the env's PPO-equivalent training rate."""
    from acoe.experiments.cost import ATTACK_STEP_COST

    running = [(_train("train-a", steps=300), 10.0, Progress(100, 300, "steps", 10.0))]  # 20 s left
    pending = [_eval("eval-m", attack="mad"), _eval("eval-n", attack="none")]
    mad, none = (2 * 500 * ATTACK_STEP_COST[a] / 10.0 for a in ("mad", "none"))  # 73 s and 26 s
    assert (mad, none) == pytest.approx((73.0, 26.0))
    eta, unknown, _ = grid_eta(running, pending, [], slots=2)
    assert unknown == 0 and eta == pytest.approx(20 + (mad + none) / 2)
    # a worst cell reuses the episodes of members that have cells of their own: only fgsm is new
    worst = _eval("eval-w", attack="worst:members=mad+fgsm")
    fgsm = 2 * 500 * ATTACK_STEP_COST["fgsm"] / 10.0
    eta, unknown, _ = grid_eta(running, pending + [worst], [], slots=2)
    assert unknown == 0 and eta == pytest.approx(20 + (mad + none + fgsm) / 2)


def test_grid_eta_estimates_untimed_curve_cells_from_their_checkpoints():
    """A learning-curve cell plays clean episodes at each kept checkpoint: its prior is points ×
    episodes × the step limit × the clean attack cost, over the env's training rate."""
    from acoe.experiments.cost import ATTACK_STEP_COST

    running = [(_train("train-a", steps=300), 10.0, Progress(100, 300, "steps", 10.0))]  # 20 s left
    curve = {"key": "curve-a", "kind": "curve", "env": "CartPole-v1", "train": "train-a", "episodes": 2, "points": 3}
    prior = 3 * 2 * 500 * ATTACK_STEP_COST["none"] / 10.0  # 78 s
    eta, unknown, _ = grid_eta(running, [curve], [], slots=2)
    assert unknown == 0 and eta == pytest.approx(20 + prior / 2)


def test_a_training_worker_reports_its_steps(tmp_path, monkeypatch):
    import acoe.experiments.runner as runner
    from acoe.runs.config import resolve_config
    from acoe.runs.training import RunCallback, train

    cfg = resolve_config(
        "CartPole-v1",
        "ppo",
        overrides={"n_steps": "64", "n_envs": "1", "checkpoint_every": "128", "n_epochs": "1"},
        extra={"steps": 384, "seed": 0},
    )
    path = tmp_path / "cell.json"
    seen = []
    monkeypatch.setattr(runner, "REPORT_EVERY", 0.0)  # a write at every step
    with _reporting(_train(steps=384), path):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=lambda run: seen.append(read_progress(path)))
    import acoe.runs.training

    assert acoe.runs.training.RunCallback is RunCallback and not path.exists()  # restored, removed
    mid = [p for p in seen if p is not None and 0 < p.done < 384]
    assert mid and all(p.total == 384 and p.unit == "steps" for p in mid)
    assert [p.done for p in mid] == sorted(p.done for p in mid)


def test_an_evaluation_worker_reports_the_episodes_of_its_whole_suite(cartpole_run, tmp_path):
    from acoe.evaluation.suite import run_suite
    from acoe.runs.agent import load

    cell = {**_eval("eval-w", attack="worst:members=random+mad"), "eps": [0.1]}
    assert _suite_episodes(cell) == 2 * 2  # two members, 2 episodes each
    path = tmp_path / "cell.json"
    with _reporting(cell, path):
        run_suite(load(cartpole_run), [cell["attack"]], [0.1], 2)
        assert read_progress(path).done == read_progress(path).total == 4
    assert not path.exists()


def test_evaluate_prints_the_suites_episode_progress_when_not_a_terminal(cli, cartpole_run, monkeypatch):
    monkeypatch.setattr(P, "PLAIN_EVERY", 0.0)  # a line at every step
    code, out, err = cli(
        "evaluate", cartpole_run, "--episodes", "2", "--attack", "random", "--attack", "pgd", "--eps", "0.1"
    )
    assert code == 0, err
    lines = [line for line in err.splitlines() if line.startswith("evaluate: ")]
    assert lines and lines[0].startswith("evaluate: 0/4 episodes (0%), now random ε 0.1 (1 of 2)")
    assert lines[-1].startswith("evaluate: 4/4 episodes (100%), now pgd ε 0.1 (2 of 2), ")
    assert "ETA" in lines[-1]
    code, out, err = cli("evaluate", cartpole_run, "--episodes", "2", "--attack", "random", "--no-progress")
    assert code == 0 and "evaluate: " not in err


def test_grid_eta_estimates_an_untimed_adversary_from_its_cost():
    """A PA-AD attacker nothing has timed yet: its victim steps × the adversary cost table's 1.4,
    over the env's PPO-equivalent training rate; once one has finished, the mean wall of its kind."""
    from acoe.experiments.cost import ADVERSARY_STEP_COST

    running = [(_train("train-a", steps=300), 10.0, Progress(100, 300, "steps", 10.0))]  # 20 s left
    adv = {"key": "adv-a", "kind": "adversary", "env": "CartPole-v1", "train": "train-x", "steps": 200,
           "adversary_kind": "paad"}  # fmt: skip
    assert ADVERSARY_STEP_COST["paad"] == 1.4
    eta, unknown, _ = grid_eta(running, [adv], [], slots=1)
    assert unknown == 0 and eta == pytest.approx(20 + 200 * 1.4 / 10.0)
    done = ({**adv, "key": "adv-b"}, 50.0, None)
    eta, unknown, _ = grid_eta(running, [adv], [done], slots=1)
    assert unknown == 0 and eta == pytest.approx(20 + 50.0)
