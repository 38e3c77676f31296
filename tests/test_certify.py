"""Certified robustness (`acoe.evaluation.certify`, `acoe certify`): hand-computed certificates of linear
policies, soundness against attacks, monotonicity in ε, the results database's certifications
table, the CLI and the grid's `certify:` cells."""

from __future__ import annotations

import json
import sqlite3
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from acoe.core.errors import AcoeError
from acoe.evaluation.certify import Certifier, certify_inputs
from acoe.policy.inputs import PolicyInput
from acoe.policy.victim import Victim


class _BoxEnv(gym.Env):
    """A stand-in env with the given spaces (models are only built, never trained, on it)."""

    def __init__(self, obs_dim: int, action_space):
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, True, False, {}


def _dqn(obs_dim=2, n_actions=3, net_arch=()):
    from stable_baselines3 import DQN

    return DQN(
        "MlpPolicy",
        _BoxEnv(obs_dim, spaces.Discrete(n_actions)),
        policy_kwargs={"net_arch": list(net_arch)},
        device="cpu",
        seed=0,
    )


def _ppo(obs_dim, action_space, pi=()):
    from stable_baselines3 import PPO

    return PPO(
        "MlpPolicy",
        _BoxEnv(obs_dim, action_space),
        policy_kwargs={"net_arch": dict(pi=list(pi), vf=[8])},
        device="cpu",
        seed=0,
        n_steps=8,
        batch_size=8,
    )


def _set_linear(layer: torch.nn.Linear, weight, bias) -> None:
    with torch.no_grad():
        layer.weight.copy_(torch.tensor(weight, dtype=torch.float32))
        layer.bias.copy_(torch.tensor(bias, dtype=torch.float32))


W = [[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]]  # Q(s) = W·s: three actions on a 2-d input


def _hand_margins(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor, eps: float) -> torch.Tensor:
    """The exact minimum over the L∞ ball of Q(a*) − Q(y) for a linear Q: margin − ε‖w_a* − w_y‖₁,
    min over y ≠ a* ``[B]``."""
    q = x @ w.T + b
    a = q.argmax(-1)
    m = q.gather(1, a[:, None]) - q - eps * (w[a][:, None, :] - w[None]).abs().sum(-1)
    return m.masked_fill(torch.nn.functional.one_hot(a, w.shape[0]).bool(), float("inf")).min(-1).values


# -- discrete actions: hand-computed certificates --------------------------------------------
@pytest.mark.parametrize("method", ["ibp", "crown-ibp"])
def test_a_linear_q_is_certified_exactly_when_eps_times_the_weight_gap_is_below_the_margin(method):
    model = _dqn()
    _set_linear(model.policy.q_net.q_net[0], W, [0.0, 0.0, 0.0])
    victim = Victim(model, PolicyInput((2,)))
    # s = (0.5, 0.2): Q = (0.5, 0.2, −0.7), a* = 0; vs action 1 the margin is 0.3 with ‖w0 − w1‖₁ = 2,
    # vs action 2 it is 1.2 with ‖w0 − w2‖₁ = 3: certified iff 2ε < 0.3, i.e. ε < 0.15
    x = torch.tensor([[0.5, 0.2]])
    for eps, margin, ok in [
        (0.0, 0.3, True),
        (0.1, 0.1, True),
        (0.14, 0.02, True),
        (0.16, -0.02, False),
        (0.2, -0.1, False),
    ]:
        (sb,) = certify_inputs(victim, x, eps, method)
        assert sb.actions.tolist() == [0]
        assert sb.margin.item() == pytest.approx(margin, abs=1e-6)
        assert sb.certified.tolist() == [ok]
    # many states: the certificate is the exact one (IBP is exact on a linear network)
    xs = torch.randn(256, 2, generator=torch.Generator().manual_seed(0))
    w = torch.tensor(W)
    for eps, sb in zip([0.0, 0.05, 0.2, 0.5], certify_inputs(victim, xs, [0.0, 0.05, 0.2, 0.5], method)):
        exact = _hand_margins(xs, w, torch.zeros(3), eps)
        assert torch.allclose(sb.margin, exact, atol=1e-5)
        clear = exact.abs() > 1e-4
        assert torch.equal(sb.certified[clear], (exact > 0)[clear])


