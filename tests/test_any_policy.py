"""Robustness for any policy: `acoe.victim_from`, the attack wrappers, `acoe.evaluate_under_attack`.

The reference is acoe's own SB3 victim: a plain PyTorch module holding the weights of an SB3
policy trained here must give the same distributions and, seed for seed, the same attacks bit
for bit.
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn as nn

import acoe
from acoe.attacks import make_attack
from acoe.attacks.wrappers import ObservationAttack, VecObservationAttack, VectorObservationAttack, victim_attacks
from acoe.core.errors import AcoeError
from acoe.envs.factory import policy_input_bounds
from acoe.policy.victim import Victim
from acoe.runs.store import ResultsDB


def _train(algo_cls, env_id, steps, **kw):
    model = algo_cls("MlpPolicy", gym.make(env_id), seed=0, device="cpu", **kw)
    model.learn(steps)
    return model


@pytest.fixture(scope="module")
def ppo_cartpole():
    from stable_baselines3 import PPO

    return _train(PPO, "CartPole-v1", 256, n_steps=128, batch_size=64, n_epochs=2)


@pytest.fixture(scope="module")
def ppo_pendulum():
    from stable_baselines3 import PPO

    return _train(PPO, "Pendulum-v1", 256, n_steps=128, batch_size=64, n_epochs=2)


@pytest.fixture(scope="module")
def dqn_cartpole():
    from stable_baselines3 import DQN

    return _train(DQN, "CartPole-v1", 300, learning_starts=100, train_freq=4, buffer_size=1000)


def _mlp(*modules) -> nn.Sequential:
    """A plain torch module: copies of the given SB3 layers, in order (no SB3 code runs in it)."""
    layers = [nn.Flatten()]
    for m in modules:
        layers += [copy.deepcopy(layer) for layer in (m if isinstance(m, nn.Sequential) else [m])]
    return nn.Sequential(*layers)


class GaussianActor(nn.Module):
    """(mean, log σ) of an SB3 PPO Gaussian policy, from copies of its weights."""

    def __init__(self, policy):
        super().__init__()
        self.mean = _mlp(policy.mlp_extractor.policy_net, policy.action_net)
        self.log_std = nn.Parameter(policy.log_std.detach().clone())

    def forward(self, x):
        return self.mean(x), self.log_std


def _plain(model):
    """(acoe's SB3 victim, the victim of a plain module holding the same weights)."""
    env = model.env
    p = model.policy
    if hasattr(p, "q_net"):
        plain = acoe.victim_from(_mlp(p.q_net.q_net), env.observation_space, env.action_space, kind="q")
    else:
        critic = _mlp(p.mlp_extractor.value_net, p.value_net)
        if isinstance(env.action_space, gym.spaces.Discrete):
            actor, kind = _mlp(p.mlp_extractor.policy_net, p.action_net), "categorical"
        else:
            actor, kind = GaussianActor(p), "gaussian"
        plain = acoe.victim_from(actor, env.observation_space, env.action_space, kind=kind, value=critic)
    # acoe's victim of this policy reads the same input: the env's finite bounds (policy_input_bounds)
    low, high = policy_input_bounds("CartPole-v1" if plain.kind != "gaussian" else "Pendulum-v1", False)
    return Victim(model, low=low, high=high), plain


def _inputs(space, n=24, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(space.low, -3.0), np.minimum(space.high, 3.0)
    return torch.as_tensor(rng.uniform(lo, hi, size=(n, *space.shape)).astype(np.float32))


@pytest.mark.parametrize("fixture", ["ppo_cartpole", "ppo_pendulum", "dqn_cartpole"])
def test_a_plain_module_with_sb3_weights_is_the_sb3_victim_bit_for_bit(fixture, request):
    model = request.getfixturevalue(fixture)
    ref, plain = _plain(model)
    x = _inputs(model.observation_space)
    d_ref, d_plain = ref.dist(x), plain.dist(x)
    for a, b in ((d_ref.logits, d_plain.logits), (d_ref.mean, d_plain.mean), (d_ref.log_std, d_plain.log_std)):
        assert (a is None) == (b is None) and (a is None or torch.equal(a, b))
    assert torch.equal(ref.value(x), plain.value(x))
    assert torch.equal(ref.act(x), plain.act(x))
    assert plain.kind == ref.kind and plain.has_value == ref.has_value and plain.has_q == ref.has_q
    checked = 0
    for spec in victim_attacks():
        attack_ref = make_attack(spec, ref.threat(0.1), seed=5)
        try:
            attack_ref.check(ref)
        except AcoeError:  # not defined for this kind of victim: refused alike
            with pytest.raises(AcoeError):
                make_attack(spec, plain.threat(0.1), seed=5).check(plain)
            continue
        attack_plain = make_attack(spec, plain.threat(0.1), seed=5)
        attack_plain.check(plain)
        assert torch.equal(attack_ref(ref, x), attack_plain(plain, x)), spec
        checked += 1
    assert checked >= 6


def test_evaluate_under_attack_gives_the_sb3_victims_episodes_and_stores_them(ppo_cartpole, tmp_path):
    ref, plain = _plain(ppo_cartpole)
    kw = dict(attacks=["none", "mad", "worst:members=random+pgd"], episodes=2, eps=0.2, n_envs=2)
    a = acoe.evaluate_under_attack(ref, "CartPole-v1", seeds=[0, 1, 2], db=tmp_path / "r.db", name="mine", **kw)
    b = acoe.evaluate_under_attack(plain, "CartPole-v1", seeds=[0, 1, 2], **kw)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "evaluation_id"} for r in rows]  # noqa: E731
    assert strip(a["rows"]) == strip(b["rows"])
    assert [r["attack"] for r in a["rows"][:5]] == ["none", "mad", "random", "pgd", "worst"]
    worst = [r for r in a["rows"] if r["attack"] == "worst"]
    members = {(r["attack"], r["seed"]): r["returns"] for r in a["rows"]}
    for r in worst:  # per episode, the lower of the members' returns
        assert r["returns"] == list(np.minimum(members[("random", r["seed"])], members[("pgd", r["seed"])]))
    mad = next(s for s in a["runs"] if s["attack"] == "mad")
    scores = [r["mean_return"] for r in a["rows"] if r["attack"] == "mad"]
    assert mad["runs"] == 3 and mad["iqm"] == pytest.approx(np.mean(scores)) and mad["iqm_ci"] is not None
    with ResultsDB(tmp_path / "r.db") as db:
        assert sorted(r["uid"] for r in db.runs()) == ["mine_s0", "mine_s1", "mine_s2"]
        evals = db.evaluations("mine_s1")
        assert [e["attack"] for e in evals] == ["none", "mad", "random", "pgd", "worst"]
        assert [e["mean_return"] for e in evals] == [r["mean_return"] for r in a["rows"] if r["seed"] == 1]
    # one seed: rows only
    assert acoe.evaluate_under_attack(plain, "CartPole-v1", seeds=[0], **kw)["runs"] == []


