"""Protected: the set's pre-training (members, the PA-AD director, the merged regret rewards), its
resume, and the test-time adaptation by EXP3 over the set (`acoe evaluate --rounds`)."""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
import torch

import acoe
from acoe.algorithms.protected import gae, merged_rewards
from acoe.core.errors import AcoeError
from acoe.evaluation.adaptation import adapt, policy_set
from acoe.runs.config import resolve_config
from acoe.runs.training import train

FAST = {
    "n_envs": "2",
    "n_steps": "64",
    "n_minibatches": "2",
    "n_epochs": "2",
    "adv_actor_steps": "2",
    "adv_epochs": "2",
    "sa_steps": "1",
    "policies": "3",
    "best_every": "2",
}


def _cfg(steps=768, seed=0, **over):
    return resolve_config(
        "CartPole-v1",
        "protected-ppo",
        overrides={**FAST, **{k: str(v) for k, v in over.items()}},
        extra={"steps": steps, "seed": seed, "checkpoint_every": 256},
    )


@pytest.fixture(scope="module")
def protected_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("protected") / "run"
    train(_cfg(), path, progress=False)
    return path


def test_merged_rewards_hand_computed():
    own, best = torch.tensor([1.0, 2.0]), torch.tensor([3.0, -1.0])
    r_own, r_best = merged_rewards(own, None, "paper")
    assert r_best is None and r_own.tolist() == [-1.0, -2.0]  # PA-AD alone: −r
    r_own, r_best = merged_rewards(own, best, "paper")  # maximize J(best) − J(own)
    assert r_own.tolist() == [-1.0, -2.0] and r_best.tolist() == [3.0, -1.0]
    r_own, r_best = merged_rewards(own, best, "code")  # merge_saps negates the first set of −r
    assert r_own.tolist() == [1.0, 2.0] and r_best.tolist() == [-3.0, 1.0]


def test_gae_hand_computed():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    last = torch.tensor([2.0])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    adv, ret = gae(r, v, last, dones, gamma=0.9, lam=0.5)
    d2 = 3.0 + 0.9 * 2.0 - 1.5  # step 2 bootstraps from V(x_T)
    d1 = 2.0 - 1.0  # step 1 ends its episode
    d0 = 1.0 + 0.9 * 1.0 - 0.5
    expected = [d0 + 0.9 * 0.5 * d1, d1, d2]
    torch.testing.assert_close(adv.flatten(), torch.tensor(expected))
    torch.testing.assert_close(ret, adv + v)


def test_the_set_is_trained_into_one_run(protected_run):
    agent = acoe.load(protected_run)
    model = agent.model
    assert int(model.protected_state.members_done) == 2  # members 0 and 1 kept; member 2 is the policy
    members = policy_set(agent)
    assert len(members) == 3
    flat = [torch.cat([v.flatten().float() for v in m.values()]) for m in members]
    assert not torch.equal(flat[0], flat[1]) and not torch.equal(flat[1], flat[2])
    header = (protected_run / "stats.csv").read_text().splitlines()[0].split(",")
    for column in ("member", "best", "adv_policy_loss", "adv_value_loss", "sa/kl"):
        assert column in header
    rows = [dict(zip(header, r.split(","))) for r in (protected_run / "stats.csv").read_text().splitlines()[1:]]
    assert [float(r["member"]) for r in rows] == sorted(float(r["member"]) for r in rows)
    assert {float(r["member"]) for r in rows} == {0.0, 1.0, 2.0}
    # SGLD's ε ramps within the first member only, then stays at its full value (the code's one scheduler)
    assert float(rows[0]["sa/eps"]) < 0.075
    assert all(float(r["sa/eps"]) == pytest.approx(0.075) for r in rows if float(r["member"]) > 0.0)
    # the best earlier member is chosen only once there is one
    assert all(float(r["best"]) == -1.0 for r in rows if float(r["member"]) == 0.0)
    assert all(float(r["best"]) >= 0.0 for r in rows if float(r["member"]) > 0.0)