def test_categorical_ppo_is_certified_on_its_logits():
    model = _ppo(2, spaces.Discrete(3))
    _set_linear(model.policy.action_net, W, [0.1, 0.0, 0.0])
    victim = Victim(model, PolicyInput((2,)))
    assert Certifier(victim).rule == "logits"
    xs = torch.randn(128, 2, generator=torch.Generator().manual_seed(1))
    for eps, sb in zip([0.0, 0.1, 0.3], certify_inputs(victim, xs, [0.0, 0.1, 0.3])):
        exact = _hand_margins(xs, torch.tensor(W), torch.tensor([0.1, 0.0, 0.0]), eps)
        assert torch.allclose(sb.margin, exact, atol=1e-5)
    assert 0 < sb.certified.float().mean() < 1


def test_pixel_policies_get_boxes_in_sb3_units():
    # an image space: SB3 divides by 255 inside the network, the threat model is in [0, 1] pixels
    v = SimpleNamespace(
        pixels=True,
        recurrent=False,
        kind="q",
        decision=True,
        policy=SimpleNamespace(),
        action_space=spaces.Discrete(2),
        device="cpu",
    )
    cert = Certifier.__new__(Certifier)
    cert.victim = v
    from acoe.policy.threat import ThreatModel

    lo, hi = cert.sb3_box(torch.full((1, 3), 0.5), ThreatModel(0.1, low=0.0, high=1.0))
    assert torch.allclose(lo, torch.full((1, 3), 0.4 * 255)) and torch.allclose(hi, torch.full((1, 3), 0.6 * 255))


def test_delta_dqn_certifies_its_acting_rule_soundly_with_the_documented_looseness():
    from acoe.algorithms.cacoe.delta_dqn import DeltaDQNPolicy

    obs, act = spaces.Box(-np.inf, np.inf, (2,), np.float32), spaces.Discrete(3)
    lam = 0.5
    policy = DeltaDQNPolicy(obs, act, lambda _: 1e-3, net_arch=[], robust_lambda=lam, delta_layers=[])
    wq, bq = torch.tensor(W), torch.tensor([0.0, 0.2, 0.0])
    wd, bd = torch.tensor([[0.5, -1.0], [1.0, 0.0], [0.0, 0.5]]), torch.tensor([0.1, 0.0, -0.1])
    _set_linear(policy.q_net.q_net[0], wq.tolist(), bq.tolist())
    _set_linear(policy.delta_net[0], wd.tolist(), bd.tolist())
    model = SimpleNamespace(policy=policy, device=torch.device("cpu"), action_space=act, observation_space=obs)
    victim = Victim(model, PolicyInput((2,)))
    assert Certifier(victim).rule == "q-lambda-delta"
    xs = torch.randn(64, 2, generator=torch.Generator().manual_seed(2))
    eps = 0.1
    (sb,) = certify_inputs(victim, xs, eps)
    s = xs @ (wq - lam * wd).T + (bq - lam * bd)  # the acting scores
    a = s.argmax(-1)
    assert torch.equal(sb.actions, a)
    # the heads are bounded apart over the (exact) feature box: the radius term is
    # ε(‖ΔW_Q‖₁ + λ‖ΔW_δ‖₁), never below the exact ε‖ΔW_Q − λΔW_δ‖₁
    dq, dd = wq[a][:, None] - wq[None], wd[a][:, None] - wd[None]
    gap = s.gather(1, a[:, None]) - s
    hand = gap - eps * (dq.abs().sum(-1) + lam * dd.abs().sum(-1))
    exact = gap - eps * (dq - lam * dd).abs().sum(-1)
    own = torch.nn.functional.one_hot(a, 3).bool()
    hand, exact = (
        hand.masked_fill(own, float("inf")).min(-1).values,
        exact.masked_fill(own, float("inf")).min(-1).values,
    )
    assert torch.allclose(sb.margin, hand, atol=1e-5)
    assert (sb.margin <= exact + 1e-6).all() and (sb.margin < exact - 1e-3).any()


def _random_mlp_dqn(seed=0):
    model = _dqn(obs_dim=4, n_actions=3, net_arch=(16, 16))
    torch.manual_seed(seed)
    for p in model.policy.q_net.parameters():
        torch.nn.init.normal_(p, std=0.8)
    return model


