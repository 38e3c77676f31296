"""Attack contracts (ball, bounds, ε = 0, seeds, batching) and strength on trained test policies."""

import json
import re

import numpy as np
import pytest
import torch

from acoe.algorithms import get_algo
from acoe.attacks import ATTACKS, Attack, make_attack
from acoe.attacks.gradient import objective
from acoe.core.errors import AcoeError
from acoe.envs.episodes import worst_of
from acoe.policy.threat import ThreatModel
from acoe.runs.agent import Agent
from acoe.runs.config import resolve_config
from acoe.runs.training import prepare, train

LEARNED = ("optimal", "paad", "rs")
BOUND = ("critical",)  # need the evaluation envs (simulator clones): tested through evaluate
STEP_ATTACKS = sorted(n for n in ATTACKS if n not in LEARNED + BOUND)


@pytest.fixture(scope="session")
def agents(tmp_path_factory, cartpole_run):
    import acoe

    root = tmp_path_factory.mktemp("victims")
    out = {"categorical": acoe.load(cartpole_run)}
    hopper = resolve_config("Hopper-v5", "ppo", extra={"steps": 8192, "seed": 0})
    out["gaussian"] = train(hopper, root / "hopper", progress=False).agent
    dqn = resolve_config("CartPole-v1", "dqn", overrides={"learning_starts": "500"}, extra={"steps": 3000})
    out["q"] = train(dqn, root / "dqn", progress=False).agent
    pong = resolve_config("ALE/Pong-v5", "dqn", overrides={"buffer_size": "1000"})
    venv = prepare(pong)
    out["pixels"] = Agent(get_algo("dqn").build(pong, venv, "cpu", None), pong)
    return out


def visited_states(agent, n=256):
    venv = agent.make_env(n_envs=4, seed=1)
    obs, xs = venv.reset(), []
    victim = agent.victim()
    while sum(len(x) for x in xs) < n:
        xs.append(victim.to_input(obs))
        obs, *_ = venv.step(agent.act(obs))
    return torch.cat(xs)[:n]


def threat_for(agent, eps):
    low, high = agent.input_bounds()
    return ThreatModel(eps, low=low, high=high)


ALL_CASES = [(name, kind) for name in STEP_ATTACKS for kind in ("gaussian", "categorical", "q", "pixels")]
#: the peers' recipes are defined for some victims only (pixels are a DQN, i.e. a q victim)
APPLIES = {
    "mad-sappo": ("gaussian", "categorical"),
    "critic-sappo": ("gaussian", "categorical"),
    "pgd-sadqn": ("categorical", "q", "pixels"),
}


def _spec(name, kind):
    return "pgd:objective=ce" if (name == "pgd" and kind == "pixels") else name


@pytest.mark.parametrize("name, kind", ALL_CASES)
def test_contract(agents, name, kind):
    agent = agents[kind]
    victim = agent.victim()
    x = visited_states(agent, 8)
    eps = 0.05 if kind == "pixels" else 0.3
    threat = threat_for(agent, eps)
    if kind not in APPLIES.get(name, (kind,)):  # refused up front, with the victim kinds it is for
        with pytest.raises(AcoeError, match="is defined for"):
            make_attack(name, threat).check(victim)
        return
    make_attack(_spec(name, kind), threat).check(victim)
    out = make_attack(_spec(name, kind), threat, seed=3)(victim, x)
    assert out.shape == x.shape and out.dtype == x.dtype
    assert torch.all((out - x).abs() <= eps + 1e-6)
    if threat.low is not None:
        assert torch.all(out >= torch.as_tensor(threat.low) - 1e-6) and torch.all(
            out <= torch.as_tensor(threat.high) + 1e-6
        )
    assert not torch.equal(out, x)
    # ε = 0 is the identity
    assert torch.equal(make_attack(_spec(name, kind), threat_for(agent, 0.0), seed=3)(victim, x), x)
    # same seed, same output
    assert torch.equal(make_attack(_spec(name, kind), threat, seed=3)(victim, x), out)