def test_without_adversary_or_smoothing_one_member_is_ppo_bit_for_bit(tmp_path):
    fast = {k: v for k, v in FAST.items() if not k.startswith(("adv_", "sa_", "policies", "best"))}
    ppo = train(
        resolve_config("CartPole-v1", "ppo", overrides=fast, extra={"steps": 512, "seed": 1}),
        tmp_path / "ppo",
        progress=False,
    ).agent.model
    prot = train(
        _cfg(steps=512, seed=1, policies=1, kappa=0.0, adv_eps=0.0), tmp_path / "prot", progress=False
    ).agent.model
    for a, b in zip(ppo.policy.parameters(), prot.policy.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_rounds_one_never_adapts_and_adaptation_is_reproducible(protected_run):
    agent = acoe.load(protected_run)
    before = {k: v.clone() for k, v in agent.model.policy.state_dict().items()}
    one = adapt(agent, None, rounds=1, episodes=6, seed=0, lr=5.0, normalizer=500.0)
    np.testing.assert_allclose(one.final, np.full(3, 1 / 3))
    assert len(one.result.episodes) == 6 and len(one.arms) == 1
    many = adapt(agent, None, rounds=6, episodes=6, seed=0, lr=5.0, normalizer=500.0)
    np.testing.assert_allclose(many.probs[0], np.full(3, 1 / 3))
    np.testing.assert_array_equal(many.final, many.probs[-1])  # scored with round T's distribution
    assert not np.allclose(many.final, 1 / 3)  # it adapted
    again = adapt(agent, None, rounds=6, episodes=6, seed=0, lr=5.0, normalizer=500.0)
    np.testing.assert_array_equal(again.probs, many.probs)
    np.testing.assert_array_equal(again.result.returns, many.result.returns)
    # the scored episodes are the ones `evaluate` plays: a member's episode k equals its own episode k
    members = policy_set(agent)
    k = next(i for i, e in enumerate(many.result.episodes))
    arm = many.result.episodes[k].extras["member"]
    agent.model.policy.load_state_dict(members[arm])
    assert agent.evaluate(episodes=k + 1, seed=0).returns[k] == many.result.episodes[k].ret
    agent.model.policy.load_state_dict(before)
    after = adapt(agent, None, rounds=2, episodes=1, seed=0)
    assert after is not None
    for key, value in agent.model.policy.state_dict().items():  # the run's own policy is restored
        torch.testing.assert_close(value, before[key], rtol=0, atol=0)


def test_evaluate_rounds_through_the_cli_stores_the_adaptation(cli, protected_run, tmp_path):
    code, out, err = cli(
        "evaluate",
        str(protected_run),
        "--rounds",
        "3",
        "--attack",
        "random",
        "--episodes",
        "4",
        "--db",
        "r.db",
        "--no-progress",
    )
    assert code == 0, err
    assert "3 round(s) over 3 policies" in out
    with sqlite3.connect(tmp_path / "r.db") as c:
        (params,) = c.execute("SELECT attack_params FROM evaluations").fetchone()
        (n,) = c.execute("SELECT COUNT(*) FROM episodes").fetchone()
    a = json.loads(params)["adaptation"]
    assert a["rounds"] == 3 and a["members"] == 3 and len(a["round_probs"]) == 3 and n == 4
    assert a["exp3_normalizer"] == 500.0
    rows = (protected_run / "adaptation" / "random-eps0.15-T3-seed0.csv").read_text().splitlines()
    assert rows[0] == "round,member,return,p0,p1,p2" and len(rows) == 4
    assert (protected_run / "adaptation" / "random-eps0.15-T3-seed0.png").read_bytes()[:4] == b"\x89PNG"


def test_killed_pre_training_resumes_and_keeps_the_finished_members(tmp_path):
    cfg = _cfg(steps=768)

    def stop(run):
        if run.meta["steps_done"] >= 512 and run.meta["status"] == "running":
            raise KeyboardInterrupt

    with pytest.raises(AcoeError, match="interrupted"):
        train(cfg, tmp_path / "run", progress=False, on_checkpoint=stop)
    killed = acoe.load(tmp_path / "run")
    done = int(killed.model.protected_state.members_done)
    assert killed.steps == 512 and done >= 1  # at least member 0 was finished before the kill
    kept = [{k: v.clone() for k, v in killed.model.protected_members[j].state_dict().items()} for j in range(done)]
    from acoe.runs.training import resume

    resumed = resume(tmp_path / "run", progress=False).agent.model
    assert int(resumed.protected_state.members_done) == 2 and resumed.num_timesteps >= 768
    for j in range(done):  # finished members are not retrained
        for key, value in resumed.protected_members[j].state_dict().items():
            torch.testing.assert_close(value, kept[j][key], rtol=0, atol=0)
    steps = [int(r.split(",")[0]) for r in (tmp_path / "run" / "stats.csv").read_text().splitlines()[1:]]
    assert steps == sorted(set(steps))


@pytest.mark.parametrize(
    "key,value,match",
    [
        ("history", "10", "LSTM histories are not supported"),
        ("adv_rollouts", "both", "unknown adv_rollouts"),
        ("regret_sign", "minus", "unknown regret_sign"),
        ("policies", "0", "policies must be at least 1"),
        ("adv_eps", "-0.1", "ε"),
        ("exp3_normalizer", "0", "exp3_normalizer must be positive"),
    ],
)
def test_bad_protected_settings_are_refused_before_training(cli, tmp_path, key, value, match):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "protected-ppo",
        "--steps",
        "64",
        "--set",
        f"{key}={value}",
        "--out",
        "r",
        "--no-progress",
    )
    assert code != 0 and match in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_a_set_whose_members_get_less_than_one_rollout_each_is_refused(cli, tmp_path, monkeypatch):
    import acoe.runs.training

    monkeypatch.setattr(acoe.runs.training, "_learn", lambda *a, **k: pytest.fail("training started"))
    code, out, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "protected-ppo",
        "--set",
        "policies=100",
        "--steps",
        "256",
        "--out",
        "r",
        "--no-progress",
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    # CartPole's preset: n_steps 32 × n_envs 8 = 256 env steps a rollout; 256 / 100 members = 2 steps each
    assert (
        "steps 256 split over policies=100 give each member 2 env steps, less than one rollout "
        "(n_steps·n_envs = 32·8 = 256); use at least 25600 steps or at most policies=1"
    ) in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    # the boundary, FAST's rollout being 64 × 2 = 128 env steps: one rollout per member is enough
    assert _cfg(steps=3 * 128).hp.policies == 3
    with pytest.raises(AcoeError, match="give each member 127 env steps"):
        _cfg(steps=3 * 128 - 1)