# -- the wrappers ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cartpole_victim():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 32), nn.Tanh(), nn.Linear(32, 2))
    env = gym.make("CartPole-v1")
    return acoe.victim_from(net, env.observation_space, env.action_space, kind="categorical")


@pytest.fixture(scope="module")
def pendulum_victim():
    torch.manual_seed(1)
    net = nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Linear(16, 1))
    env = gym.make("Pendulum-v1")
    stats = (np.zeros(3), np.array([0.25, 0.25, 4.0]), 5.0)
    return acoe.victim_from(net, env.observation_space, env.action_space, kind="deterministic", normalizer=stats)


def _roll(kind, victim, env_id, steps=40, reset_seed=3, **kw):
    """(attacked, clean) observations ``[steps + 1, n, *obs]`` of a wrapped env under fixed actions."""
    rng = np.random.default_rng(0)
    if kind == "gym":
        env = ObservationAttack(gym.make(env_id), victim, **kw)
        obs, info = env.reset(seed=reset_seed)
        seen, clean = [obs[None]], [info["clean_observation"][None]]
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(_action(env, rng))
            seen.append(obs[None]), clean.append(info["clean_observation"][None])
            if term or trunc:
                obs, info = env.reset()
                seen.append(obs[None]), clean.append(info["clean_observation"][None])
        return np.stack(seen), np.stack(clean), env
    if kind == "vector":
        env = VectorObservationAttack(gym.make_vec(env_id, 3), victim, **kw)
        obs, info = env.reset(seed=reset_seed)
        seen, clean = [obs], [info["clean_observation"]]
        for _ in range(steps):
            obs, _, _, _, info = env.step(np.stack([_action(env, rng, single=True) for _ in range(3)]))
            seen.append(obs), clean.append(info["clean_observation"])
        return np.stack(seen), np.stack(clean), env
    from stable_baselines3.common.env_util import make_vec_env

    env = VecObservationAttack(make_vec_env(env_id, 3), victim, **kw)
    env.seed(reset_seed)
    env.reset()  # (SB3's reset returns no infos: the steps' observations are compared)
    seen, clean = [], []
    for _ in range(steps):
        obs, _, _, infos = env.step(np.stack([_action(env, rng, single=True) for _ in range(3)]))
        seen.append(obs), clean.append(np.stack([i["clean_observation"] for i in infos]))
    return np.stack(seen), np.stack(clean), env