@pytest.mark.parametrize("name", STEP_ATTACKS)
def test_batched_equals_unbatched(agents, name):
    kind = "gaussian" if "gaussian" in APPLIES.get(name, ("gaussian",)) else "categorical"
    agent = agents[kind]
    victim = agent.victim()
    x = visited_states(agent, 6)
    threat = threat_for(agent, 0.1)
    params = {"noise": "0"} if getattr(ATTACKS[name].Params(), "noise", 0) > 0 else {}  # noise draws follow B
    batched = make_attack(name, threat, seed=1, **params)(victim, x)
    single = make_attack(name, threat, seed=1, **params)
    rows = torch.cat([single(victim, x[i : i + 1]) for i in range(len(x))])
    torch.testing.assert_close(batched, rows, atol=1e-5, rtol=0)


def test_pixels_stay_in_unit_box(agents):
    agent = agents["pixels"]
    x = visited_states(agent, 4)
    assert x.min() >= 0 and x.max() <= 1 and x.shape[1:] == (4, 84, 84)
    out = make_attack("random", threat_for(agent, 0.5), seed=0)(agent.victim(), x)
    assert out.min() >= 0 and out.max() <= 1


def _mean_objective(agent, spec, obj, eps, states):
    victim = agent.victim()
    out = make_attack(spec, threat_for(agent, eps), seed=0)(victim, states)
    with torch.no_grad():
        return objective(victim, obj, states)(out).mean().item()


@pytest.mark.parametrize(
    "kind, spec, obj, eps",
    [
        ("gaussian", "mad", "kl", 0.1),
        ("gaussian", "pgd-action", "action", 0.1),
        ("gaussian", "pgd", "critic", 0.1),
        ("gaussian", "fgsm", "critic", 0.1),
        ("categorical", "mad", "kl", 0.1),
        ("categorical", "pgd", "ce", 0.1),
        ("categorical", "pgd-action", "ce", 0.1),
        ("q", "pgd", "ce", 0.1),
        ("q", "mad", "kl", 0.1),
    ],
)
def test_attack_beats_random_on_its_own_objective(agents, kind, spec, obj, eps):
    agent = agents[kind]
    states = visited_states(agent)
    attacked = _mean_objective(agent, spec, obj, eps, states)
    noise = _mean_objective(agent, "random", obj, eps, states)
    assert attacked > noise, (attacked, noise)


@pytest.mark.parametrize("kind", ["categorical", "q"])
def test_pgd_flips_more_actions_than_random(agents, kind):
    agent = agents[kind]
    victim = agent.victim()
    states = visited_states(agent)
    clean = victim.act(states)
    flips = {}
    for spec in ("random", "pgd"):
        out = make_attack(spec, threat_for(agent, 0.1), seed=0)(victim, states)
        flips[spec] = (victim.act(out) != clean).float().mean().item()
    assert flips["pgd"] > flips["random"], flips


@pytest.mark.parametrize("spec, obj", [("mad", "kl"), ("pgd", "critic"), ("pgd-action", "action")])
def test_more_steps_never_weaker(agents, spec, obj):
    agent = agents["gaussian"]
    victim = agent.victim()
    states = visited_states(agent, 64)
    f = objective(victim, obj, states)
    values = []
    for steps in (0, 2, 5, 10, 20):  # a fixed step of 0.25ε, so each run extends the previous one
        out = make_attack(f"{spec}:steps={steps},travel={0.25 * max(steps, 1)}", threat_for(agent, 0.1), seed=4)(
            victim, states
        )
        with torch.no_grad():
            values.append(f(out))
    for weaker, stronger in zip(values, values[1:]):
        assert torch.all(stronger >= weaker - 1e-6)
    assert values[-1].mean() > values[0].mean()


def test_worst_is_never_better_than_any_member(agents):
    agent = agents["gaussian"]
    results = {
        spec: agent.evaluate(episodes=3, seed=2, attack=make_attack(spec, threat_for(agent, 0.2), seed=2))
        for spec in ("random", "mad", "pgd-action")
    }
    worst = worst_of(results)
    for r in results.values():
        assert np.all(worst.returns <= r.returns)
    assert all(e.extras["winner"] in results for e in worst.episodes)


def test_attacked_evaluation_records_statistics(agents):
    agent = agents["categorical"]
    res = agent.evaluate(episodes=2, seed=0, attack=make_attack("pgd", threat_for(agent, 0.3)))
    for e in res.episodes:
        assert 0.0 < e.extras["action_changed"] <= 1.0
        assert 0.0 < e.extras["perturbation_linf"] <= 0.3 + 1e-6
    zero = agent.evaluate(episodes=2, seed=0, attack=make_attack("pgd", threat_for(agent, 0.0)))
    np.testing.assert_array_equal(zero.returns, agent.evaluate(episodes=2, seed=0).returns)
    assert all(e.extras["action_changed"] == 0.0 for e in zero.episodes)