def test_at_eps_zero_every_state_with_a_unique_argmax_is_certified():
    victim = Victim(_random_mlp_dqn(), PolicyInput((4,)))
    xs = torch.randn(512, 4, generator=torch.Generator().manual_seed(3))
    q = victim.q(xs).detach()
    top2 = q.topk(2, -1).values
    unique = (top2[:, 0] - top2[:, 1]) > 1e-4
    for method in ("ibp", "crown-ibp"):
        (sb,) = certify_inputs(victim, xs, 0.0, method)
        assert sb.certified[unique].all()
        assert torch.allclose(sb.margin, top2[:, 0] - top2[:, 1], atol=1e-4)


@pytest.mark.parametrize("delta", [False, True])
def test_certified_sets_shrink_as_eps_grows(delta):
    model = _random_mlp_dqn(seed=4)
    if delta:
        from acoe.algorithms.cacoe.delta_dqn import DeltaDQNPolicy

        obs, act = model.observation_space, model.action_space
        policy = DeltaDQNPolicy(obs, act, lambda _: 1e-3, net_arch=[16, 16], robust_lambda=0.3, delta_layers=[8])
        model = SimpleNamespace(policy=policy, device=torch.device("cpu"), action_space=act, observation_space=obs)
    victim = Victim(model, PolicyInput((4,), low=-2.0, high=2.0))
    xs = torch.rand(400, 4, generator=torch.Generator().manual_seed(5)) * 4 - 2
    grid = [0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.3]
    results = certify_inputs(victim, xs, grid)
    rates = [sb.certified.float().mean().item() for sb in results]
    assert rates[0] > 0.9 and rates[-1] < rates[0]
    for small, big in zip(results, results[1:]):
        assert not (big.certified & ~small.certified).any()  # certified at ε' > ε ⇒ certified at ε
        assert (big.margin <= small.margin + 1e-6).all()


def test_no_attack_changes_a_certified_action():
    from acoe.attacks import make_attack

    victim = Victim(_random_mlp_dqn(seed=6), PolicyInput((4,)))
    xs = torch.randn(256, 4, generator=torch.Generator().manual_seed(7))
    eps = 0.05
    (sb,) = certify_inputs(victim, xs, eps)
    assert 0.2 < sb.certified.float().mean() < 1
    changed = torch.zeros(len(xs), dtype=torch.bool)
    for spec in ("pgd", "pgd-action", "fgsm", "random"):
        x_adv = make_attack(spec, victim.threat(eps), seed=0)(victim, xs)
        changed |= victim.act(x_adv) != sb.actions
    assert changed.any()  # the attacks do work on this policy ...
    assert not (changed & sb.certified).any()  # ... but never on a certified state


# -- continuous actions -----------------------------------------------------------------------
def test_a_linear_gaussian_mean_has_the_hand_computed_width_and_kl_bound():
    model = _ppo(3, spaces.Box(-1.0, 1.0, (2,), np.float32))
    w = torch.tensor([[1.0, -2.0, 0.5], [0.0, 1.0, 1.0]])
    _set_linear(model.policy.action_net, w.tolist(), [0.0, 0.3])
    with torch.no_grad():
        model.policy.log_std.copy_(torch.tensor([0.0, np.log(0.5)]))
    victim = Victim(model, PolicyInput((3,)))
    xs = torch.randn(32, 3, generator=torch.Generator().manual_seed(8))
    for eps, sb in zip([0.0, 0.1, 0.2], certify_inputs(victim, xs, [0.0, 0.1, 0.2])):
        # μ_i ranges over μ_i(s) ± ε‖w_i‖₁: width 2ε·(3.5, 2); KL ≤ Σ (ε‖w_i‖₁)² / (2σ_i²)
        assert torch.allclose(sb.width, torch.tensor([[7.0 * eps, 4.0 * eps]]).expand(32, 2), atol=1e-5)
        kl = (3.5 * eps) ** 2 / 2 + (2.0 * eps) ** 2 / (2 * 0.25)
        assert torch.allclose(sb.kl, torch.full((32,), kl), atol=1e-5, rtol=1e-5)
        if eps == 0.0:
            assert sb.kl.abs().max() < 1e-10