def _action(env, rng, single=False):
    space = getattr(env, "single_action_space", env.action_space) if single else env.action_space
    if isinstance(space, gym.spaces.Discrete):
        return int(rng.integers(space.n))
    return rng.uniform(space.low, space.high).astype(space.dtype)


@pytest.mark.parametrize("kind", ["gym", "vector", "sb3"])
@pytest.mark.parametrize("attack", ["pgd", "mad", "random", "timed:budget=3"])
def test_wrapped_observations_stay_in_the_ball_and_the_bounds(kind, attack, cartpole_victim):
    seen, clean, env = _roll(kind, cartpole_victim, "CartPole-v1", attack=attack, eps=0.05)
    delta = np.abs(seen - clean)
    assert delta.max() <= 0.05 + 1e-6 and delta.max() > 0.01
    space = env.observation_space
    low = getattr(env, "single_observation_space", space).low
    high = getattr(env, "single_observation_space", space).high
    assert np.all(seen >= low - 1e-6) and np.all(seen <= high + 1e-6)
    if attack.startswith("timed"):  # within its budget: 3 steps per episode and env
        assert (delta.reshape(len(delta), -1, 4).max(-1) > 0).sum() <= 3 * 3 * 3


@pytest.mark.parametrize("kind", ["gym", "vector", "sb3"])
@pytest.mark.parametrize("norm, order", [("l2", 2), ("l1", 1)])
@pytest.mark.parametrize("attack", ["pgd", "mad", "random"])
def test_wrapped_observations_stay_in_each_norms_ball(kind, norm, order, attack, cartpole_victim):
    seen, clean, _ = _roll(kind, cartpole_victim, "CartPole-v1", steps=20, attack=attack, eps=0.05, norm=norm)
    size = np.linalg.norm((seen - clean).reshape(-1, 4), ord=order, axis=1)
    assert size.max() <= 0.05 * (1 + 1e-5) and size.max() > 0.01
    same, _, _ = _roll(kind, cartpole_victim, "CartPole-v1", steps=20, attack=f"{attack}:norm={norm}", eps=0.05)
    assert np.array_equal(same, seen)  # the keyword and the spec's own norm are one ball
    with pytest.raises(AcoeError, match="norm"):
        _roll(kind, cartpole_victim, "CartPole-v1", steps=1, attack=attack, eps=0.05, norm="l3")


@pytest.mark.parametrize("kind", ["gym", "vector", "sb3"])
def test_raw_units_with_a_normalizer_scale_the_ball(kind, pendulum_victim):
    scale = 1 / np.sqrt(np.array([0.25, 0.25, 4.0]) + 1e-8)
    seen, clean, _ = _roll(kind, pendulum_victim, "Pendulum-v1", steps=20, attack="pgd-action", eps=0.1, units="raw")
    delta = np.abs(seen - clean).reshape(-1, 3)
    assert np.all(delta <= 0.1 * scale + 1e-5) and np.all(delta.max(0) > 0.05 * scale)
    assert np.all(np.abs(seen) <= 5.0 + 1e-6)


@pytest.mark.parametrize("kind", ["gym", "vector", "sb3"])
def test_eps_zero_is_the_identity_bit_for_bit(kind, cartpole_victim):
    seen, clean, _ = _roll(kind, cartpole_victim, "CartPole-v1", attack="pgd", eps=0.0)
    assert seen.dtype == np.float32 and np.array_equal(seen, clean)
    raw = _raw_observations(kind, "CartPole-v1")
    assert np.array_equal(seen, raw)


