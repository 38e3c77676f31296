"""The history variant: two-step beliefs, LSTM PPO and δ-PPO on it, LSTM victims under attack."""

import math

import numpy as np
import pytest
import torch

import acoe
from acoe.algorithms.cacoe.beliefs import a2b, history
from acoe.policy.threat import ThreatModel
from acoe.policy.victim import ActionDist
from acoe.runs.config import resolve_config
from acoe.runs.training import train

D = torch.float64


class Linear:
    """μ = w·(s_1 + c·s_0) for pairs (c = 0: the first step is ignored), μ = w·s for one step; σ = 1."""

    kind = "gaussian"

    def __init__(self, pair, c=1.0, w=1.0, d=1):
        self.pair, self.c, self.w, self.d = pair, c, w, d
        self.low = self.high = None

    def dist(self, x):
        x = x.to(D)
        s = x[:, self.d :] + self.c * x[:, : self.d] if self.pair else x
        mean = self.w * s.sum(-1, keepdim=True)
        return ActionDist(mean=mean, log_std=torch.zeros_like(mean))


def _view(c=1.0, w=1.0, d=1):
    return lambda rows, pair: Linear(pair, c, w, d)


def test_two_step_a2b_exact_by_hand():
    # row 0 is the previous observation (no history), row 1 the current one; 1-D inputs, σ = 1
    x = torch.tensor([[0.0], [0.0]], dtype=D)
    pts = torch.tensor([[[0.1], [-0.2]], [[0.3], [-0.1]]], dtype=D)
    b = history(
        "a2b",
        _view(),
        x,
        pts,
        ThreatModel(0.5),
        prev_index=torch.tensor([0, 0]),
        has_prev=torch.tensor([False, True]),
        topk=1,
        temperature=1.0,
    )
    # row 0, one step: KL = (s − 0)²/2 → 0.005, 0.02
    e0 = [math.exp(0.005), math.exp(0.02)]
    assert b.weights[0].tolist() == pytest.approx([v / sum(e0) for v in e0], abs=1e-12)
    # row 1: top-1 of row 0 is s_0 = −0.2; pairs (0.3, −0.2), (−0.1, −0.2): μ = 0.1, −0.3 → KL 0.005, 0.045
    e1 = [math.exp(0.005), math.exp(0.045)]
    assert b.weights[1].tolist() == pytest.approx([v / sum(e1) for v in e1], abs=1e-12)


def test_two_step_beliefs_reduce_to_one_step_when_the_history_is_ignored():
    g = torch.Generator().manual_seed(0)
    N, n, d = 6, 5, 3
    x = torch.randn(N, d, generator=g, dtype=D)
    pts = x.unsqueeze(1) + 0.1 * (torch.rand(N, n, d, generator=g, dtype=D) * 2 - 1)
    prev = torch.tensor([0, 0, 1, 2, 3, 4])
    has_prev = torch.tensor([False, True, True, True, False, True])
    b = history("a2b", _view(c=0.0, d=d), x, pts, ThreatModel(0.1), prev, has_prev, topk=3, temperature=0.5)
    single = a2b(Linear(False, d=d), x, pts, 0.5)
    torch.testing.assert_close(b.weights, single.weights, rtol=0, atol=1e-12)
    # a policy that reads only the first step: every s_1 collects the same mass → uniform
    only_first = history(
        "a2b",
        lambda rows, pair: Linear(pair, c=1.0, w=1.0, d=d) if not pair else _FirstOnly(d),
        x,
        pts,
        ThreatModel(0.1),
        prev,
        has_prev,
        topk=3,
        temperature=0.5,
    )
    torch.testing.assert_close(only_first.weights[has_prev], torch.full((5 - 1, n), 1 / n, dtype=D), rtol=0, atol=1e-12)


class _FirstOnly(Linear):
    def __init__(self, d):
        super().__init__(True, d=d)

    def dist(self, x):
        mean = x.to(D)[:, : self.d].sum(-1, keepdim=True)
        return ActionDist(mean=mean, log_std=torch.zeros_like(mean))


