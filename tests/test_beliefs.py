"""Beliefs: exact values on hand-built policies, invariants, numerical guards."""

import math

import pytest
import torch

from acoe.algorithms.cacoe.beliefs import a2b, a3b, a3b_scores, neighbourhood, surrogate, uniform
from acoe.core.errors import AcoeError
from acoe.policy.threat import ThreatModel
from acoe.policy.victim import ActionDist

D = torch.float64


class LinearGaussian:
    """μ(s) = W s + b, fixed σ: KL between two states is Σ_a (W(s − s'))_a² / (2σ_a²)."""

    kind = "gaussian"

    def __init__(self, W, b, sigma):
        self.W, self.b, self.log_std = torch.tensor(W, dtype=D), torch.tensor(b, dtype=D), math.log(sigma)

    def dist(self, x):
        mean = x.to(D) @ self.W.T + self.b
        return ActionDist(mean=mean, log_std=torch.full_like(mean, self.log_std))


class LinearCategorical:
    kind = "categorical"

    def __init__(self, W):
        self.W = torch.tensor(W, dtype=D)

    def dist(self, x):
        return ActionDist(logits=x.to(D) @ self.W.T)


class Constant:
    kind = "categorical"

    def dist(self, x):
        return ActionDist(logits=torch.zeros(len(x), 3, dtype=x.dtype) + 0 * x.sum(-1, keepdim=True))


class MLP:
    kind = "gaussian"

    def __init__(self, dim=5, act=2, seed=0):
        torch.manual_seed(seed)
        self.net = torch.nn.Sequential(torch.nn.Linear(dim, 16), torch.nn.Tanh(), torch.nn.Linear(16, act)).double()

    def dist(self, x):
        mean = self.net(x.to(D))
        return ActionDist(mean=mean, log_std=torch.full_like(mean, -0.5))


def _softmax(values, t):
    e = [math.exp(v / t) for v in values]
    return [v / sum(e) for v in e]


GAUSS = LinearGaussian([[1.0, -2.0]], [0.3], sigma=0.5)
X_OBS = torch.zeros(1, 2, dtype=D)
POINTS = torch.tensor([[[0.1, 0.0], [0.0, 0.1], [-0.05, 0.05]]], dtype=D)
# Δμ = W (s − s_o) = 0.1, −0.2, −0.15; KL = Δμ² / (2 · 0.25)
KLS = [0.1**2 / 0.5, 0.2**2 / 0.5, 0.15**2 / 0.5]


def test_a2b_exact_gaussian():
    b = a2b(GAUSS, X_OBS, POINTS)
    torch.testing.assert_close(b.scores[0], torch.tensor(KLS, dtype=D), atol=1e-12, rtol=0)
    torch.testing.assert_close(b.weights[0], torch.tensor(_softmax(KLS, 1.0), dtype=D), atol=1e-6, rtol=0)


def test_a3b_exact_gaussian_with_pgd_surrogate():
    eps = 0.1
    # the worst case in the ball around s moves μ by ε·‖w‖₁ = 0.3: KL = 0.3² / 0.5 = 0.18 for every s
    b = a3b(
        GAUSS, X_OBS, POINTS, ThreatModel(eps), steps=50, temperature=0.01, generator=torch.Generator().manual_seed(0)
    )
    z = [k / 0.18 for k in KLS]
    torch.testing.assert_close(b.scores[0], torch.tensor(z, dtype=D), atol=1e-9, rtol=0)
    torch.testing.assert_close(b.weights[0], torch.tensor(_softmax(z, 0.01), dtype=D), atol=1e-6, rtol=0)
    assert not b.clamped.any()


def test_surrogate_finds_the_worst_vertex():
    nu = surrogate(GAUSS, POINTS, ThreatModel(0.1), steps=50, generator=torch.Generator().manual_seed(1))
    delta = (nu - POINTS)[0]
    assert torch.allclose(delta.abs(), torch.full_like(delta, 0.1))
    assert torch.all(delta[:, 0] * delta[:, 1] < 0)  # along ±(1, −1), the sign pattern of w = (1, −2)