def test_clean_evaluation_does_not_depend_on_env_count(agents):
    agent = agents["gaussian"]
    # episode k starts from the same state; batched matmuls differ only in the last float bits
    np.testing.assert_allclose(
        agent.evaluate(episodes=4, seed=3, n_envs=1).returns,
        agent.evaluate(episodes=4, seed=3, n_envs=3).returns,
        rtol=1e-5,
    )


@pytest.mark.parametrize(
    "spec, message",
    [
        ("nope", "unknown attack 'nope'"),
        ("mad:stepz=3", "unknown parameter 'stepz' for attack 'mad' (did you mean: steps?)"),
        ("pgd:steps=-1", "steps must be non-negative"),
        ("pgd:travel=0", "travel must be positive"),
        ("mad:start=middle", "unknown start 'middle'"),
        ("pgd:objective=banana", "unknown objective 'banana'"),
        ("pgd:steps", "is not key=value"),
    ],
)
def test_bad_attack_specs(spec, message):
    with pytest.raises(AcoeError) as exc:
        make_attack(spec, ThreatModel(0.1))
    assert message in str(exc.value)


def test_bad_eps_and_missing_capabilities(agents):
    with pytest.raises(AcoeError, match="non-negative"):
        ThreatModel(-0.1)
    with pytest.raises(AcoeError, match="needs a value head, which this q victim lacks"):
        make_attack("pgd:objective=critic", ThreatModel(0.1)).check(agents["q"].victim())
    with pytest.raises(AcoeError, match="needs discrete actions"):
        make_attack("pgd:objective=ce", ThreatModel(0.1)).check(agents["gaussian"].victim())


def test_subclasses_cannot_bypass_projection():
    with pytest.raises(TypeError, match="must implement run"):

        class Sneaky(Attack):
            def __call__(self, victim, x):
                return x + 100


def test_timed_budget_zero_is_no_attack_and_budget_bounds_attacked_steps(agents):
    agent = agents["categorical"]
    clean = agent.evaluate(episodes=2, seed=0)
    zero = agent.evaluate(episodes=2, seed=0, attack=make_attack("timed:budget=0", threat_for(agent, 0.3)))
    np.testing.assert_array_equal(zero.returns, clean.returns)
    assert all(e.extras["attacked_steps"] == 0 and e.extras["action_changed"] == 0 for e in zero.episodes)
    some = agent.evaluate(episodes=2, seed=0, attack=make_attack("timed:budget=5", threat_for(agent, 0.3)))
    assert all(e.extras["attacked_steps"] == min(5, e.length) for e in some.episodes)
    assert all(e.extras["perturbation_linf"] > 0 for e in some.episodes)


def test_timed_prefers_strong_preference_states(agents):
    from acoe.attacks.timed import preference

    agent = agents["categorical"]
    victim = agent.victim()
    states = visited_states(agent, 64)
    c = preference(victim, states)
    assert torch.all((c >= 0) & (c <= 1))
    attack = make_attack(f"timed:budget=1000,threshold={c.median().item()}", threat_for(agent, 0.3))
    out = attack(victim, states)
    moved = (out != states).any(-1)
    assert torch.equal(moved, c >= c.median())


@pytest.fixture(scope="session")
def adversaries(agents, tmp_path_factory):
    from acoe.attacks.learned import train_adversary

    root = tmp_path_factory.mktemp("adversaries")
    hopper = agents["gaussian"]
    return {
        "optimal": train_adversary(hopper, "optimal", 512, root / "optimal", eps=0.2, progress=False),
        "paad": train_adversary(hopper, "paad", 256, root / "paad", eps=0.2, progress=False),
        "rs": train_adversary(hopper, "rs", 1024, root / "rs", eps=0.2, progress=False),
    }