def test_the_kl_bound_is_above_the_kl_an_attack_reaches():
    from acoe.attacks import make_attack
    from acoe.policy.distributions import kl

    model = _ppo(3, spaces.Box(-2.0, 2.0, (1,), np.float32), pi=(16, 16))
    torch.manual_seed(9)
    for p in [*model.policy.mlp_extractor.policy_net.parameters(), *model.policy.action_net.parameters()]:
        torch.nn.init.normal_(p, std=0.7)
    with torch.no_grad():
        model.policy.log_std.fill_(np.log(0.1))
    victim = Victim(model, PolicyInput((3,), low=-3.0, high=3.0))
    xs = torch.rand(64, 3, generator=torch.Generator().manual_seed(10)) * 4 - 2
    for method in ("ibp", "crown-ibp"):
        for eps in (0.05, 0.2):
            (sb,) = certify_inputs(victim, xs, eps, method)
            reached = torch.zeros(len(xs))
            for spec in ("mad", "pgd-action", "random"):
                x_adv = make_attack(spec, victim.threat(eps), seed=1)(victim, xs)
                reached = torch.maximum(reached, kl(victim.dist(xs), victim.dist(x_adv)).detach())
            assert (reached > 1e-4).all()
            assert (reached <= sb.kl * (1 + 1e-4) + 1e-7).all()
    ibp, crown = certify_inputs(victim, xs, 0.2, "ibp")[0], certify_inputs(victim, xs, 0.2, "crown-ibp")[0]
    assert (crown.kl <= ibp.kl * (1 + 1e-5)).all() and (crown.width <= ibp.width + 1e-6).all()


# -- refusals -----------------------------------------------------------------------------------
def test_unsupported_policies_are_one_line_errors():
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import SAC

    from acoe.policy.recurrent import RecurrentVictim
    from acoe.policy.victim import ActorQVictim

    env = _BoxEnv(3, spaces.Box(-1.0, 1.0, (1,), np.float32))
    lstm = RecurrentVictim(RecurrentPPO("MlpLstmPolicy", env, n_steps=8, batch_size=8, device="cpu"), PolicyInput((3,)))
    with pytest.raises(AcoeError, match="recurrent \\(LSTM\\)"):
        Certifier(lstm)
    sac = ActorQVictim(SAC("MlpPolicy", env, device="cpu", buffer_size=10), PolicyInput((3,)))
    with pytest.raises(AcoeError, match="SACPolicy") as err:
        Certifier(sac)
    assert "\n" not in str(err.value)
    with pytest.raises(AcoeError, match="unknown bound method"):
        Certifier(Victim(_dqn(), PolicyInput((2,))), "lp")


# -- the results database -----------------------------------------------------------------------
META = {
    "uid": "run-a",
    "name": "a",
    "env": "CartPole-v1",
    "family": "classic",
    "algo": "dqn",
    "seed": 0,
    "steps": 100,
    "steps_done": 100,
    "status": "finished",
}
ROW = dict(eps=0.01, bound="ibp", episodes=5, seed=0, kind="discrete", states=100, acr=0.75, wall_time=1.5)


def test_a_version_3_database_gains_certifications_keeping_its_rows(tmp_path):
    from acoe.envs.episodes import Episode
    from acoe.runs.store import MIGRATIONS, SCHEMA_VERSION, ResultsDB

    path = tmp_path / "v3.db"
    conn = sqlite3.connect(path)
    conn.executescript(MIGRATIONS[1] + MIGRATIONS[2] + MIGRATIONS[3])
    conn.execute(
        "INSERT INTO runs (uid, name, path, env, algo, seed, steps, status, created_at, updated_at) "
        "VALUES ('run-a', 'a', '/x', 'CartPole-v1', 'dqn', 0, 100, 'finished', 0, 0)"
    )
    conn.execute(
        "INSERT INTO evaluations (run_uid, attack, eps, seed, episodes, deterministic, mean_return, "
        "std_return, mean_length, created_at, eps_units) VALUES ('run-a', 'pgd', 0.1, 0, 1, 1, 5.0, 0.0, "
        "10, 0, 'raw')"
    )
    conn.execute("PRAGMA user_version = 3")
    conn.commit()
    conn.close()
    with ResultsDB(path) as db:
        assert db.schema_version == SCHEMA_VERSION == 7
        (old,) = db.evaluations()
        assert (old["eps_units"], old["mean_return"]) == ("raw", 5.0)
        assert db.certifications() == []
        db.add_evaluation("run-a", [Episode(1.0, 2)], seed=0)
        cid = db.add_certification("run-a", **ROW)
        assert [r["id"] for r in db.certifications("run-a")] == [cid]