def test_rounds_on_a_run_without_a_set_is_refused(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "ppo",
        "--steps",
        "64",
        "--out",
        "p",
        "--no-progress",
        "--set",
        "n_envs=2",
        "--set",
        "n_steps=32",
    )
    assert code == 0, err
    code, _, err = cli("evaluate", "p", "--rounds", "3", "--episodes", "2")
    assert code != 0 and "has none" in err and len(err.strip().splitlines()) == 1, err
    code, _, err = cli("evaluate", "p", "--rounds", "0")
    assert code != 0 and "--rounds must be at least 1" in err, err


def test_mujoco_preset_keeps_the_full_settings():
    hp = resolve_config("Hopper-v5", "protected-ppo").hp
    cfg = resolve_config("Hopper-v5", "protected-ppo")
    assert cfg.steps == 10 * 2441 * 2048 and hp.policies == 10
    assert (hp.kappa, hp.sa_steps, hp.adv_eps, hp.adv_lr, hp.adv_value_lr, hp.adv_clip_range) == (
        0.3,
        2,
        0.075,
        1e-2,
        1e-3,
        0.4,
    )
    assert (hp.rounds, hp.exp3_lr, hp.exp3_normalizer, hp.history) == (800, 5.0, 6000.0, -1)


def test_highway_preset_and_a_tiny_highway_set_through_the_cli(cli, tmp_path):
    hp = resolve_config("highway-fast-v0", "protected-ppo").hp
    assert (hp.policies, hp.kappa, hp.adv_eps, hp.adv_minibatches, hp.exp3_normalizer) == (3, 0.3, 0.075, 8, 30.0)
    assert resolve_config("merge-v0", "protected-ppo").hp.exp3_normalizer == 15.0
    code, _, err = cli(
        "train",
        "--env",
        "highway-fast-v0",
        "--algo",
        "protected-ppo",
        "--steps",
        "48",
        "--out",
        "h",
        "--no-progress",
        "--set",
        "n_steps=16",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=1",
        "--set",
        "adv_epochs=1",
        "--set",
        "adv_minibatches=2",
        "--set",
        "adv_actor_steps=2",
        "--set",
        "sa_steps=1",
        "--set",
        "best_every=1",
    )
    assert code == 0, err
    assert len(policy_set(acoe.load(tmp_path / "h"))) == 3  # discrete meta-actions: PA-AD's target distributions
    code, out, err = cli(
        "evaluate", "h", "--rounds", "2", "--attack", "random", "--episodes", "1", "--no-progress", "--db", "h.db"
    )
    assert code == 0 and "2 round(s) over 3 policies" in out, err