@pytest.mark.parametrize("kind", LEARNED)
def test_learned_adversary_contract_and_levels(agents, adversaries, kind):
    agent = agents["gaussian"]
    victim = agent.victim()
    path = adversaries[kind]
    for level in range(1, 6):
        assert any((path / "levels" / f"level-{level}").iterdir())
    x = visited_states(agent, 8)
    threat = threat_for(agent, 0.2)
    attack = make_attack(f"{kind}:path={path}", threat, seed=1)
    attack.check(victim)
    out = attack(victim, x)
    assert torch.all((out - x).abs() <= 0.2 + 1e-6)
    assert torch.equal(make_attack(f"{kind}:path={path}", threat, seed=1)(victim, x), out)
    assert torch.equal(make_attack(f"{kind}:path={path},level=1", threat_for(agent, 0.0))(victim, x), x)
    res = agent.evaluate(episodes=1, seed=0, attack=attack)
    assert res.episodes[0].length > 0
    if kind != "rs":  # the victim's return per episode of the adversary's training
        rows = (path / "curve.csv").read_text().splitlines()
        assert rows[0] == "step,victim_return,length" and len(rows) > 1
        steps, returns, lengths = zip(*((int(a), float(b), int(c)) for a, b, c in (r.split(",") for r in rows[1:])))
        assert list(steps) == sorted(steps) and sum(lengths) <= steps[-1] and all(n > 0 for n in lengths)
        assert steps[0] == lengths[0]  # the first episode ends at its own length


@pytest.mark.parametrize("kind", ["optimal", "paad"])
def test_learned_adversary_samples_its_policy_when_asked(agents, adversaries, kind):
    """sample=true draws from the adversary's Gaussian with the attack's generator (mean + σ·z, z from
    the attack's seed, clipped to [−1, 1]): reproducible per seed, and still inside the ball."""
    agent = agents["gaussian"]
    victim, x, threat = agent.victim(), visited_states(agent, 8), threat_for(agent, 0.2)
    path = adversaries[kind]
    mean_attack = make_attack(f"{kind}:path={path}", threat)
    drawn = make_attack(f"{kind}:path={path},sample=true", threat, seed=1)
    big = x.repeat(4, 1)
    a, m = drawn.output(big), mean_attack.output(big)
    dist = drawn.model.policy.get_distribution(drawn.model.policy.obs_to_tensor(big.numpy())[0]).distribution
    noise = torch.randn(dist.mean.shape, generator=torch.Generator().manual_seed(1))
    assert torch.allclose(a, (dist.mean + dist.stddev * noise).clamp(-1, 1), atol=1e-6)  # mean + σ·N(0, 1), clipped
    assert torch.allclose(m, dist.mean.clamp(-1, 1), atol=1e-6) and bool((a.abs() <= 1).all())
    assert not torch.equal(a, m)
    assert torch.equal(make_attack(f"{kind}:path={path},sample=true", threat, seed=1).output(big), a)
    out = make_attack(f"{kind}:path={path},sample=true", threat, seed=1)(victim, x)
    assert torch.all((out - x).abs() <= 0.2 + 1e-6)


def test_adversary_training_defaults_are_sb3_ppos_and_settings_reach_the_model(agents, tmp_path):
    from stable_baselines3 import PPO

    from acoe.attacks.learned import AdversaryTraining, train_adversary

    # the defaults: SB3 PPO's, the rollout capped at a quarter of the training (the cap at least 64)
    assert AdversaryTraining().ppo_kwargs(256) == {
        "n_steps": 64,
        "batch_size": 64,
        "learning_rate": 3e-4,
        "n_epochs": 10,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "gamma": 0.99,
        "gae_lambda": 0.95,
    }
    assert AdversaryTraining().ppo_kwargs(1_000_000)["n_steps"] == 2048
    assert AdversaryTraining(n_steps=512).ppo_kwargs(100)["n_steps"] == 64
    out = train_adversary(
        agents["gaussian"],
        "paad",
        128,
        tmp_path / "a",
        eps=0.2,
        progress=False,
        training={
            "lr": "1e-3",
            "lr_schedule": "linear",
            "n_steps": "32",
            "batch_size": "16",
            "clip_range": "0.4",
            "ent_coef": "3e-4",
            "normalize_reward": "true",
        },
    )
    model = PPO.load(out / "model.zip", device="cpu")
    assert (model.n_steps, model.batch_size, model.ent_coef) == (32, 16, 3e-4)
    assert model.clip_range(1.0) == 0.4 and model.lr_schedule(0.5) == pytest.approx(5e-4)
    meta = json.loads((out / "adversary.json").read_text())
    assert meta["training"]["lr"] == 1e-3 and meta["training"]["normalize_reward"] is True
    rows = (out / "curve.csv").read_text().splitlines()[1:]  # Hopper's raw returns (alive bonus: > 0), not −r
    assert rows and all(float(r.split(",")[1]) > 0 for r in rows)