def test_certifications_are_upserted_on_their_key(tmp_path):
    from acoe.runs.store import ResultsDB

    with ResultsDB(tmp_path / "r.db") as db:
        db.upsert_run(META, tmp_path, {})
        first = db.add_certification("run-a", **ROW, extras={"rule": "q"})
        again = db.add_certification("run-a", **{**ROW, "acr": 0.5, "states": 120})
        other = db.add_certification("run-a", **{**ROW, "bound": "crown-ibp"})
        raw = db.add_certification("run-a", **{**ROW, "eps_units": "raw"})
        rows = db.certifications("run-a")
        assert first == again and len({first, other, raw}) == 3 and len(rows) == 3
        row = next(r for r in rows if r["id"] == first)
        assert (row["acr"], row["states"], row["kl_mean"], json.loads(row["extras"])) == (0.5, 120, None, {})
        cont = db.add_certification(
            "run-a",
            **{
                **ROW,
                "kind": "continuous",
                "acr": None,
                "seed": 1,
                "width_mean": 0.1,
                "width_max": 0.3,
                "kl_mean": 0.01,
                "kl_max": 0.05,
            },
        )
        assert tuple(
            db.conn.execute("SELECT kind, acr, kl_max FROM certifications WHERE id = ?", (cont,)).fetchone()
        ) == ("continuous", None, 0.05)


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"acr": None}, "needs a finite, non-negative acr"),
        ({"acr": 1.5}, "in \\[0, 1\\]"),
        ({"kl_mean": 0.1}, "has no kl_mean"),
        ({"kind": "continuous"}, "a continuous certification has no acr"),
        ({"kind": "continuous", "acr": None}, "continuous certification needs a finite, non-negative width_mean"),
        ({"bound": "lp"}, "unknown bound method"),
        ({"eps": -0.1}, "non-negative"),
        ({"eps_units": "pixels"}, "unknown ε units"),
        ({"states": 0}, "at least one episode and one state"),
    ],
)
def test_bad_certifications_write_nothing(tmp_path, bad, message):
    from acoe.runs.store import ResultsDB

    with ResultsDB(tmp_path / "r.db") as db:
        db.upsert_run(META, tmp_path, {})
        with pytest.raises(AcoeError, match=message):
            db.add_certifications("run-a", [ROW, {**ROW, "eps": 0.05, **bad}])  # the good one is not kept either
        with pytest.raises(AcoeError, match="not in the results database"):
            db.add_certification("nope", **ROW)
        assert db.certifications() == []


def test_a_retried_certify_cell_replaces_its_rows(tmp_path):
    from acoe.runs.store import ResultsDB

    with ResultsDB(tmp_path / "r.db") as db:
        db.upsert_run(META, tmp_path, {})
        db.register_cells("g", [("certify-1", "certify", {})])
        rows = [{**ROW, "run_uid": "run-a"}, {**ROW, "eps": 0.05, "acr": 0.25, "run_uid": "run-a"}]
        db.finish_cell("certify-1", run_uid="run-a", certifications=rows)
        db.finish_cell("certify-1", run_uid="run-a", certifications=rows[1:])
        got = [(r["eps"], r["acr"], r["cell_key"]) for r in db.certifications()]
        assert got == [(0.05, 0.25, "certify-1")] and db.cell("certify-1")["status"] == "done"