def test_a2b_and_a3b_exact_categorical():
    pol = LinearCategorical([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])
    x_obs = torch.tensor([[0.2, -0.1]], dtype=D)
    pts = torch.tensor([[[0.25, -0.1], [0.2, 0.0], [0.1, -0.2]]], dtype=D)
    nu = torch.tensor([[[0.35, 0.0], [0.3, 0.1], [0.2, -0.3]]], dtype=D)

    def probs(s):
        logits = [s[0], s[1], -s[0] - s[1]]
        e = [math.exp(v) for v in logits]
        return [v / sum(e) for v in e]

    def kl(p, q):
        return sum(a * math.log(a / b) for a, b in zip(p, q))

    po = probs(x_obs[0].tolist())
    a2b_scores = [kl(probs(s), po) for s in pts[0].tolist()]
    b = a2b(pol, x_obs, pts, temperature=0.5)
    torch.testing.assert_close(b.weights[0], torch.tensor(_softmax(a2b_scores, 0.5), dtype=D), atol=1e-6, rtol=0)
    z = [kl(po, probs(s)) / kl(probs(v), probs(s)) for s, v in zip(pts[0].tolist(), nu[0].tolist())]
    b3 = a3b_scores(pol, x_obs, pts, nu, temperature=0.05)
    torch.testing.assert_close(b3.scores[0], torch.tensor(z, dtype=D), atol=1e-9, rtol=0)
    torch.testing.assert_close(b3.weights[0], torch.tensor(_softmax(z, 0.05), dtype=D), atol=1e-6, rtol=0)


@pytest.mark.parametrize("method", ["a2b", "a3b"])
def test_invariants_on_a_random_policy(method):
    pol = MLP()
    threat = ThreatModel(0.2)
    x = torch.randn(7, 5, dtype=D, generator=torch.Generator().manual_seed(0))
    pts = neighbourhood(x, threat, 6, generator=torch.Generator().manual_seed(1))
    belief = (
        a2b(pol, x, pts)
        if method == "a2b"
        else a3b(pol, x, pts, threat, steps=10, generator=torch.Generator().manual_seed(2))
    )
    w = belief.weights
    assert w.shape == (7, 6) and w.dtype == D
    assert torch.all(torch.isfinite(w)) and torch.all(w >= 0)
    torch.testing.assert_close(w.sum(-1), torch.ones(7, dtype=D))
    assert torch.all((belief.ess > 0) & (belief.ess <= 1 + 1e-12))


def test_permutation_equivariance_and_batching():
    threat = ThreatModel(0.1)
    x = torch.tensor([[0.0, 0.0], [0.5, -0.3]], dtype=D)
    pts = neighbourhood(x, threat, 5, generator=torch.Generator().manual_seed(0))
    perm = torch.tensor([3, 0, 4, 1, 2])
    for method in (
        lambda p, xs: a2b(GAUSS, xs, p),
        lambda p, xs: a3b(GAUSS, xs, p, threat, generator=torch.Generator().manual_seed(5)),
    ):
        w = method(pts, x).weights
        torch.testing.assert_close(method(pts[:, perm], x).weights, w[:, perm], atol=1e-12, rtol=0)
        rows = torch.cat([method(pts[i : i + 1], x[i : i + 1]).weights for i in range(2)])
        torch.testing.assert_close(rows, w, atol=1e-12, rtol=0)


def test_constant_policy_gives_uniform_beliefs():
    threat = ThreatModel(0.1)
    x = torch.randn(4, 3, dtype=D)
    pts = neighbourhood(x, threat, 8)
    for b in (a2b(Constant(), x, pts), a3b(Constant(), x, pts, threat, steps=5)):
        torch.testing.assert_close(b.weights, torch.full((4, 8), 1 / 8, dtype=D))
    assert a3b(Constant(), x, pts, threat, steps=5).clamped.all()
    torch.testing.assert_close(uniform(pts).weights, torch.full((4, 8), 1 / 8, dtype=D))


def test_tiny_float32_kls_stay_finite():
    """A freshly initialized policy (KLs ≈ 1e-7) in float32 inputs still gives valid beliefs."""
    pol = MLP(seed=3)
    pol.net[2].weight.data *= 1e-4
    threat = ThreatModel(0.01)
    x = torch.randn(16, 5)
    pts = neighbourhood(x, threat, 10)
    b = a3b(pol, x, pts, threat, steps=5)
    assert torch.all(torch.isfinite(b.weights))
    torch.testing.assert_close(b.weights.sum(-1), torch.ones(16, dtype=D))


def test_temperature_one_is_nearly_uniform_and_small_t_sharpens():
    threat = ThreatModel(0.1)
    x = torch.zeros(1, 2, dtype=D)
    pts = neighbourhood(x, threat, 10, generator=torch.Generator().manual_seed(3))
    literal = a3b(GAUSS, x, pts, threat, temperature=1.0)
    sharp = a3b(GAUSS, x, pts, threat, temperature=0.01)
    # s_o lies in the ball around every s, so z ∈ [0, 1] and T = 1 weights differ by at most e×
    assert torch.all((literal.scores >= 0) & (literal.scores <= 1 + 1e-9))
    assert literal.weights.max() / literal.weights.min() <= math.e + 1e-9
    assert sharp.stats()["ess"] < 0.5 < literal.stats()["ess"]