GRID = {
    "version": 1,
    "name": "sets",
    "mirrors": "a test grid",
    "envs": ["CartPole-v1"],
    "methods": [
        {"name": "Protected†", "algo": "protected-ppo", "rounds": 1},
        {"name": "Protected (T=3)", "algo": "protected-ppo", "rounds": 3},
    ],
    "seeds": 1,
    "steps": 384,
    "set": {k: v for k, v in FAST.items()},
    "evaluation": {"episodes": 2, "seed": 0, "n_envs": 2, "attacks": ["none", "random"]},
}


def test_grid_rows_differing_in_rounds_share_one_trained_set(cli, tmp_path):
    import yaml

    from acoe.experiments import load_spec
    from acoe.experiments.cells import build_cells

    (tmp_path / "sets.yaml").write_text(yaml.safe_dump(GRID, allow_unicode=True))
    cells = build_cells(load_spec(str(tmp_path / "sets.yaml")), tmp_path / "bench")
    assert [c["kind"] for c in cells].count("train") == 1
    evals = [c for c in cells if c["kind"] == "eval"]
    assert sorted(c["rounds"] for c in evals) == [1, 1, 3, 3] and len({c["key"] for c in evals}) == 4
    code, out, err = cli("bench", "sets.yaml", "--db", "b.db", "--out", "bench", "--no-progress")
    assert code == 0, err
    assert "Protected†" in out and "Protected (T=3)" in out
    with sqlite3.connect(tmp_path / "b.db") as c:
        rounds = sorted(
            json.loads(p)["adaptation"]["rounds"] for (p,) in c.execute("SELECT attack_params FROM evaluations")
        )
    assert rounds == [1, 1, 3, 3]
    bad = {**GRID, "methods": [{"name": "PPO", "algo": "ppo", "rounds": 3}]}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    code, _, err = cli("bench", "bad.yaml", "--db", "b.db", "--dry-run")
    assert code != 0 and "only a method with its own test-time protocol" in err, err


def test_pixel_inputs_are_refused_before_anything_is_written(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "ALE/Pong-v5",
        "--algo",
        "protected-ppo",
        "--steps",
        "20480",
        "--out",
        "r",
        "--no-progress",
        "--set",
        "n_envs=1",
    )
    assert code != 0 and "not pixels" in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_a_worst_cell_of_a_policy_set_reuses_its_members_adaptations(cli, tmp_path, monkeypatch):
    """A grid's `worst` cell of a Protected row takes each member's adaptation from the member's
    own finished cell (same rounds), so nothing adapts twice; its episodes are the per-episode
    worst of the members' stored ones."""
    import yaml

    grid = {**GRID, "methods": GRID["methods"][1:], "evaluation": {**GRID["evaluation"], "attacks": ["random", "mad"]}}
    (tmp_path / "sets.yaml").write_text(yaml.safe_dump(grid, allow_unicode=True))
    code, _, err = cli("bench", "sets.yaml", "--db", "b.db", "--out", "bench", "--no-progress")
    assert code == 0, err
    grid["evaluation"]["attacks"].append("worst:members=random+mad")
    (tmp_path / "sets.yaml").write_text(yaml.safe_dump(grid, allow_unicode=True))
    import acoe.evaluation.adaptation as adaptation

    def refuse(*args, **kwargs):
        raise AssertionError("a member was adapted again")

    monkeypatch.setattr(adaptation, "adapt", refuse)
    code, _, err = cli("bench", "sets.yaml", "--db", "b.db", "--out", "bench", "--no-progress")
    assert code == 0, err
    with sqlite3.connect(tmp_path / "b.db") as c:
        ids = dict(c.execute("SELECT attack, id FROM evaluations"))
        returns = {
            a: [r for (r,) in c.execute("SELECT return FROM episodes WHERE evaluation_id = ? ORDER BY idx", (i,))]
            for a, i in ids.items()
        }
        params = json.loads(c.execute("SELECT attack_params FROM evaluations WHERE attack = 'worst'").fetchone()[0])
    assert returns["worst"] == [min(a, b) for a, b in zip(returns["random"], returns["mad"])]
    assert {m["adaptation"]["rounds"] for m in params["members"].values()} == {3}
