"""Learning checks: fixed seeds, bounded budgets, thresholds stated here. Marked slow; CI runs them."""

import pytest

from acoe.algorithms import get_algo
from acoe.runs.agent import Agent
from acoe.runs.config import resolve_config
from acoe.runs.training import prepare, train

pytestmark = pytest.mark.slow


@pytest.fixture(autouse=True)
def two_torch_threads():
    """A one-seed learning outcome depends on torch's thread count (its summation order): the
    thresholds were measured with 2 threads, so every machine runs these checks with 2."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(before)


def test_ppo_learns_cartpole(tmp_path):
    cfg = resolve_config("CartPole-v1", "ppo", extra={"steps": 50_000, "seed": 0})
    result = train(cfg, tmp_path / "run", progress=False)
    score = result.agent.evaluate(episodes=10, seed=0).mean
    assert score >= 475, score


def test_dqn_learns_cartpole(tmp_path):
    # Random play scores about 22; 30k steps with 64 gradient steps per 256 reach about 150.
    cfg = resolve_config(
        "CartPole-v1",
        "dqn",
        overrides={"gradient_steps": "64", "net_arch": "[64, 64]"},
        extra={"steps": 30_000, "seed": 0},
    )
    result = train(cfg, tmp_path / "run", progress=False)
    score = result.agent.evaluate(episodes=10, seed=0).mean
    assert score >= 100, score


def test_ppo_improves_on_inverted_pendulum(tmp_path):
    cfg = resolve_config("InvertedPendulum-v5", "ppo", extra={"steps": 16_384, "seed": 0})
    venv = prepare(cfg)
    untrained = Agent(get_algo("ppo").build(cfg, venv, "cpu", None), cfg, obs_rms=venv.obs_rms)
    before = untrained.evaluate(episodes=10, seed=0).mean
    result = train(cfg, tmp_path / "run", progress=False, venv=venv)
    after = result.agent.evaluate(episodes=10, seed=0).mean
    assert after >= 200 and after >= 10 * before, (before, after)


def test_briefly_trained_optimal_adversary_beats_random(tmp_path):
    """CartPole at ε 0.5 (raw observation units): measured 17.6 (optimal, 16k steps) vs 126.6 (random)."""
    from acoe.attacks import make_attack
    from acoe.attacks.learned import train_adversary
    from acoe.policy.threat import ThreatModel

    cfg = resolve_config("CartPole-v1", "ppo", extra={"steps": 20_000, "seed": 0})
    agent = train(cfg, tmp_path / "victim", progress=False).agent
    adv = train_adversary(agent, "optimal", 16_384, tmp_path / "adv", eps=0.5, seed=0, progress=False)
    low, high = agent.input_bounds()
    threat = ThreatModel(0.5, low=low, high=high)
    random = agent.evaluate(episodes=5, seed=0, attack=make_attack("random", threat)).mean
    optimal = agent.evaluate(episodes=5, seed=0, attack=make_attack(f"optimal:path={adv}", threat)).mean
    assert optimal < 0.5 * random, (optimal, random)