def test_neighbourhoods():
    threat = ThreatModel(0.1, low=-1.0, high=1.0)
    x = torch.tensor([[0.95, 0.0, -0.5]], dtype=D)
    pts = neighbourhood(x, threat, 50, include_observed=True)
    assert pts.shape == (1, 50, 3) and torch.equal(pts[:, 0], x)
    assert torch.all((pts - x.unsqueeze(1)).abs() <= 0.1 + 1e-12) and torch.all(pts <= 1.0)
    ref = neighbourhood(x, threat, 20, scheme="reference")
    # each coordinate moves by ε·softmax(u)_i·s_i: same sign as s, at most ε·|s|
    delta = ref - x.unsqueeze(1)
    assert torch.all(delta * x.unsqueeze(1) >= 0) and torch.all(delta.abs() <= 0.1 * x.abs().unsqueeze(1) + 1e-12)
    with pytest.raises(AcoeError, match="unknown neighbourhood scheme"):
        neighbourhood(x, threat, 3, scheme="gaussian")
    with pytest.raises(AcoeError, match="n ≥ 1"):
        neighbourhood(x, threat, 0)


class Identity:
    """μ(s) = s, σ = 1: KL(π(s) ‖ π(s_o)) = ‖s − s_o‖² / 2, NaN/∞ inputs give NaN/∞ KLs."""

    kind = "gaussian"

    def dist(self, x):
        mean = x.to(D)
        return ActionDist(mean=mean, log_std=torch.zeros_like(mean))


def test_a2b_is_exact_beyond_the_old_score_clip():
    """σ = 1e-6: every KL exceeds 1e6, yet the softmax is the formula's, not uniform."""
    tiny = LinearGaussian([[1.0, -2.0]], [0.3], sigma=1e-6)
    b = a2b(tiny, X_OBS, POINTS)
    kls = [d**2 / 2e-12 for d in (0.1, 0.2, 0.15)]  # 5e9, 2e10, 1.125e10: differences ≫ T = 1
    torch.testing.assert_close(b.scores[0], torch.tensor(kls, dtype=D), rtol=1e-9, atol=0)
    assert b.weights[0].tolist() == [0.0, 1.0, 0.0]
    # two KLs 1 nat apart at 2e7: the weights are softmax([0, 1]), exact
    one_d = LinearGaussian([[1.0]], [0.0], sigma=1e-6)
    pts = torch.tensor([[[math.sqrt(2e7 * 2e-12)], [math.sqrt((2e7 + 1) * 2e-12)]]], dtype=D)
    w = a2b(one_d, torch.zeros(1, 1, dtype=D), pts).weights[0]
    torch.testing.assert_close(w, torch.tensor([1 / (1 + math.e), math.e / (1 + math.e)], dtype=D), atol=1e-6, rtol=0)
    assert not b.nonfinite.any() and b.stats()["nonfinite"] == 0.0


def test_nonfinite_scores_fall_back_and_are_counted():
    x = torch.zeros(2, 1, dtype=D)
    nan, inf = float("nan"), float("inf")
    pts = torch.tensor([[[0.2], [nan], [0.4], [0.0]], [[0.2], [inf], [inf], [0.4]]], dtype=D)
    b = a2b(Identity(), x, pts, temperature=0.1)
    # row 0: the NaN counts as score 0 (like s_o itself); row 1: the two +∞ share the weight
    torch.testing.assert_close(
        b.weights[0], torch.tensor(_softmax([0.02, 0.0, 0.08, 0.0], 0.1), dtype=D), atol=1e-12, rtol=0
    )
    assert b.weights[1].tolist() == [0.0, 0.5, 0.5, 0.0]
    assert b.nonfinite.tolist() == [[False, True, False, False], [False, True, True, False]]
    assert b.stats()["nonfinite"] == 3 / 8
    assert torch.all(torch.isfinite(b.weights)) and torch.all(b.weights >= 0)
    torch.testing.assert_close(b.weights.sum(-1), torch.ones(2, dtype=D))


NU = POINTS + torch.tensor([0.1, -0.1], dtype=D)  # the worst vertex around each point: Δμ = 0.3, KL 0.18