# -- end to end ---------------------------------------------------------------------------------
def test_certify_cli_on_a_tiny_cartpole_dqn(cli, tmp_path):
    from acoe.runs.agent import load
    from acoe.runs.store import ResultsDB

    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "dqn",
        "--steps",
        "300",
        "--seed",
        "0",
        "--out",
        "dqn",
        "--set",
        "learning_starts=100",
        "--set",
        "train_freq=50",
        "--set",
        "gradient_steps=5",
        "--set",
        "net_arch=[32,32]",
        "--no-progress",
    )
    assert code == 0, err
    code, out, err = cli("certify", "dqn", "--eps", "0,0.02,0.5", "--episodes", "4", "--seed", "1", "--n-envs", "2")
    assert code == 0, err
    assert "ACR" in out and "stored 3 certification(s)" in out
    agent = load("dqn", device="cpu")
    lengths = agent.evaluate(4, seed=1).lengths
    # the observe hook sees every kept step, batched per env step, and changes nothing
    seen = []
    hooked = agent.evaluate(4, seed=1, n_envs=3, observe=lambda obs, active: seen.append((obs.copy(), active.copy())))
    assert hooked.lengths.tolist() == lengths.tolist()
    assert sum(int(a.sum()) for _, a in seen) == int(lengths.sum())
    assert all(o.shape == (3, 4) and a.shape == (3,) for o, a in seen)
    with ResultsDB(tmp_path / "acoe.db") as db:
        rows = db.certifications()
        run = db.runs()[0]
    assert [r["eps"] for r in rows] == [0.0, 0.02, 0.5]
    assert all(
        (r["run_uid"], r["kind"], r["bound"], r["episodes"], r["seed"], r["eps_units"])
        == (run["uid"], "discrete", "ibp", 4, 1, "policy")
        for r in rows
    )
    assert {r["states"] for r in rows} == {int(lengths.sum())}  # the states of acoe evaluate's episodes
    acr = [r["acr"] for r in rows]
    assert acr[0] == pytest.approx(1.0) and acr[0] >= acr[1] >= acr[2] and acr[2] < 1
    assert all(r["kl_mean"] is None and r["wall_time"] > 0 for r in rows)
    # again: the same rows are updated, not duplicated
    assert cli("certify", "dqn", "--eps", "0.02", "--episodes", "4", "--seed", "1")[0] == 0
    with ResultsDB(tmp_path / "acoe.db") as db:
        assert len(db.certifications()) == 3


def test_certify_cli_on_a_tiny_pendulum_ppo(cli, tmp_path):
    from acoe.runs.store import ResultsDB

    code, _, err = cli(
        "train",
        "--env",
        "Pendulum-v1",
        "--algo",
        "ppo",
        "--steps",
        "300",
        "--seed",
        "0",
        "--out",
        "ppo",
        "--set",
        "n_steps=64",
        "--set",
        "n_envs=2",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=2",
        "--no-progress",
    )
    assert code == 0, err
    code, out, err = cli(
        "certify", "ppo", "--eps", "0.01,0.1", "--episodes", "1", "--bound", "crown-ibp", "--eps-units", "raw"
    )
    assert code == 0, err
    assert "KL bound mean" in out and "crown-ibp" in out
    with ResultsDB(tmp_path / "acoe.db") as db:
        small, big = db.certifications()
    for r in (small, big):
        assert (r["kind"], r["states"], r["eps_units"], r["acr"]) == ("continuous", 200, "raw", None)
        assert 0 < r["width_mean"] <= r["width_max"] and 0 < r["kl_mean"] <= r["kl_max"]
    assert small["kl_mean"] < big["kl_mean"] and small["width_mean"] < big["width_mean"]


def test_certify_cli_refuses_bad_input_before_any_work(cli, tmp_path):
    from stable_baselines3 import SAC

    code, _, err = cli("certify", tmp_path / "missing", "--eps", "0.1")
    assert code == 2 and "run directory not found" in err and err.count("\n") == 1
    for args, message in [
        (["--eps", "-1"], "non-negative"),
        (["--eps", "x"], "comma-separated"),
        (["--eps", "0.1", "--bound", "lp"], "unknown bound method"),
        (["--eps", "0.1", "--eps-units", "pixels"], "unknown ε units"),
        (["--eps", "0.1", "--episodes", "0"], "positive"),
    ]:
        code, _, err = cli("certify", tmp_path / "missing", *args)  # checked before the run is read
        assert code == 2 and message in err and err.count("\n") == 1, (args, err)
    sac = SAC("MlpPolicy", "Pendulum-v1", device="cpu", buffer_size=10)
    sac.num_timesteps = 10  # import refuses a policy saved before any training
    sac.save(tmp_path / "sac.zip")
    assert cli("import", "--env", "Pendulum-v1", "--model", tmp_path / "sac.zip", "--out", "sac")[0] == 0
    code, _, err = cli("certify", "sac", "--eps", "0.1")
    assert code == 2 and "does not support SACPolicy" in err and err.count("\n") == 1
    assert not (tmp_path / "acoe.db").exists() or _no_certifications(tmp_path / "acoe.db")


