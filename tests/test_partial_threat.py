"""Partial threat models: a mask of attacked dimensions and per-dimension ε multipliers
(`ThreatModel.restrict`), by index or by the env's feature names, through attacks, the suite,
the stored rows, certification, grid cells and the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from acoe.algorithms import get_algo
from acoe.attacks import make_attack
from acoe.core.errors import AcoeError
from acoe.envs.factory import feature_names
from acoe.policy.inputs import PolicyInput
from acoe.policy.threat import ThreatModel, parse_dims, partial_label
from acoe.runs.agent import Agent
from acoe.runs.config import resolve_config
from acoe.runs.training import prepare

ATTACKS = ["random", "fgsm", "pgd", "pgd-action", "mad", "timed:budget=100", "timed:inner=mad"]


def untrained(env, algo, **extra):
    cfg = resolve_config(env, algo, extra={"seed": 0, **extra})
    venv = prepare(cfg)
    torch.manual_seed(0)
    return Agent(get_algo(algo).build(cfg, venv, "cpu", None), cfg)


@pytest.fixture(scope="module")
def agents():
    return {"gaussian": untrained("Pendulum-v1", "ppo"), "categorical": untrained("CartPole-v1", "ppo")}


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
@pytest.mark.parametrize("spec", ATTACKS)
def test_masked_dimensions_never_move_and_the_others_stay_in_their_radius(agents, kind, spec):
    agent = agents[kind]
    size = agent.model.observation_space.shape[0]
    x = torch.randn((9, size), generator=torch.Generator().manual_seed(1))
    weights = [0.5 + i for i in range(size)]
    threat = agent.threat(0.2, "policy", dims="1-2", eps_dim=weights)
    victim = agent.victim()
    attack = make_attack(spec, threat, seed=2)
    attack.check(victim)
    out = attack(victim, x)
    masked = [i for i in range(size) if i not in (1, 2)]
    assert torch.equal(out[:, masked], x[:, masked])  # bit for bit
    delta = (out - x).abs()
    for i in (1, 2):
        assert float(delta[:, i].max()) <= 0.2 * weights[i] * (1 + 1e-6)
    assert float(delta[:, 1:3].max()) > 0  # the attacked dimensions do move
    assert threat.contains(out, x)


def test_the_spec_form_equals_the_option_form_and_is_stored_in_the_params(agents):
    agent = agents["categorical"]
    victim = agent.victim()
    x = torch.randn((5, 4), generator=torch.Generator().manual_seed(3))
    by_spec = make_attack("pgd:dims=0+3", agent.threat(0.1), seed=1)
    by_option = make_attack("pgd", agent.threat(0.1, dims="0,3"), seed=1)
    assert torch.equal(by_spec(victim, x), by_option(victim, x))
    assert by_spec.describe() == by_option.describe()
    assert by_spec.describe()["dims"] == [0, 3] and "eps_dim" not in by_spec.describe()
    w = make_attack("pgd:eps_dim=1+0+2+1", agent.threat(0.1), seed=1).describe()["eps_dim"]
    assert w == [1.0, 0.0, 2.0, 1.0]
    full = make_attack("pgd", agent.threat(0.1), seed=1).describe()
    assert "dims" not in full and "eps_dim" not in full
    assert partial_label({"dims": [5, 6, 7, 9]}) == "dims 5-7,9"
    assert partial_label({"dims": [0], "eps_dim": [1.0]}) == "dims 0 ε/dim"
    assert partial_label(full) == ""


def test_an_all_ones_partial_threat_is_the_full_one(agents):
    agent = agents["gaussian"]
    victim = agent.victim()
    x = torch.randn((6, 3), generator=torch.Generator().manual_seed(4))
    for spec in ("random", "pgd", "mad"):
        full = make_attack(spec, agent.threat(0.15), seed=5)(victim, x)
        every = make_attack(spec, agent.threat(0.15, dims="0-2"), seed=5)(victim, x)
        torch.testing.assert_close(every, full, rtol=0, atol=1e-6)


def test_feature_names_resolve_on_hopper_and_highway():
    hopper = feature_names("Hopper-v5")
    assert parse_dims("qvel", 11, hopper) == (5, 6, 7, 8, 9, 10)
    assert parse_dims("qpos", 11, hopper) == (0, 1, 2, 3, 4)
    assert parse_dims("vx,foot_vel,0", 11, hopper) == (0, 5, 10)
    hw = feature_names("highway-fast-v0")
    # Kinematics: 5 vehicles × (presence, x, y, vx, vy), flattened row by row; row 0 is the ego
    assert parse_dims("ego", 25, hw) == (0, 1, 2, 3, 4)
    assert parse_dims("others", 25, hw) == tuple(range(5, 25))
    assert parse_dims("vx", 25, hw) == (3, 8, 13, 18, 23)
    assert parse_dims("others.vx+others.vy", 25, hw) == (8, 9, 13, 14, 18, 19, 23, 24)
    assert parse_dims("v2.x", 25, hw) == (11,)
    assert feature_names("CartPole-v1") is None
    assert parse_dims("1-3", 4, None) == (1, 2, 3)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dims": "velocity"}, "unknown feature 'velocity'"),
        ({"dims": "11"}, "out of range"),
        ({"dims": "3-20"}, "out of range"),
        ({"dims": ""}, "empty set of attacked dimensions"),
        ({"dims": " , "}, "empty set of attacked dimensions"),
        ({"dims": "4-2"}, "runs backwards"),
        ({"eps_dim": "1,2"}, "eps_dim has 2 values; the policy input has 11"),
        ({"eps_dim": "1,x"}, "eps_dim must be numbers"),
        ({"eps_dim": ",".join(["-1"] * 11)}, "finite and non-negative"),
    ],
)
def test_bad_partial_threats_are_one_line_errors(kwargs, message):
    pi = PolicyInput((11,), low=-10.0, high=10.0, features=feature_names("Hopper-v5"))
    with pytest.raises(AcoeError, match=message) as err:
        pi.threat(0.1, **kwargs)
    assert "\n" not in str(err.value)


def test_names_without_env_names_and_l2_partial_threats_are_refused():
    with pytest.raises(AcoeError, match="names no features"):
        PolicyInput((4,)).threat(0.1, dims="vx")
    with pytest.raises(AcoeError, match="partial threat .* L∞ box; not with norm l2"):
        PolicyInput((4,)).threat(0.1, dims="0").with_norm("l2")
    with pytest.raises(AcoeError, match="partial threat"):
        make_attack("pgd:norm=l1,dims=0", PolicyInput((4,)).threat(0.1))
    from acoe.evaluation.suite import validate

    with pytest.raises(AcoeError, match="partial threat"):
        validate(["pgd"], [0.1], norm="l2", dims="0")
    with pytest.raises(AcoeError, match="empty set"):
        validate(["pgd:dims="], [0.1])


def test_a_masked_box_is_inside_the_full_box_with_multipliers_up_to_one():
    t = ThreatModel(0.3, low=-1.0, high=1.0, size=4)
    x = torch.tensor([[0.0, 0.9, -0.5, 0.2]])
    lo, hi = t.box(x)
    plo, phi = t.restrict(dims="1,2", eps_dim="1,0.5,0.5,1").box(x)
    assert torch.all(plo >= lo) and torch.all(phi <= hi)
    torch.testing.assert_close(plo, torch.tensor([[0.0, 0.75, -0.65, 0.2]]))
    torch.testing.assert_close(phi, torch.tensor([[0.0, 1.0, -0.35, 0.2]]))
    # a multiplier above one widens that dimension past the full box: ε·m_i is its radius
    wlo, whi = t.restrict(eps_dim="1,1,2,1").box(x)
    torch.testing.assert_close(wlo[0, 2:], torch.tensor([-1.0, -0.1]))
    torch.testing.assert_close(whi[0, 2:], torch.tensor([0.1, 0.5]))


def test_a_masked_certificate_is_at_least_as_strong_as_the_full_one():
    from acoe.evaluation.certify import certify

    cat = untrained("CartPole-v1", "ppo")
    full, part = (certify(cat, [0.001, 0.01], episodes=1, seed=0, dims=d) for d in (None, "2"))
    for f, p in zip(full, part):
        assert p.states == f.states and p.acr >= f.acr
        assert p.extras["dims"] == [2] and "dims" not in f.extras
    assert any(p.acr > f.acr for f, p in zip(full, part))  # the mask matters on this run
    ppo = untrained("Pendulum-v1", "ppo", normalize_obs=False)
    full, part = (certify(ppo, [0.1], episodes=1, seed=0, dims=d) for d in (None, "0"))
    assert part[0].width_mean <= full[0].width_mean and part[0].width_max <= full[0].width_max
    assert part[0].kl_mean <= full[0].kl_mean
    assert part[0].width_mean < full[0].width_mean


GRID = {
    "version": 1,
    "name": "tiny",
    "envs": ["CartPole-v1"],
    "methods": [{"name": "PPO", "algo": "ppo"}],
    "seeds": 1,
    "steps": 512,
    "evaluation": {"episodes": 2, "n_envs": 2, "eps": [0.1]},
}


def _grid(attacks):
    from acoe.experiments.spec import parse_spec

    return parse_spec({**GRID, "evaluation": {**GRID["evaluation"], "attacks": attacks}}, "tiny")


def test_a_partial_attack_in_a_grid_gets_its_own_cell_key():
    from acoe.experiments.cells import build_cells

    def keys(attacks):
        return {c["attack"]: c["key"] for c in build_cells(_grid(attacks), "runs/bench") if c["kind"] == "eval"}

    base = keys(["none", "random", "pgd"])
    assert base["random"] == "eval-ff1fcaecacea7e05"  # the random cell's key from before partial threats
    more = keys(["none", "random", "pgd", "pgd:dims=1+2", "random:dims=0,eps_dim=2+1+1+1"])
    assert {a: more[a] for a in base} == base  # the existing cells keep their keys
    assert len(set(more.values())) == 5


HOPPER = Path(__file__).resolve().parent.parent / "results" / "bench" / "sa-hopper" / "hopper-v5_ppo_s0_c633ae"


@pytest.mark.parametrize(
    "args, message",
    [
        (["--dims", "knee_vel"], "unknown feature 'knee_vel'"),
        (["--dims", "0-11"], "out of range"),
        (["--dims", ","], "empty set"),
        (["--eps-per-dim", "1,1"], "eps_dim has 2 values; the policy input has 11"),
        (["--dims", "qvel", "--norm", "l2"], "not with norm l2"),
        (["--attack", "pgd:dims=qvel+nope"], "unknown feature 'nope'"),
    ],
)
def test_bad_partial_threats_are_refused_by_the_cli_before_any_episode(cli, args, message):
    argv = ["evaluate", HOPPER, "--episodes", "1", "--eps", "0.1", "--no-progress", *args]
    if "--attack" not in args:
        argv += ["--attack", "random"]
    code, out, err = cli(*argv)
    assert code != 0 and message in err and len(err.strip().splitlines()) == 1
    code, out, err = cli("certify", HOPPER, "--episodes", "1", "--eps", "0.1", "--no-progress", *args)
    if "--attack" not in args:  # certify refuses any L2 ball first
        expected = "not norm l2" if "--norm" in args else message
        assert code != 0 and expected in err and len(err.strip().splitlines()) == 1


def test_evaluate_stores_and_shows_the_partial_threat(cli, tmp_path):
    import json
    import sqlite3

    db = tmp_path / "p.db"
    code, out, err = cli(
        "evaluate", HOPPER, "--attack", "random", "--eps", "0.1", "--dims", "qvel", "--episodes", "1",
        "--no-progress", "--db", db,
    )  # fmt: skip
    assert code == 0, err
    assert "random (dims 5-10)" in out
    (params,) = sqlite3.connect(db).execute("SELECT attack_params FROM evaluations").fetchone()
    assert json.loads(params)["dims"] == [5, 6, 7, 8, 9, 10]


def test_table_columns_name_a_partial_threat_and_full_labels_stay():
    import numpy as np

    from acoe.reporting.tables import Results

    specs = ["none", "pgd", "pgd:dims=0+1", "mad:eps_dim=1+1+0+1,steps=3"]
    res = Results(_grid(specs))
    res.scores = {("CartPole-v1", "PPO", sp, 0.1, "policy"): {0: np.array([1.0])} for sp in specs}
    assert [c.label for c in res.columns()] == ["Unperturbed", "PGD", "PGD dims 0+1", "MAD ε/dim"]


def test_grid_specs_refuse_a_feature_name_an_env_does_not_name():
    with pytest.raises(AcoeError, match=r"evaluation.attacks\[1\]: dims 'vx': CartPole-v1 names no features"):
        _grid(["none", "pgd:dims=vx"])
    data = {**GRID, "envs": ["Hopper-v5"], "evaluation": {**GRID["evaluation"], "attacks": ["pgd:dims=qvel+knee"]}}
    from acoe.experiments.spec import parse_spec

    with pytest.raises(AcoeError, match=r"evaluation.attacks\[0\]: unknown feature 'knee'"):
        parse_spec(data, "tiny")
    assert _grid(["pgd:dims=0-2"]).attacks == ["pgd:dims=0-2"]


def test_the_env_wrappers_take_a_partial_threat(agents):
    import gymnasium as gym
    import numpy as np

    from acoe.attacks.wrappers import ObservationAttack

    env = ObservationAttack(gym.make("CartPole-v1"), agents["categorical"].victim(), "pgd", eps=0.3, dims=[1, 3])
    obs, info = env.reset(seed=0)
    moved = 0.0
    for _ in range(5):
        delta = np.abs(obs - info["clean_observation"])
        assert np.all(delta[[0, 2]] == 0) and np.all(delta <= 0.3 + 1e-6)
        moved = max(moved, float(delta[[1, 3]].max()))
        obs, _, _, _, info = env.step(0)
    assert moved > 0
    assert env.attacker.attack.describe()["dims"] == [1, 3]