def _raw_observations(kind, env_id, steps=40, seed=3):
    """The same rollout as `_roll` on the unwrapped env."""
    rng = np.random.default_rng(0)
    if kind == "gym":
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        out = [obs[None]]
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(_action(env, rng))
            out.append(obs[None])
            if term or trunc:
                out.append(env.reset()[0][None])
        return np.stack(out)
    if kind == "vector":
        env = gym.make_vec(env_id, 3)
        out = [env.reset(seed=seed)[0]]
        for _ in range(steps):
            out.append(env.step(np.stack([_action(env, rng, single=True) for _ in range(3)]))[0])
        return np.stack(out)
    from stable_baselines3.common.env_util import make_vec_env

    env = make_vec_env(env_id, 3)
    env.seed(seed)
    env.reset()
    out = []
    for _ in range(steps):
        out.append(env.step(np.stack([_action(env, rng, single=True) for _ in range(3)]))[0])
    return np.stack(out)


def test_reset_seed_fixes_the_attack(cartpole_victim):
    # reset(seed=s) rebuilds the attack with seed s, whatever the wrapper's own seed
    a, _, _ = _roll("gym", cartpole_victim, "CartPole-v1", attack="random", eps=0.05, reset_seed=7, seed=0)
    b, _, _ = _roll("gym", cartpole_victim, "CartPole-v1", attack="random", eps=0.05, reset_seed=7, seed=1)
    c, _, _ = _roll("gym", cartpole_victim, "CartPole-v1", attack="random", eps=0.05, reset_seed=8, seed=0)
    assert np.array_equal(a, b) and not np.array_equal(a[:1], c[:1])


# -- bad input: one line, before any episode -----------------------------------------------
def _box(n):
    return gym.spaces.Box(-1.0, 1.0, (n,), np.float32)