def _no_certifications(path) -> bool:
    from acoe.runs.store import ResultsDB

    with ResultsDB(path) as db:
        return db.certifications() == []


TINY = """
version: 1
name: tinycert
envs: [CartPole-v1]
methods:
  - {name: DQN, algo: dqn, set: {learning_starts: 100, train_freq: 50, gradient_steps: 5, net_arch: [32, 32]}}
seeds: 1
steps: 300
evaluation: {episodes: 3, attacks: [none], certify: [0.01, 0.5]}
"""


def test_a_grid_certifies_its_runs_and_reports_acr_columns(tmp_path):
    from acoe.experiments import load_spec, run_grid
    from acoe.experiments.cells import build_cells
    from acoe.reporting.report import write_report
    from acoe.reporting.tables import collect, results_table
    from acoe.runs.store import ResultsDB

    (tmp_path / "tiny.yaml").write_text(TINY)
    spec = load_spec(tmp_path / "tiny.yaml")
    assert (spec.certify, spec.certify_bound) == ([0.01, 0.5], "ibp")
    cells = build_cells(spec, tmp_path / "out")
    certs = [c for c in cells if c["kind"] == "certify"]
    assert len(certs) == 1 and certs[0]["eps"] == [0.01, 0.5] and certs[0]["train"] == cells[0]["key"]
    without = load_spec(tmp_path / "tiny.yaml")
    without.certify = []
    assert [c["key"] for c in build_cells(without, tmp_path / "out")] == [c["key"] for c in cells[:-1]]
    outcome = run_grid(spec, tmp_path / "acoe.db", out_root=tmp_path / "out", progress=False, log=lambda _: None)
    assert outcome.done == 3 and not outcome.failed
    with ResultsDB(tmp_path / "acoe.db") as db:
        rows = db.certifications()
    assert [(r["eps"], r["cell_key"]) for r in rows] == [(0.01, certs[0]["key"]), (0.5, certs[0]["key"])]
    res = collect(spec, tmp_path / "acoe.db", tmp_path / "out")
    cols, table = results_table(res)
    assert [c.label for c in cols] == ["Unperturbed", "ACR ε 0.01", "ACR ε 0.5"]
    ((name, cellrow),) = table
    assert name == "DQN" and [c.text for c in cellrow[1:]] == [f"{r['acr']:.2f}" for r in rows]
    paths = write_report(res, tmp_path / "report")
    assert "ACR ε 0.01" in (tmp_path / "report" / "results.md").read_text()
    assert "ACR: fraction of the clean evaluation states" in paths["pages"][1].read_text()
    # rerun: nothing left to do
    assert (
        run_grid(spec, tmp_path / "acoe.db", out_root=tmp_path / "out", progress=False, log=lambda _: None).skipped == 3
    )


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"certify": "0.1"}, "evaluation.certify: expected a list"),
        ({"certify": [0.1, -1]}, "evaluation.certify\\[1\\]"),
        ({"certify_bound": "lp"}, "certify_bound: use ibp or crown-ibp"),
    ],
)
def test_bad_certify_entries_in_a_grid_spec_name_their_path(bad, message):
    import yaml

    from acoe.experiments.spec import parse_spec

    data = yaml.safe_load(TINY)
    data["evaluation"].update(bad)
    with pytest.raises(AcoeError, match=message):
        parse_spec(data, "tiny")


