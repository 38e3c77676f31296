"""SA-PPO and SA-DQN: settings, schedules, the regularizers' values, and that they do what they are
for (lower max-KL under MAD; more certified actions) against plain PPO/DQN on the same seed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import acoe
from acoe import bounds
from acoe.algorithms.sa_dqn import _others_min
from acoe.algorithms.sa_ppo import StateAdversarialKL
from acoe.attacks.base import make_attack
from acoe.core.errors import AcoeError
from acoe.policy.distributions import ActionDist, kl
from acoe.policy.victim import Victim
from acoe.runs.config import resolve_config
from acoe.runs.training import train

PPO_FAST = {"n_envs": "2", "n_steps": "128", "n_minibatches": "4", "n_epochs": "2"}
DQN_FAST = {
    "learning_starts": "200",
    "train_freq": "4",
    "gradient_steps": "1",
    "target_update_interval": "100",
    "sa_start": "0",
    "sa_length": "0.5",
}


def test_presets_carry_sa_ppos_per_env_numbers():
    hopper = resolve_config("Hopper-v5", "sa-ppo").hp
    assert (hopper.sa_eps, hopper.kappa, hopper.sa_warmup, hopper.solver) == (0.075, 1.0, 0.75, "sgld")
    walker = resolve_config("Walker2d-v5", "sa-ppo").hp
    assert (walker.sa_eps, walker.kappa) == (0.05, 0.1)
    assert resolve_config("Hopper-v5", "sa-ppo").hp.learning_rate == 3e-4  # PPO's preset underneath
    pong = resolve_config("ALE/Pong-v5", "sa-dqn").hp
    assert pong.sa_eps == pytest.approx(1 / 255) and pong.kappa == 0.005 and pong.policy == "cnn"
    assert resolve_config("ALE/BankHeist-v5", "sa-dqn").hp.kappa == 0.02


@pytest.mark.parametrize(
    "algo,key,value,match",
    [
        ("sa-ppo", "solver", "crown", "unknown solver"),
        ("sa-ppo", "kappa", "-1", "non-negative"),
        ("sa-ppo", "sa_warmup", "2", r"\[0, 1\]"),
        ("sa-ppo", "sa_eps_units", "pixels", "sa_eps_units"),
        ("sa-dqn", "solver", "sgld", "unknown solver"),
        ("sa-dqn", "bound", "lp", "unknown bound"),
    ],
)
def test_bad_settings_are_refused_before_training(algo, key, value, match):
    env = "CartPole-v1"
    with pytest.raises(AcoeError, match=match):
        resolve_config(env, algo, overrides={key: value})


def test_convex_solver_needs_gaussian_actions(tmp_path):
    cfg = resolve_config("CartPole-v1", "sa-ppo", overrides={**PPO_FAST, "solver": "convex"}, extra={"steps": 256})
    with pytest.raises(AcoeError, match="Box action space"):
        train(cfg, tmp_path / "r", progress=False)


def test_sa_divergence_is_sa_ppos_kl_without_the_half():
    clean = ActionDist(mean=torch.tensor([[0.0, 1.0]]), log_std=torch.log(torch.tensor([[0.5, 2.0]])))
    adv = ActionDist(mean=torch.tensor([[0.5, 0.0]]), log_std=clean.log_std)
    d = StateAdversarialKL.divergence(clean, adv)
    assert d.item() == pytest.approx((0.5 / 0.5) ** 2 + (1.0 / 2.0) ** 2)
    assert d.item() == pytest.approx(2 * kl(clean, adv).item())


def test_eps_schedule_is_a_fraction_of_the_run_interpolated_per_minibatch():
    class Algo:
        n_steps, n_envs, n_epochs, batch_size = 100, 1, 2, 50  # 4 minibatches per update
        num_timesteps, _total_timesteps = 200, 1000

    class HP:
        kappa, sa_eps, sa_eps_units, sa_steps, sa_warmup, solver, sa_beta, bound = (
            1,
            0.1,
            "policy",
            1,
            0.5,
            "sgld",
            0,
            "ibp",
        )

    part = StateAdversarialKL(HP())
    part.s = part.settings()
    algo = Algo()
    fracs = []
    for mb in range(4):
        part.minibatch = mb
        fracs.append(part.schedule(algo))
    # the second update covers steps 100..200 of a 500-step ramp
    np.testing.assert_allclose(fracs, [0.2, 0.25, 0.3, 0.35])
    algo.num_timesteps = 900
    assert part.schedule(algo) == 1.0


def test_others_min_ignores_the_greedy_column():
    m = torch.tensor([[0.0, 2.0, -1.0], [5.0, 0.0, 3.0]])
    assert _others_min(m, torch.tensor([0, 1])).tolist() == [-1.0, 3.0]


@pytest.mark.parametrize(
    "algo,env,extra",
    [
        ("sa-ppo", "Pendulum-v1", {}),
        ("sa-ppo", "Pendulum-v1", {"solver": "convex", "bound": "ibp"}),
        ("sa-ppo", "Hopper-v5", {"solver": "convex"}),  # float64 observations, a float32 network
        ("sa-ppo", "CartPole-v1", {}),
        ("sa-dqn", "CartPole-v1", {"bound": "ibp"}),
        ("sa-dqn", "CartPole-v1", {"solver": "pgd"}),
    ],
)
def test_sa_methods_train_end_to_end_through_the_cli(cli, tmp_path, algo, env, extra):
    fast = PPO_FAST if algo == "sa-ppo" else DQN_FAST
    over = [
        f"--set={k}={v}" for k, v in {**fast, **extra, **({"sa_warmup": "0.3"} if algo == "sa-ppo" else {})}.items()
    ]
    code, _, err = cli("train", "--env", env, "--algo", algo, "--steps", "512", "--out", "r", "--no-progress", *over)
    assert code == 0, err
    rows = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    header = rows[0].split(",")
    last = dict(zip(header, rows[-1].split(",")))
    assert float(last["eps"]) > 0 and np.isfinite(float(last["kl" if algo == "sa-ppo" else "hinge"]))
    agent = acoe.load(tmp_path / "r")
    assert [p.prefix for p in agent.model.parts] == ["sa"]
    code, out, err = cli("evaluate", "r", "--episodes", "2", "--attack", "pgd", "--eps", "0.05")
    assert code == 0, err


def _states(agent, n_episodes: int = 4) -> torch.Tensor:
    venv = agent.make_env(n_envs=1, seed=0)
    obs, xs = venv.reset(), []
    victim = agent.victim()
    episodes = 0
    while episodes < n_episodes:
        xs.append(victim.to_input(obs))
        action = agent.model.predict(obs, deterministic=True)[0]
        obs, _, done, _ = venv.step(action)
        episodes += int(done[0])
    return torch.cat(xs)


@pytest.mark.slow
def test_sa_ppo_lowers_the_kl_mad_reaches(tmp_path):
    """Same seed and budget: the KL(π(s) ‖ π(s_adv)) MAD reaches at ε 0.1 is lower for SA-PPO."""
    common = {"steps": 8192, "seed": 0}
    over = {"n_envs": "2", "n_steps": "256", "n_minibatches": "8", "n_epochs": "4"}
    reached = {}
    for algo, extra in (("ppo", {}), ("sa-ppo", {"kappa": "10", "sa_eps": "0.1", "sa_warmup": "0.25"})):
        agent = train(
            resolve_config("CartPole-v1", algo, overrides={**over, **extra}, extra=common),
            tmp_path / algo,
            progress=False,
        ).agent
        victim = agent.victim()
        x = _states(agent, 2)
        attack = make_attack("mad", victim.threat(0.1), seed=0)
        with torch.no_grad():
            clean = victim.dist(x)
        x_adv = attack(victim, x)
        with torch.no_grad():
            reached[algo] = float(kl(clean, victim.dist(x_adv)).mean())
    print("max-KL reached by MAD at ε 0.1:", reached)
    assert reached["sa-ppo"] < 0.5 * reached["ppo"], reached


@pytest.mark.slow
def test_sa_dqn_certifies_more_actions_than_dqn(tmp_path):
    common = {"steps": 6000, "seed": 0}
    over = {
        "learning_starts": "500",
        "train_freq": "4",
        "gradient_steps": "1",
        "target_update_interval": "250",
        "exploration_fraction": "0.3",
        "net_arch": "[64, 64]",
    }
    rate = {}
    for algo, extra in (
        ("dqn", {}),
        ("sa-dqn", {"sa_eps": "0.05", "kappa": "0.5", "sa_start": "0.1", "sa_length": "0.4", "bound": "ibp"}),
    ):
        agent = train(
            resolve_config("CartPole-v1", algo, overrides={**over, **extra}, extra=common),
            tmp_path / algo,
            progress=False,
        ).agent
        x = _states(agent, 3)
        victim = agent.victim()
        lo, hi = victim.threat(0.05).box(x)
        with torch.no_grad():
            greedy = agent.model.policy.q_net(x).argmax(-1)
            rate[algo] = float(bounds.certified(agent.model.policy.q_net, lo, hi, greedy).float().mean())
    print("certified-action rate at ε 0.05 (IBP):", rate)
    assert rate["sa-dqn"] > rate["dqn"] + 0.2, rate


# -- the SGLD solver's graph-free gradient: bit for bit the autograd path it replaced ----------------
def _sgld_autograd(self, victim, x, threat):
    """The SGLD solver as it was: autograd through the actor at every step, π(s) recomputed for D."""
    import math

    from acoe.policy.ascent import signed_ascent

    with torch.no_grad():
        clean = victim.dist(x)
    alpha = threat.radius_like(x) / max(self.s.steps, 1)
    x_hat = signed_ascent(
        lambda v: self.divergence(clean, victim.dist(v)),
        x,
        threat,
        self.s.steps,
        alpha,
        self.gen,
        start="one-step",
        noise=math.sqrt(self.s.beta),
        keep_best=False,
    )
    return self.divergence(victim.dist(x), victim.dist(x_hat.detach())).mean()


def _trained_params(tmp_path, name, env, algo, overrides, steps=512):
    cfg = resolve_config(env, algo, overrides=overrides, extra={"steps": steps, "seed": 3})
    model = train(cfg, tmp_path / name, progress=False).agent.model
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize(
    "env,algo,extra",
    [
        ("Hopper-v5", "sa-ppo", {"sa_warmup": "0"}),
        ("Hopper-v5", "wocar-ppo", {"sa_warmup": "0", "worst_steps": "3", "q_epochs": "1"}),
        ("Pendulum-v1", "sa-ppo", {"sa_warmup": "0.5", "sa_steps": "4"}),
    ],
)
def test_sgld_by_hand_trains_the_autograd_solvers_parameters_bit_for_bit(tmp_path, monkeypatch, env, algo, extra):
    over = {**PPO_FAST, **extra}
    fast = _trained_params(tmp_path, "fast", env, algo, over)
    monkeypatch.setattr(StateAdversarialKL, "sgld", _sgld_autograd)
    ref = _trained_params(tmp_path, "ref", env, algo, over)
    assert fast.keys() == ref.keys()
    for k in fast:
        assert torch.equal(fast[k], ref[k]), k


def test_victim_built_once_per_epoch_trains_as_one_built_per_minibatch(tmp_path, monkeypatch):
    from acoe.algorithms.base import Part
    from acoe.algorithms.cacoe.blocks import training_victim

    over = {**PPO_FAST, "sa_warmup": "0", "sa_steps": "3"}
    fast = _trained_params(tmp_path, "fast", "Hopper-v5", "sa-ppo", over)
    built = []
    monkeypatch.setattr(Part, "update_victim", lambda self, algo: built.append(1) or training_victim(algo))
    ref = _trained_params(tmp_path, "ref", "Hopper-v5", "sa-ppo", over)
    assert len(built) == 512 // 256 * 2 * 4  # one per minibatch: 2 updates × 2 epochs × 4 minibatches
    assert all(torch.equal(fast[k], ref[k]) for k in fast)


def test_sgld_gradient_by_hand_is_autograds_bit_for_bit():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from acoe.algorithms.sa_ppo import gaussian_divergence_grad
    from acoe.policy.inputs import PolicyInput

    model = PPO(
        "MlpPolicy",
        make_vec_env("Hopper-v5", n_envs=1, seed=0),
        seed=0,
        n_steps=64,
        batch_size=64,
        device="cpu",
        policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh},
    )
    victim = Victim(model, PolicyInput.from_model(model))
    g = torch.Generator().manual_seed(0)
    x = torch.randn(64, 11, generator=g, dtype=torch.float64)  # Hopper's observations; a float32 network
    with torch.no_grad():
        clean = victim.dist(x)
    vg = gaussian_divergence_grad(victim.mlp_head(), clean)
    for _ in range(5):
        xa = x + 0.1 * torch.randn(x.shape, generator=g, dtype=x.dtype)
        xs = xa.clone().requires_grad_(True)
        val = StateAdversarialKL.divergence(clean, victim.dist(xs))
        (grad,) = torch.autograd.grad(val.sum(), xs)
        v, gr = vg(xa)
        assert gr.dtype == torch.float64 and torch.equal(v, val.detach()) and torch.equal(gr, grad)