@pytest.mark.parametrize("scale", [1e-3, 1e-6, 1e-9])
def test_a3b_scores_are_invariant_to_scaling_the_kls(scale):
    """A near-flat policy (W·scale: every KL × scale²) gives the same z as the original."""
    nu = NU.clone()
    nu[0, 2] = POINTS[0, 2]  # a surrogate that did not move: denominator 0, floored
    flat = LinearGaussian([[scale, -2 * scale]], [0.3], sigma=0.5)
    ref, low = a3b_scores(GAUSS, X_OBS, POINTS, nu), a3b_scores(flat, X_OBS, POINTS, nu)
    z = [KLS[0] / 0.18, KLS[1] / 0.18, KLS[2] / (1e-8 * 0.18)]  # floor: 1e-8 × the row's largest
    torch.testing.assert_close(ref.scores[0], torch.tensor(z, dtype=D), rtol=1e-9, atol=0)
    torch.testing.assert_close(low.scores, ref.scores, rtol=1e-6, atol=0)
    torch.testing.assert_close(low.weights, ref.weights, rtol=0, atol=1e-9)
    assert ref.clamped.tolist() == low.clamped.tolist() == [[False, False, True]]


def test_a3b_is_invariant_to_a_tiny_eps():
    """Shrinking ε, the neighbourhood and the surrogate's ball by 1e-5 scales every KL by 1e-10."""
    g = lambda: torch.Generator().manual_seed(0)  # noqa: E731
    big = a3b(GAUSS, X_OBS, POINTS, ThreatModel(0.1), steps=50, generator=g())
    small = a3b(GAUSS, X_OBS, POINTS * 1e-5, ThreatModel(1e-6), steps=50, generator=g())
    torch.testing.assert_close(big.scores[0], torch.tensor([k / 0.18 for k in KLS], dtype=D), atol=1e-9, rtol=0)
    torch.testing.assert_close(small.scores, big.scores, rtol=1e-6, atol=0)
    assert not small.clamped.any()


def test_each_belief_keeps_its_own_temperature():
    from acoe.runs.config import resolve_config

    assert resolve_config("Hopper-v5", "a3b-ppo").hp.temperature == 0.01
    assert resolve_config("Hopper-v5", "a2b-ppo", overrides={"profile": "reference"}).hp.temperature == 1.0
    assert resolve_config("Hopper-v5", "a3b-ppo", overrides={"belief": "a2b"}).hp.temperature == 1.0
    assert resolve_config("Hopper-v5", "a2b-ppo", overrides={"belief": "a3b"}).hp.temperature == 0.01
    assert resolve_config("CartPole-v1", "a3b-dqn", overrides={"belief": "a2b"}).hp.temperature == 1.0
    assert resolve_config("Hopper-v5", "a3b-lstm-ppo", overrides={"belief": "a2b"}).hp.temperature == 1.0
    mine = resolve_config("Hopper-v5", "a2b-ppo", overrides={"profile": "reference", "temperature": "0.05"}).hp
    assert mine.temperature == 0.05


# -- the surrogate's graph-free gradient: bit for bit the autograd path ------------------------------
def _hopper_victim():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from acoe.policy.inputs import PolicyInput
    from acoe.policy.victim import Victim

    model = PPO(
        "MlpPolicy",
        make_vec_env("Hopper-v5", n_envs=1, seed=0),
        seed=0,
        n_steps=64,
        batch_size=64,
        device="cpu",
        policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh},
    )
    with torch.no_grad():
        model.policy.log_std.copy_(torch.tensor([-0.5, 0.0, 0.3]))
    return Victim(model, PolicyInput.from_model(model))


def test_surrogate_kl_by_hand_is_autograds_bit_for_bit(monkeypatch):
    from acoe.algorithms.cacoe.beliefs import _RowsKL

    victim = _hopper_victim()
    g = torch.Generator().manual_seed(0)
    pts = torch.randn(256, 6, 11, generator=g)
    threat = ThreatModel(0.1, low=-10.0, high=10.0)
    flat = pts.flatten(0, 1)
    with torch.no_grad():
        clean = victim.dist(flat)
    objective = _RowsKL(victim, clean)
    vg = objective.value_and_grad()
    rows = torch.arange(0, len(flat), 3)
    v = flat[rows] + 0.05 * torch.randn(flat[rows].shape, generator=g)
    vs = v.clone().requires_grad_(True)
    ref = objective(vs, rows)
    (ref_grad,) = torch.autograd.grad(ref.sum(), vs)
    value, grad = vg(v, rows)
    assert torch.equal(value, ref.detach()) and torch.equal(grad, ref_grad)
    fast = surrogate(victim, pts, threat, 30, 0.05, torch.Generator().manual_seed(1))
    monkeypatch.setattr(_RowsKL, "value_and_grad", lambda self: None)  # autograd's path
    assert torch.equal(surrogate(victim, pts, threat, 30, 0.05, torch.Generator().manual_seed(1)), fast)