def test_certification_columns_follow_each_env_and_bold_the_better_end():
    import yaml

    from acoe.experiments.spec import parse_spec
    from acoe.reporting.tables import Results, results_table, to_latex

    data = yaml.safe_load(TINY)
    data["envs"] = ["CartPole-v1", "Pendulum-v1"]
    data["methods"] = [{"name": "A", "algo": "ppo"}, {"name": "B", "algo": "ppo"}]
    data["seeds"] = 2
    res = Results(parse_spec(data, "tiny"))
    for env in ("CartPole-v1", "Pendulum-v1"):
        res.scores[(env, "A", "none", 0.0, "policy")] = {0: np.array([1.0])}
    res.certs[("CartPole-v1", "A", "acr", "ibp", 0.01, "policy")] = {0: 0.5, 1: 0.7}
    res.certs[("CartPole-v1", "B", "acr", "ibp", 0.01, "policy")] = {0: 0.9}
    res.certs[("Pendulum-v1", "A", "kl_bound", "ibp", 0.1, "raw")] = {0: 2e-3, 1: 4e-3}
    res.certs[("Pendulum-v1", "B", "kl_bound", "crown-ibp", 0.1, "raw")] = {0: 1e-3}
    res.certs[("Pendulum-v1", "B", "kl_bound", "ibp", 0.1, "raw")] = {0: 1e-3, 1: 1e-3}
    cols, rows = results_table(res)
    assert [(c.env, c.label) for c in cols] == [
        ("CartPole-v1", "Unperturbed"),
        ("CartPole-v1", "ACR ε 0.01"),
        ("Pendulum-v1", "Unperturbed"),
        ("Pendulum-v1", "KL bound ε 0.1 (raw) CROWN-IBP"),
        ("Pendulum-v1", "KL bound ε 0.1 (raw)"),
    ]
    (_, a), (_, b) = rows
    assert (a[1].text, a[1].bold, b[1].text, b[1].bold) == ("0.60 ± 0.10", False, "0.90 (1/2)", True)  # ACR: higher
    assert (a[4].text, a[4].bold, b[4].text, b[4].bold) == ("0.003 ± 0.001", False, "0.001 ± 0", True)  # KL: lower
    assert b[3].text == "0.001 (1/2)" and a[3].text == "n/a"
    assert r"\multicolumn{2}{c}{CartPole-v1}" in to_latex(res) and r"\multicolumn{3}{c}{Pendulum-v1}" in to_latex(res)


def test_a_policy_class_declares_its_certification_rule():
    """Certification reads the rule from the policy class (no test of private classes): a class
    that acts otherwise than the one that declared the rule has none."""
    from stable_baselines3.dqn.policies import DQNPolicy

    from acoe.algorithms.cacoe.delta_dqn import DeltaDQNPolicy
    from acoe.algorithms.carrl import CertifiedActorCriticPolicy, CertifiedDQNPolicy
    from acoe.evaluation.certify import declared_rule

    class Acts(DeltaDQNPolicy):
        def action_scores(self, obs):
            return super().action_scores(obs) * 2

    class Declares(Acts):
        certification_rule = "my-rule"

    def bare(cls):
        return object.__new__(cls)  # the rule is a property of the class; nothing is built

    assert declared_rule(bare(CertifiedDQNPolicy)) == declared_rule(bare(CertifiedActorCriticPolicy)) == "carrl"
    assert declared_rule(bare(DeltaDQNPolicy)) == "q-lambda-delta"
    assert declared_rule(bare(DQNPolicy)) is None
    assert declared_rule(bare(Acts)) is None
    assert declared_rule(bare(Declares)) == "my-rule"


def test_certify_and_store_keeps_full_certificates_and_shows_partial_ones(cartpole_run, tmp_path):
    """`acoe certify`'s library call: a full threat's certifications are stored (ids), a partial
    one's are returned but never written (the table has no column for a mask)."""
    import acoe
    from acoe.evaluation.stored import certify_and_store

    assert acoe.certify_run is certify_and_store  # the package face's name for it
    db = tmp_path / "c.db"
    full = certify_and_store(cartpole_run, [0.01, 0.05], 2, db=db)
    assert full.partial == {} and full.db_path == db and all(isinstance(i, int) for i in full.ids)
    part = certify_and_store(cartpole_run, [0.01], 2, db=db, dims="0-1")
    assert part.partial and part.ids == [None] and part.db_path is None
    assert part.results[0].acr >= full.results[0].acr  # the masked box is the smaller one
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT COUNT(*) FROM certifications").fetchone() == (2,)
    with pytest.raises(AcoeError, match="--episodes must be positive"):
        certify_and_store(cartpole_run, [0.01], 0, db=db)