@pytest.mark.parametrize(
    "args,match",
    [
        (["--kind", "paad", "--set", "lr=-1"], "lr must be positive"),
        (["--kind", "optimal", "--set", "lr_schedul=linear"], "unknown parameter 'lr_schedul'.*did you mean"),
        (["--kind", "rs", "--set", "lr=1e-3"], "rs adversaries take no training settings"),
        (["--kind", "paad", "--set", "lr"], "--set expects key=value"),
    ],
)
def test_bad_adversary_settings_are_refused_before_the_victim_is_loaded(cli, tmp_path, args, match):
    code, _, err = cli("attack", "train", "--victim", "no-such-run", "--out", "adv", "--no-progress", *args)
    assert code == 2 and re.search(match, err) and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "adv").exists()


def test_learned_adversary_refuses_another_victim(agents, adversaries):
    path = adversaries["optimal"]
    with pytest.raises(AcoeError, match="trained on inputs of shape"):
        make_attack(f"optimal:path={path}", ThreatModel(0.1)).check(agents["categorical"].victim())
    other = agents["gaussian"].victim()
    other.uid = "someone-else"
    with pytest.raises(AcoeError, match="pass transfer=true"):
        make_attack(f"optimal:path={path}", ThreatModel(0.1)).check(other)
    make_attack(f"optimal:path={path},transfer=true", ThreatModel(0.1)).check(other)
    with pytest.raises(AcoeError, match="holds a 'optimal' adversary, not 'rs'"):
        make_attack(f"rs:path={path}", ThreatModel(0.1))
    with pytest.raises(AcoeError, match="is not a trained adversary"):
        make_attack("paad:path=/nonexistent", ThreatModel(0.1))


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_critical_depth_zero_is_no_attack(agents, kind):
    agent = agents[kind]
    clean = agent.evaluate(episodes=2, seed=1)
    zero = agent.evaluate(episodes=2, seed=1, attack=make_attack("critical:depth=0", threat_for(agent, 0.3)))
    np.testing.assert_array_equal(zero.returns, clean.returns)
    assert all(e.extras["attacked_steps"] == 0 for e in zero.episodes)


def test_critical_lookahead_restores_the_simulator(agents):
    agent = agents["gaussian"]
    attack = make_attack("critical:depth=8", threat_for(agent, 0.2))
    venv = agent.make_env(n_envs=2, seed=0)
    attack.bind(venv)
    obs = venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(agent.act(obs))
    data = [s.env.data for s in attack.snapshots]
    before = [(d.qpos.copy(), d.qvel.copy(), d.time) for d in data]
    victim = agent.victim()
    dmg = attack.damage(victim, victim.to_input(obs), np.arange(2))
    assert dmg.shape == (2,) and np.all(np.isfinite(dmg))
    for d, (qpos, qvel, t) in zip(data, before):
        np.testing.assert_array_equal(d.qpos, qpos)
        np.testing.assert_array_equal(d.qvel, qvel)
        assert d.time == t
    # the real trajectory continues exactly as if no lookahead had happened
    ref = agent.make_env(n_envs=2, seed=0)
    o = ref.reset()
    for _ in range(3):
        o, *_ = ref.step(agent.act(o))
    np.testing.assert_allclose(venv.step(agent.act(obs))[0], ref.step(agent.act(o))[0], rtol=1e-6)


def test_critical_attacks_within_budget_and_threshold(agents):
    agent = agents["gaussian"]
    some = agent.evaluate(
        episodes=2,
        seed=0,
        attack=make_attack("critical:depth=3,window=2,threshold=-1e9,budget=7", threat_for(agent, 0.2)),
    )
    assert all(e.extras["attacked_steps"] == 7 for e in some.episodes)
    never = agent.evaluate(
        episodes=1, seed=0, attack=make_attack("critical:depth=3,threshold=1e9", threat_for(agent, 0.2))
    )
    assert never.episodes[0].extras["attacked_steps"] == 0


def test_critical_refuses_atari(agents):
    attack = make_attack("critical", ThreatModel(0.01))
    with pytest.raises(AcoeError, match="Atari envs have none"):
        attack.bind(agents["pixels"].make_env())


