"""EXP3 (Protected's test-time adaptation): the update by hand, concentration on a bandit with a
known best arm within the rounds its drift bound states, reproducibility, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acoe.core.errors import AcoeError
from acoe.evaluation.exp3 import EXP3


def test_first_update_hand_computed():
    alg = EXP3(k=2, rounds=100, lr=2.0, normalizer=6000.0)
    eta = 2.0 * math.sqrt(math.log(2) / 200)
    assert (alg.eta, alg.gamma) == pytest.approx((eta, eta / 2))
    np.testing.assert_allclose(alg.probs(), [0.5, 0.5])
    alg.update(0, 3000.0)
    w0 = math.exp(eta * 0.5 / (0.5 + eta / 2))  # the code's multiplicative form, w starting at 1
    np.testing.assert_allclose(alg.probs(), [w0 / (w0 + 1), 1 / (w0 + 1)], rtol=1e-12)


def _play(seed: int, rounds: int, means=(0.2, 0.5, 0.8), horizon: int = 2000) -> EXP3:
    alg = EXP3(k=len(means), rounds=horizon, lr=5.0, normalizer=1.0, seed=seed)
    env = np.random.default_rng(1000 + seed)
    for _ in range(rounds):
        arm = alg.sample()
        alg.update(arm, float(env.random() < means[arm]))
    return alg


@pytest.mark.parametrize("seed", range(5))
def test_weights_concentrate_on_the_best_arm_within_the_drift_bound(seed):
    """Δ = 0.3, K = 3, η = 5·√(ln 3 / (3·2000)): p_best ≥ 0.9 is expected after
    t* = ln((K − 1)/0.1) / (η·Δ) ≈ 148 rounds; allow 4·t* for the noise of single draws."""
    alg = _play(seed, 0)
    t_star = math.log(2 / 0.1) / (alg.eta * 0.3)
    assert 140 < t_star < 160
    assert _play(seed, 20).probs()[2] < 0.9  # not yet: it has to learn it
    assert _play(seed, int(4 * t_star)).probs()[2] >= 0.9


def test_same_seed_same_rounds_and_a_saved_state_continues_them():
    a, b = _play(3, 300), _play(3, 300)
    np.testing.assert_array_equal(a.probs(), b.probs())
    saved = a.state_dict()
    first = [a.sample() for _ in range(20)]
    c = EXP3(k=3, rounds=2000, lr=5.0, seed=99)
    c.load_state_dict(saved)
    assert [c.sample() for _ in range(20)] == first
    np.testing.assert_array_equal(c.probs(), b.probs())


def test_long_horizons_do_not_overflow():
    alg = EXP3(k=2, rounds=1, lr=50.0, normalizer=1.0)
    for _ in range(10_000):
        alg.update(0, 1.0)
    assert np.isfinite(alg.probs()).all() and alg.probs()[0] == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"k": 0, "rounds": 5}, "at least one arm"),
        ({"k": 3, "rounds": 0}, "at least one round"),
        ({"k": 3, "rounds": 5, "lr": 0.0}, "must be positive"),
    ],
)
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(AcoeError, match=match):
        EXP3(**kwargs)
    with pytest.raises(AcoeError, match="not in 0..2"):
        EXP3(k=3, rounds=5).update(3, 1.0)