_NET = nn.Linear(4, 2)
BAD = {
    "missing kind": lambda: acoe.victim_from(_NET, _box(4), gym.spaces.Discrete(2)),
    "unknown kind": lambda: acoe.victim_from(_NET, _box(4), gym.spaces.Discrete(2), kind="softmax"),
    "kind vs space": lambda: acoe.victim_from(_NET, _box(4), _box(2), kind="q"),
    "wrong output shape": lambda: acoe.victim_from(_NET, _box(4), gym.spaces.Discrete(3), kind="categorical"),
    "wrong input shape": lambda: acoe.victim_from(_NET, _box(5), gym.spaces.Discrete(2), kind="categorical"),
    "no gradient": lambda: acoe.victim_from(
        lambda x: _NET(x).detach(), _box(4), gym.spaces.Discrete(2), kind="categorical"
    ),
    "numpy output": lambda: acoe.victim_from(
        lambda x: _NET(x).detach().numpy(), _box(4), gym.spaces.Discrete(2), kind="q"
    ),
    "not a pair": lambda: acoe.victim_from(_NET, _box(4), _box(2), kind="gaussian"),
    "discrete observations": lambda: acoe.victim_from(_NET, gym.spaces.Discrete(4), gym.spaces.Discrete(2), kind="q"),
    "bad value shape": lambda: acoe.victim_from(
        _NET, _box(4), gym.spaces.Discrete(2), kind="categorical", value=lambda x: x
    ),
    "normalizer shape": lambda: acoe.victim_from(
        _NET, _box(4), gym.spaces.Discrete(2), kind="categorical", normalizer=(np.zeros(3), np.ones(3), 10.0)
    ),
    "sigma of a gaussian": lambda: acoe.victim_from(
        lambda x: (_NET(x), torch.zeros(2)), _box(4), _box(2), kind="gaussian", sigma=0.1
    ),
    "not callable": lambda: acoe.victim_from("policy.pt", _box(4), gym.spaces.Discrete(2), kind="q"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_victims_are_refused_in_one_line(case):
    with pytest.raises(AcoeError) as err:
        BAD[case]()
    assert "\n" not in str(err.value) and str(err.value)


def test_bad_wrapper_and_evaluation_inputs_are_refused_in_one_line(cartpole_victim, pendulum_victim):
    cases = [
        lambda: ObservationAttack(gym.make("CartPole-v1"), cartpole_victim, attack="critical"),
        lambda: ObservationAttack(gym.make("CartPole-v1"), cartpole_victim, attack="nope"),
        lambda: ObservationAttack(gym.make("CartPole-v1"), cartpole_victim, attack="pgd", steps=-1),
        lambda: ObservationAttack(gym.make("CartPole-v1"), cartpole_victim, attack="pgd", eps=-0.1),
        lambda: ObservationAttack(gym.make("Pendulum-v1"), cartpole_victim, attack="pgd"),
        lambda: ObservationAttack(gym.make("Pendulum-v1"), pendulum_victim, attack="pgd"),  # critic: no value
        lambda: acoe.evaluate_under_attack(cartpole_victim, "Pendulum-v1", attacks=["mad"], episodes=1, eps=0.1),
        lambda: acoe.evaluate_under_attack(cartpole_victim, "NoSuchEnv-v0", attacks=["mad"], episodes=1),
        lambda: acoe.evaluate_under_attack(cartpole_victim, "CartPole-v1", attacks=["mad"], episodes=1, db="x.db"),
        lambda: acoe.evaluate_under_attack(_NET, "CartPole-v1", attacks=["mad"], episodes=1, eps=0.1),
    ]
    for case in cases:
        with pytest.raises(AcoeError) as err:
            case()
        assert "\n" not in str(err.value)


# -- off-policy continuous actors: squashed Gaussian (SAC) and deterministic (TD3) ----------
class SquashedActor(nn.Module):
    """(pre-tanh mean, clamped log σ) of an SB3 SAC actor, from copies of its weights."""

    def __init__(self, actor):
        super().__init__()
        self.latent = _mlp(actor.latent_pi)
        self.mu, self.log_std = copy.deepcopy(actor.mu), copy.deepcopy(actor.log_std)

    def forward(self, x):
        h = self.latent(x)
        return self.mu(h), self.log_std(h).clamp(-20, 2)


class MinQ(nn.Module):
    """min_i Q_i(x, a(x)) over copies of an SB3 critic's Q-networks, at the actor's unit action."""

    def __init__(self, critic, unit_action):
        super().__init__()
        self.qs = nn.ModuleList(_mlp(q) for q in critic.q_networks)
        self.unit_action = unit_action

    def forward(self, x):
        inp = torch.cat([x.flatten(1), self.unit_action(x)], dim=1)
        return torch.cat([q(inp) for q in self.qs], dim=1).min(dim=1).values


@pytest.mark.parametrize("algo", ["SAC", "TD3"])
def test_off_policy_actors_as_plain_modules_are_the_sb3_victim(algo):
    import stable_baselines3 as sb3

    from acoe.policy.victim import ActorQVictim

    env_id = "MountainCarContinuous-v0"  # actions in [-1, 1]: TD3's unit action is the env action
    model = _train(getattr(sb3, algo), env_id, 150, learning_starts=100, batch_size=32, buffer_size=1000)
    low, high = policy_input_bounds(env_id, False)
    ref = ActorQVictim(model, low=low, high=high)
    env = gym.make(env_id)
    if algo == "SAC":
        actor = SquashedActor(model.policy.actor)
        value = MinQ(model.policy.critic, lambda x: torch.tanh(actor(x)[0]))
        plain = acoe.victim_from(actor, env.observation_space, env.action_space, squash=True, value=value)
        assert plain.output == "gaussian"
    else:
        actor = _mlp(model.policy.actor.mu)
        value = MinQ(model.policy.critic, lambda x: actor(x).clamp(-1.0, 1.0))
        plain = acoe.victim_from(actor, env.observation_space, env.action_space, value=value)
        assert plain.output == "deterministic"  # σ: 0.1 of the half-range, as TD3 runs use
    x = _inputs(env.observation_space)
    d_ref, d_plain = ref.dist(x), plain.dist(x)
    assert torch.equal(d_ref.mean, d_plain.mean) and torch.equal(d_ref.log_std, d_plain.log_std)
    assert torch.equal(ref.value(x), plain.value(x))
    assert torch.allclose(ref.act(x), plain.act(x), atol=1e-6, rtol=0)
    for spec in ("mad", "pgd", "pgd-action", "fgsm", "random"):
        a_ref, a_plain = make_attack(spec, ref.threat(0.1), seed=2), make_attack(spec, plain.threat(0.1), seed=2)
        assert torch.equal(a_ref(ref, x), a_plain(plain, x)), spec


def test_deterministic_and_squashed_actions_by_hand():
    space = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32))
    obs = _box(2)
    mean = torch.tensor([[3.0, 0.5], [-0.5, -1.0]])
    net = lambda x: x * 0 + mean  # noqa: E731  (constant, but differentiable in x)
    v = acoe.victim_from(net, obs, space, kind="deterministic", sigma=[0.5, 0.25])
    assert torch.equal(v.dist(torch.zeros(2, 2)).log_std, torch.log(torch.tensor([[0.5, 0.25]] * 2)))
    assert torch.equal(v.act(torch.zeros(2, 2)), torch.tensor([[2.0, 0.5], [-0.5, 0.0]]))  # clipped
    d = acoe.victim_from(net, obs, space, kind="deterministic").dist(torch.zeros(2, 2))
    assert torch.allclose(d.log_std.exp(), torch.tensor([[0.2, 0.05]] * 2))  # 0.1 × half-range
    s = acoe.victim_from(lambda x: (x * 0 + mean, torch.zeros(2)), obs, space, squash=True)
    t = torch.tanh(mean)
    want = torch.tensor([-2.0, 0.0]) + 0.5 * (t + 1) * torch.tensor([4.0, 1.0])
    assert s.output == "gaussian" and torch.equal(s.act(torch.zeros(2, 2)), want)