@pytest.mark.parametrize("kind", LEARNED)
def test_learned_batched_equals_unbatched(agents, adversaries, kind):
    agent = agents["gaussian"]
    victim = agent.victim()
    x = visited_states(agent, 5)
    threat = threat_for(agent, 0.2)
    batched = make_attack(f"{kind}:path={adversaries[kind]}", threat, seed=2)(victim, x)
    single = make_attack(f"{kind}:path={adversaries[kind]}", threat, seed=2)
    rows = torch.cat([single(victim, x[i : i + 1]) for i in range(len(x))])
    torch.testing.assert_close(batched, rows, atol=1e-5, rtol=0)


def test_critical_output_stays_in_the_ball(agents):
    agent = agents["gaussian"]
    threat = threat_for(agent, 0.15)
    attack = make_attack("critical:depth=4,threshold=-1e9", threat, seed=0)
    venv = agent.make_env(n_envs=3, seed=0)
    attack.bind(venv)
    victim = agent.victim()
    x = victim.to_input(venv.reset())
    out = attack(victim, x)
    assert not torch.equal(out, x)
    assert threat.contains(out, x)
    again = make_attack("critical:depth=4,threshold=-1e9", threat, seed=0)
    fresh = agent.make_env(n_envs=3, seed=0)
    again.bind(fresh)
    assert torch.equal(again(victim, victim.to_input(fresh.reset())), out)  # same seed, same output


def test_rowwise_ascent_drops_fixed_points_and_keeps_the_result():
    """A linear objective walks each row to the box corner it points at, where the update is a
    fixed point; a zero-gradient row is one from the start. The row-subset loop must return
    exactly the full-batch result while evaluating the converged rows no more."""
    from acoe.attacks.gradient import signed_ascent

    x = torch.zeros(3, 2)
    w = torch.tensor([[1.0, -1.0], [0.5, 2.0], [0.0, 0.0]])
    threat = ThreatModel(0.1)
    seen: list[int] = []

    def f_rows(v, rows):
        seen.append(len(rows))
        return (v * w[rows]).sum(-1)

    full = signed_ascent(lambda v: (v * w).sum(-1), x, threat, 20, 0.05, torch.Generator().manual_seed(3))
    rows = signed_ascent(f_rows, x, threat, 20, 0.05, torch.Generator().manual_seed(3), rowwise=True)
    assert torch.equal(full, rows)
    assert torch.allclose(rows[:2], torch.tensor([[0.1, -0.1], [0.1, 0.1]]))
    assert seen[0] == 3 and seen[1] == 2  # the zero-gradient row stops after its first step
    assert len(seen) <= 6  # corners reached within 2ε/α = 4 steps, then done (21 calls without dropping)
    assert seen == sorted(seen, reverse=True)  # a dropped row never comes back


def _noisy_per_step(grad, noise, alpha, i, generator, langevin=None):
    """The Langevin step as first written: noise·√(2α) recomputed at every step."""
    import math

    if noise > 0:
        xi = torch.randn(grad.shape, generator=generator, dtype=grad.dtype).to(grad.device)
        scale = math.sqrt(2 * float(alpha)) if alpha.dim() == 0 else torch.sqrt(2 * alpha)
        grad = grad + noise * scale / (i + 2) * xi
    return grad.sign()


@pytest.mark.parametrize("alpha", [0.013, torch.tensor([[0.01, 0.02, 0.005]])])
def test_langevin_scale_computed_once_gives_the_per_step_ascent_bit_for_bit(monkeypatch, alpha):
    import acoe.policy.ascent as ascent

    w = torch.randn(3, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    x = torch.randn(64, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    threat = ThreatModel(0.1)

    def run():
        return ascent.signed_ascent(
            lambda v: torch.tanh(v @ w).pow(2).sum(-1),
            x,
            threat,
            10,
            alpha,
            torch.Generator().manual_seed(2),
            start="one-step",
            noise=0.3,
            keep_best=False,
        )

    once = run()
    monkeypatch.setattr(ascent, "_noisy", _noisy_per_step)
    assert torch.equal(run(), once)
    assert not torch.equal(
        run(),
        ascent.signed_ascent(
            lambda v: torch.tanh(v @ w).pow(2).sum(-1),
            x,
            threat,
            10,
            alpha,
            torch.Generator().manual_seed(2),
            start="one-step",
            keep_best=False,
        ),
    )  # the noise matters here