@pytest.mark.parametrize("method", ["a2b", "a3b"])
def test_two_step_beliefs_are_normalized_and_finite(method):
    g = torch.Generator().manual_seed(1)
    N, n, d = 8, 4, 2
    x = torch.randn(N, d, generator=g, dtype=D)
    pts = x.unsqueeze(1) + 0.1 * (torch.rand(N, n, d, generator=g, dtype=D) * 2 - 1)
    prev = (torch.arange(N) - 2).clamp_min(0)
    b = history(
        method,
        _view(c=0.7, w=2.0, d=d),
        x,
        pts,
        ThreatModel(0.1),
        prev,
        torch.arange(N) >= 2,
        topk=2,
        temperature=0.01,
        pgd_steps=5,
        generator=g,
    )
    assert torch.isfinite(b.weights).all() and (b.weights >= 0).all()
    torch.testing.assert_close(b.weights.sum(-1), torch.ones(N, dtype=D))


def _params(model):
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def test_lambda_zero_is_plain_lstm_ppo(tmp_path):
    common = {"steps": 512, "seed": 3}
    small = {"n_envs": "2", "n_steps": "128", "n_minibatches": "2", "n_epochs": "2"}
    plain = train(
        resolve_config("CartPole-v1", "ppo-lstm", overrides=small, extra=common), tmp_path / "p", progress=False
    )
    delta = train(
        resolve_config(
            "CartPole-v1",
            "a3b-lstm-ppo",
            overrides={**small, "robust_lambda": "0", "pgd_steps": "2", "neighbours": "3"},
            extra=common,
        ),
        tmp_path / "d",
        progress=False,
    )
    assert type(delta.agent.model).__name__ == "RobustRecurrentPPO"
    assert [type(p).__name__ for p in delta.agent.model.parts] == ["HistoryCACoE"]
    assert torch.equal(_params(plain.agent.model), _params(delta.agent.model))


def test_a3b_lstm_ppo_end_to_end_through_the_cli(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--algo",
        "a3b-lstm-ppo",
        "--steps",
        "512",
        "--out",
        "r",
        "--no-progress",
        "--set",
        "n_envs=2",
        "--set",
        "n_steps=128",
        "--set",
        "neighbours=3",
        "--set",
        "pgd_steps=3",
    )
    assert code == 0, err
    stats = (tmp_path / "r" / "stats.csv").read_text().splitlines()
    assert len(stats) == 3 and "belief_ess" in stats[0]
    code, out, err = cli(
        "evaluate", "r", "--episodes", "3", "--n-envs", "2", "--attack", "none", "--attack", "mad", "--attack", "pgd"
    )
    assert code == 0, err
    assert "a3b-lstm-ppo" in out
    # the victim's own LSTM state tracking matches RecurrentPPO.predict's: a zero-ε attack changes nothing
    agent = acoe.load(tmp_path / "r")
    clean = agent.evaluate(episodes=4, seed=2, n_envs=2)
    from acoe.attacks.base import make_attack

    low, high = agent.input_bounds()
    zero = agent.evaluate(
        episodes=4, seed=2, n_envs=2, attack=make_attack("random", ThreatModel(0.0, low=low, high=high))
    )
    np.testing.assert_array_equal(clean.returns, zero.returns)
    code, _, err = cli("evaluate", "r", "--episodes", "1", "--attack", "timed")
    assert code == 2 and "does not support recurrent (LSTM) victims" in err
    code, _, err = cli(
        "train", "--env", "CartPole-v1", "--algo", "a3b-lstm-ppo", "--set", "smoothness_coef=0.1", "--out", "x"
    )
    assert code == 2 and "smoothness term is not available on the LSTM variants" in err


def test_a2b_lstm_ppo_on_a_continuous_env(tmp_path):
    cfg = resolve_config(
        "Pendulum-v1",
        "a2b-lstm-ppo",
        overrides={"n_envs": "2", "n_steps": "128", "n_minibatches": "2", "neighbours": "3"},
        extra={"steps": 256, "seed": 0},
    )
    result = train(cfg, tmp_path / "pend", progress=False)
    loaded = acoe.load(tmp_path / "pend")
    np.testing.assert_array_equal(
        result.agent.evaluate(episodes=2, seed=0).returns, loaded.evaluate(episodes=2, seed=0).returns
    )
    from acoe.evaluation.suite import run_suite

    (entry,) = run_suite(loaded, ["mad"], [0.1], episodes=2)
    assert np.isfinite(entry.result.mean)