def test_an_attack_the_victim_cannot_take_is_refused_before_any_episode(pendulum_victim, monkeypatch):
    from acoe.evaluation.external import PolicyAgent

    played = []
    monkeypatch.setattr(PolicyAgent, "evaluate", lambda self, *a, **k: played.append(1))
    with pytest.raises(AcoeError, match="value head"):  # pgd on a Gaussian victim descends the critic
        acoe.evaluate_under_attack(pendulum_victim, "Pendulum-v1", attacks=["none", "worst"], episodes=1, eps=0.1)
    assert played == []


@pytest.mark.parametrize("kind", ["gym", "vector", "sb3"])
def test_wrapped_observations_stay_inside_finite_observation_bounds(kind):
    torch.manual_seed(2)
    env = gym.make("Pendulum-v1")  # cos θ, sin θ in [-1, 1]: a ball of 0.5 crosses the bounds
    victim = acoe.victim_from(nn.Linear(3, 1), env.observation_space, env.action_space)
    seen, clean, _ = _roll(kind, victim, "Pendulum-v1", steps=20, attack="pgd-action", eps=0.5)
    low, high = env.observation_space.low, env.observation_space.high
    assert np.all(seen >= low) and np.all(seen <= high) and np.all(np.abs(seen - clean) <= 0.5 + 1e-6)
    assert np.any(np.isclose(np.abs(seen[..., :2]), 1.0))  # clipped at the bounds somewhere


def test_a_learned_adversary_trained_against_any_policy_attacks_through_the_api(cartpole_victim, tmp_path):
    """`acoe.train_adversary` trains PA-AD against a plain-module victim; the attack
    ``paad:path=OUT`` then works in the wrappers (inside the ball) and in `evaluate_under_attack`."""
    out = acoe.train_adversary(
        cartpole_victim,
        "CartPole-v1",
        kind="paad",
        steps=256,
        out=tmp_path / "adv",
        eps=0.05,
        training={"n_steps": 128},
    )
    assert (out / "model.zip").is_file() and (out / "levels" / "level-1" / "model.zip").is_file()
    seen, clean, _ = _roll("gym", cartpole_victim, "CartPole-v1", steps=10, attack=f"paad:path={out}", eps=0.05)
    assert np.abs(seen - clean).max() <= 0.05 + 1e-6
    result = acoe.evaluate_under_attack(
        cartpole_victim, "CartPole-v1", attacks=["none", f"paad:path={out}"], episodes=2, eps=0.05, seeds=[0]
    )
    assert [r["attack"] for r in result["rows"]] == ["none", "paad"]
    with pytest.raises(AcoeError, match="unknown adversary kind"):
        acoe.train_adversary(cartpole_victim, "CartPole-v1", kind="pa-ad", steps=10, out=tmp_path / "b")
