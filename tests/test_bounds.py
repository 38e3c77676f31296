"""acoe.bounds: IBP and CROWN-IBP contain every reachable output, are exact at ε 0, nest with the
box, fold margins and the dueling mean exactly, and work on SB3 policies as built."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from acoe import bounds as B
from acoe.bounds.crown import crown_ibp_layers
from acoe.core.errors import AcoeError
from acoe.policy.threat import ThreatModel

TOL = 1e-5
LR = lambda _: 1e-3  # noqa: E731


# -- helpers ----------------------------------------------------------------------------------
def samples(lo, hi, n=2000):
    """[N, n, *s]: n/2 uniform points and n/2 random corners of each box."""
    shape = (lo.shape[0], n // 2) + tuple(lo.shape[1:])
    lo_, span = lo.unsqueeze(1), (hi - lo).unsqueeze(1)
    uniform = lo_ + torch.rand(shape, dtype=lo.dtype) * span
    corners = lo_ + torch.randint(0, 2, shape).to(lo.dtype) * span
    return torch.cat([uniform, corners], dim=1)


def outputs_at(f, pts):
    n, k = pts.shape[:2]
    with torch.no_grad():
        return f(pts.reshape(n * k, *pts.shape[2:])).reshape(n, k, -1)


def pgd_extremes(f, lo, hi, steps=40):
    """(max, min) ``[N, out]`` of each output of f over each box (`bounds.attained_extremes`)."""
    return B.attained_extremes(f, lo, hi, steps, halve_every=10)


def assert_contains(f, lo, hi, low, up, n=2000):
    """Every sampled output and every PGD extreme of f over [lo, hi] lies in [low, up]."""
    y = outputs_at(f, samples(lo, hi, n))
    assert bool((y >= low.unsqueeze(1) - TOL).all()), float((low.unsqueeze(1) - y).max().detach())
    assert bool((y <= up.unsqueeze(1) + TOL).all()), float((y - up.unsqueeze(1)).max().detach())
    y_max, y_min = pgd_extremes(f, lo, hi)
    assert bool((y_max <= up + TOL).all() and (y_min >= low - TOL).all())
    assert bool((y_min <= y_max).all())


def mlp(act, dims=(6, 24, 24, 5), dtype=torch.float32):
    layers = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers.append(act())
    return nn.Sequential(*layers).to(dtype)


def cnn(padding_mode="zeros"):
    return nn.Sequential(
        nn.Conv2d(2, 4, 3, stride=2, padding=1, padding_mode=padding_mode),
        nn.ReLU(),
        nn.Conv2d(4, 3, 3),
        nn.Tanh(),
        nn.Flatten(),
        nn.Linear(12, 10),
        nn.ReLU(),
        nn.Linear(10, 3),
    )


def random_boxes(shape, n=6, eps=0.3, low=-1.0, high=1.0, dtype=torch.float32):
    """Boxes with per-coordinate radii in [0, eps], clipped to [low, high]."""
    x = (torch.rand((n,) + shape, dtype=dtype) * 2 - 1) * 0.95
    r = torch.rand((1,) + shape, dtype=dtype) * eps
    return x, B.box(x, r, low, high)


ACTS = [nn.Tanh, nn.ReLU, nn.Sigmoid, nn.LeakyReLU, nn.ELU]


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These tensors are tiny: one intra-op thread avoids spinning worker threads on busy CPUs."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


# -- containment ------------------------------------------------------------------------------
@pytest.mark.parametrize("act", ACTS, ids=lambda a: a.__name__)
def test_mlp_bounds_contain_samples_and_pgd_extremes(act):
    torch.manual_seed(0)
    net = mlp(act)
    _, (lo, hi) = random_boxes((6,))
    low, up = B.interval(net, lo, hi)
    assert low.shape == up.shape == (6, 5)
    assert_contains(net, lo, hi, low, up)
    c_low, c_up = B.bound(net, lo, hi, method="crown-ibp")
    assert_contains(net, lo, hi, c_low, c_up)
    assert bool((c_low >= low - 1e-6).all() and (c_up <= up + 1e-6).all())  # intersected with IBP
    if act in (nn.Tanh, nn.ReLU, nn.Sigmoid):  # the backward pass alone is sound too
        r_low, r_up = crown_ibp_layers(B.layers_of(net), lo, hi, intersect=False)
        assert_contains(net, lo, hi, r_low, r_up)


@pytest.mark.parametrize("padding_mode", ["zeros", "reflect"])
def test_cnn_bounds_contain_samples_and_pgd_extremes(padding_mode):
    torch.manual_seed(1)
    net = cnn(padding_mode)
    _, (lo, hi) = random_boxes((2, 8, 8), n=4, eps=0.2)
    for method in B.METHODS:
        low, up = B.bound(net, lo, hi, method=method)
        assert low.shape == (4, 3)
        assert_contains(net, lo, hi, low, up, n=1000)


def test_single_linear_layer_bounds_are_attained():
    """IBP is exact for one affine layer: the bound is the value at a corner of the box."""
    lin = nn.Linear(2, 1)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[2.0, -3.0]]))
        lin.bias.fill_(0.5)
    lo, hi = B.box(torch.tensor([[0.0, 1.0]]), torch.tensor([0.5, 0.25]))
    low, up = B.interval(lin, lo, hi)
    # 2·x1 − 3·x2 + 0.5 over x1 ∈ [−0.5, 0.5], x2 ∈ [0.75, 1.25]
    assert low.item() == pytest.approx(2 * -0.5 - 3 * 1.25 + 0.5)
    assert up.item() == pytest.approx(2 * 0.5 - 3 * 0.75 + 0.5)


@pytest.mark.parametrize(
    "layer",
    [nn.Linear(6, 4), nn.Conv2d(2, 3, 3, stride=2, padding=1), nn.Conv2d(2, 4, 2, groups=2, dilation=2)],
    ids=["linear", "conv", "conv-groups"],
)
def test_affine_layer_bounds_are_the_true_extremes(layer):
    """For one affine layer IBP is exact: sign-gradient steps reach the optimal corner. (Not so
    with reflect padding, where a border input enters one output twice.)"""
    torch.manual_seed(17)
    shape = (6,) if isinstance(layer, nn.Linear) else (2, 5, 5)
    net = nn.Sequential(layer, nn.Flatten())
    _, (lo, hi) = random_boxes(shape, n=3)
    low, up = B.interval(net, lo, hi)
    y_max, y_min = pgd_extremes(net, lo, hi)
    assert torch.allclose(y_max, up, atol=1e-5) and torch.allclose(y_min, low, atol=1e-5)


# -- exactness, nesting, dtypes, gradients ------------------------------------------------------
@pytest.mark.parametrize("method", B.METHODS)
def test_bounds_are_exact_at_zero_radius(method):
    torch.manual_seed(2)
    for net, shape in [(mlp(nn.Tanh), (6,)), (mlp(nn.ReLU), (6,)), (cnn(), (2, 8, 8))]:
        x = torch.randn((5,) + shape)
        low, up = B.bound(net, *B.box(x, 0.0), method=method)
        assert torch.equal(low, up)
        assert torch.allclose(low, net(x), atol=1e-6)


def test_nested_boxes_give_nested_bounds():
    torch.manual_seed(3)
    for net, shape in [(mlp(nn.Tanh), (6,)), (mlp(nn.ReLU), (6,)), (cnn(), (2, 8, 8))]:
        x = torch.rand((4,) + shape) * 2 - 1
        r = torch.rand((1,) + shape)
        prev = None
        for eps in [0.5, 0.3, 0.1, 0.03, 0.0]:
            with torch.no_grad():
                low, up = B.interval(net, *B.box(x, eps * r, -1.0, 1.0))
            if prev is not None:
                assert bool((low >= prev[0] - 1e-6).all() and (up <= prev[1] + 1e-6).all())
                assert float((up - low).sum()) < float((prev[1] - prev[0]).sum())
            prev = (low, up)


def test_float64_bounds():
    torch.manual_seed(4)
    net = mlp(nn.Tanh, dtype=torch.float64)
    _, (lo, hi) = random_boxes((6,), dtype=torch.float64)
    for method in B.METHODS:
        low, up = B.bound(net, lo, hi, method=method)
        assert low.dtype == up.dtype == torch.float64
        assert_contains(net, lo, hi, low, up, n=1000)
    x = lo[:2]
    assert torch.allclose(B.interval(net, x, x)[0], net(x), atol=1e-12, rtol=0)
    with pytest.raises(AcoeError, match="float32 but the Linear weights are torch.float64"):
        B.interval(net, lo.float(), hi.float())


@pytest.mark.parametrize("method", B.METHODS)
def test_gradients_flow_to_every_parameter(method):
    torch.manual_seed(5)
    net = mlp(nn.Tanh)
    x, (lo, hi) = random_boxes((6,))
    low, up = B.bound(net, lo, hi, method=method)
    margin = B.q_margin_lower(net, lo, hi, net(x).argmax(-1), method=method)
    ((up - low).sum() - margin.sum()).backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and bool(torch.isfinite(p.grad).all()), name
        assert float(p.grad.abs().sum()) > 0, name


def test_ibp_gradient_matches_finite_differences():
    torch.manual_seed(6)
    net = mlp(nn.Tanh, dims=(3, 4, 2), dtype=torch.float64)
    lo, hi = B.box(torch.randn(2, 3, dtype=torch.float64), 0.2)
    w0 = net[0].weight.detach().clone().requires_grad_(True)

    def width(w):
        l, u = B.ibp_layers([], *B.linear_box(w, net[0].bias, lo, hi))
        l, u = torch.tanh(l), torch.tanh(u)
        l, u = B.linear_box(net[2].weight, net[2].bias, l, u)
        return (u - l).sum()

    assert torch.autograd.gradcheck(width, (w0,))


# -- margins, certification, dueling ------------------------------------------------------------
def test_margin_fold_is_exact_for_one_linear_layer_and_beats_separate_bounds():
    lin = nn.Linear(2, 2)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0, 2.0], [3.0, -1.0]]))
        lin.bias.copy_(torch.tensor([0.0, 1.0]))
    lo, hi = torch.zeros(1, 2), torch.ones(1, 2)
    margin = B.q_margin_lower(lin, lo, hi, torch.tensor([0]))
    # Q0 − Q1 = −2·x1 + 3·x2 − 1, smallest at (1, 0); separately: lower Q0 = 0, upper Q1 = 4
    assert margin.tolist() == [[0.0, -3.0]]
    low, up = B.q_bounds(lin, lo, hi)
    assert (low[0, 0] - up[0, 1]).item() == -4.0


@pytest.mark.parametrize("method", B.METHODS)
def test_margin_bounds_contain_samples_and_beat_separate_bounds(method):
    torch.manual_seed(7)
    for net, shape in [(mlp(nn.ReLU), (6,)), (mlp(nn.Tanh), (6,)), (cnn(), (2, 8, 8))]:
        x, (lo, hi) = random_boxes(shape, n=5, eps=0.1)
        a = net(x).argmax(-1)
        margin = B.q_margin_lower(net, lo, hi, a, method=method)
        assert margin.shape == (5, net[-1].out_features)
        assert bool((margin[torch.arange(5), a] == 0).all())
        low, up = B.q_bounds(net, lo, hi, method=method)
        separate = low[torch.arange(5), a].unsqueeze(1) - up
        assert bool((margin >= separate - 1e-6).all())
        assert float((margin - separate).sum().detach()) > 0
        q = outputs_at(net, samples(lo, hi, 1000))
        diff = q[torch.arange(5), :, a].unsqueeze(-1) - q
        assert bool((diff >= margin.unsqueeze(1) - TOL).all())
        spec = B.margin_spec(a, net[-1].out_features, lo.dtype)  # the same through the generic entry point
        assert torch.allclose(B.bound(net, lo, hi, method=method, spec=spec)[0], margin, atol=1e-6)


@pytest.mark.parametrize("method", B.METHODS)
def test_spec_bounds_without_a_final_linear_layer(method):
    torch.manual_seed(16)
    net = nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 3), nn.Tanh())
    lo, hi = B.box(torch.randn(5, 4), 0.3)
    spec = torch.tensor([[1.0, -1.0, 0.0], [0.5, 0.5, 2.0]]).expand(5, 2, 3)
    low, up = B.bound(net, lo, hi, method=method, spec=spec)
    assert low.shape == (5, 2)
    y = outputs_at(net, samples(lo, hi, 1000))
    cy = torch.einsum("mo,nko->nkm", spec[0], y)
    assert bool((cy >= low.unsqueeze(1) - TOL).all() and (cy <= up.unsqueeze(1) + TOL).all())
    o_low, o_up = B.interval(net, lo, hi)  # interval arithmetic on the output box, by hand for row 0
    assert torch.allclose(B.bound(net, lo, hi, spec=spec)[0][:, 0], o_low[:, 0] - o_up[:, 1])


def test_certified_matches_hand_computed_threshold():
    lin = nn.Linear(1, 2)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0], [-1.0]]))
        lin.bias.zero_()
    x = torch.tensor([[0.5], [0.5], [-0.2]])
    radius = torch.tensor([[0.4], [0.6], [0.1]])
    lo, hi = B.box(x, radius)
    # Q0 − Q1 = 2x: action 0 is certified iff x − r > 0; action 1 iff x + r < 0
    assert B.certified(lin, lo, hi, torch.tensor([0, 0, 1])).tolist() == [True, False, True]
    assert B.certified(lin, lo, hi, torch.tensor([1, 1, 0])).tolist() == [False, False, False]


def test_certified_inputs_never_change_their_greedy_action():
    torch.manual_seed(8)
    net = mlp(nn.ReLU, dims=(4, 16, 3))
    x = torch.randn(64, 4)
    lo, hi = B.box(x, 0.02)
    a = net(x).argmax(-1)
    for method in B.METHODS:
        ok = B.certified(net, lo, hi, a, method=method)
        assert ok.dtype == torch.bool and ok.shape == (64,)
        assert 0 < int(ok.sum())
        acts = outputs_at(net, samples(lo[ok], hi[ok], 500)).argmax(-1)
        assert bool((acts == a[ok].unsqueeze(1)).all())


class Dueling(nn.Module):
    def __init__(self, n_in=5, n_actions=4):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(n_in, 16), nn.ReLU())
        self.value = nn.Sequential(nn.Linear(16, 8), nn.Tanh(), nn.Linear(8, 1))
        self.advantage = nn.Sequential(nn.Linear(16, 12), nn.ReLU(), nn.Linear(12, n_actions))

    def forward(self, x):
        h = self.trunk(x)
        adv = self.advantage(h)
        return self.value(h) + adv - adv.mean(-1, keepdim=True)


def test_dueling_fold_is_exact_at_zero_contains_samples_and_beats_separate_bounds():
    torch.manual_seed(9)
    net = Dueling()
    parts = (net.trunk, net.value, net.advantage)
    x = torch.randn(6, 5)
    low, up = B.dueling_q_bounds(*parts, *B.box(x, 0.0))
    assert torch.equal(low, up) and torch.allclose(low, net(x), atol=1e-6)
    lo, hi = B.box(x, 0.2)
    low, up = B.dueling_q_bounds(*parts, lo, hi)
    assert_contains(net, lo, hi, low, up)
    # V, A and mean(A) bounded apart and combined by interval arithmetic: looser
    h = B.interval(net.trunk, lo, hi)
    v_lo, v_up = B.interval(net.value, *h)
    a_lo, a_up = B.interval(net.advantage, *h)
    naive_lo = v_lo + a_lo - a_up.mean(-1, keepdim=True)
    naive_up = v_up + a_up - a_lo.mean(-1, keepdim=True)
    assert bool((low >= naive_lo - 1e-6).all() and (up <= naive_up + 1e-6).all())
    assert float((up - low).sum().detach()) < float((naive_up - naive_lo).sum().detach())
    # margins: V and mean(A) cancel, so they are the advantage stream's own margins
    a = net(x).argmax(-1)
    margin = B.dueling_margin_lower(*parts, lo, hi, a)
    assert bool((margin[torch.arange(6), a] == 0).all())
    assert bool((margin >= low[torch.arange(6), a].unsqueeze(1) - up - 1e-6).all())
    assert torch.allclose(margin, B.q_margin_lower(list(parts[0]) + list(parts[2]), lo, hi, a), atol=1e-5)
    q = outputs_at(net, samples(lo, hi, 1000))
    diff = q[torch.arange(6), :, a].unsqueeze(-1) - q
    assert bool((diff >= margin.unsqueeze(1) - TOL).all())


# -- CROWN-IBP ------------------------------------------------------------------------------------
@pytest.mark.parametrize("act", [nn.ReLU, nn.Tanh, nn.Sigmoid], ids=lambda a: a.__name__)
def test_relaxations_enclose_the_activation(act):
    torch.manual_seed(10)
    centre = torch.randn(2000) * 3
    width = torch.cat([torch.rand(1000) * 4, torch.rand(500) * 1e-4, torch.zeros(500)])
    l, u = centre - width / 2, centre + width / 2
    a_l, b_l, a_u, b_u = B.relaxation(act(), l, u)
    z = l + torch.rand(16, 2000) * (u - l)
    f = act()(z)
    assert bool((a_l * z + b_l <= f + 1e-6).all() and (f <= a_u * z + b_u + 1e-6).all())


def test_tanh_relaxation_on_a_convex_interval_is_chord_above_tangent_below():
    l, u = torch.tensor([-2.0]), torch.tensor([-1.0])
    a_l, b_l, a_u, b_u = B.relaxation(nn.Tanh(), l, u)
    chord = float(torch.tanh(u) - torch.tanh(l))
    assert a_u.item() == pytest.approx(chord)
    assert (a_u * l + b_u).item() == pytest.approx(np.tanh(-2.0))
    assert a_l.item() == pytest.approx(1 - np.tanh(-1.5) ** 2)
    assert (a_l * -1.5 + b_l).item() == pytest.approx(np.tanh(-1.5))


def test_crown_ibp_is_tighter_than_ibp_on_deep_mlps_at_small_radius():
    torch.manual_seed(11)
    for act in (nn.ReLU, nn.Tanh):
        net = mlp(act, dims=(6, 32, 32, 32, 4))
        lo, hi = B.box(torch.randn(8, 6), 0.02)
        low, up = B.interval(net, lo, hi)
        c_low, c_up = crown_ibp_layers(B.layers_of(net), lo, hi, intersect=False)
        assert float((c_up - c_low).mean().detach()) < 0.8 * float((up - low).mean().detach())


# -- the box --------------------------------------------------------------------------------------
def test_box_hand_computed_and_from_a_threat_model():
    x = torch.tensor([[0.5, 0.95], [0.02, 0.5]])
    lo, hi = B.box(x, torch.tensor([0.1, 0.1]), 0.0, 1.0)
    assert torch.allclose(lo, torch.tensor([[0.4, 0.85], [0.0, 0.4]]))
    assert torch.allclose(hi, torch.tensor([[0.6, 1.0], [0.12, 0.6]]))
    threat = ThreatModel(0.1, low=0.0, high=1.0, units="raw", scale=np.array([1.0, 0.5], dtype=np.float32))
    lo, hi = B.box(x, threat)
    assert torch.allclose(lo, torch.tensor([[0.4, 0.9], [0.0, 0.45]]))
    assert torch.allclose(hi, torch.tensor([[0.6, 1.0], [0.12, 0.55]]))
    t_lo, t_hi = threat.box(x)
    assert torch.equal(lo, t_lo) and torch.equal(hi, t_hi)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: B.box(torch.zeros(2, 3), -0.1), "non-negative"),
        (lambda: B.box(torch.zeros(2, 3), torch.ones(4)), "does not broadcast"),
        (lambda: B.box(torch.zeros(2, 3), "0.1"), "ThreatModel or a radius"),
        (lambda: B.interval(nn.Linear(3, 2), torch.ones(2, 3), torch.zeros(2, 3)), "empty box"),
        (lambda: B.interval(nn.Linear(3, 2), torch.zeros(2, 3), torch.zeros(2, 4)), "different shapes"),
        (lambda: B.interval(nn.Linear(3, 2), torch.zeros(2, 4), torch.zeros(2, 4)), r"do not fit Linear\(3, 2\)"),
        (lambda: B.interval(nn.Linear(3, 2), torch.full((2, 3), -np.inf), torch.zeros(2, 3)), "finite"),
        (
            lambda: B.interval(nn.Sequential(nn.Linear(3, 3), nn.Softmax(-1)), torch.zeros(1, 3), torch.zeros(1, 3)),
            "does not support Softmax layers",
        ),
        (lambda: B.interval(nn.LSTM(3, 3), torch.zeros(1, 3), torch.zeros(1, 3)), "does not support LSTM layers"),
        (lambda: B.bound(nn.Linear(3, 2), torch.zeros(1, 3), torch.zeros(1, 3), method="crown"), "did you mean"),
        (
            lambda: B.q_margin_lower(
                nn.Sequential(nn.Linear(3, 2), nn.ReLU()), torch.zeros(1, 3), torch.zeros(1, 3), [0]
            ),
            "last layer is nn.Linear, not ReLU",
        ),
        (lambda: B.q_margin_lower(nn.Linear(3, 2), torch.zeros(1, 3), torch.zeros(1, 3), [2]), r"in \[0, 2\)"),
        (lambda: B.q_margin_lower(nn.Linear(3, 2), torch.zeros(1, 3), torch.zeros(1, 3), [0.0]), "integer"),
        (lambda: B.q_margin_lower(nn.Linear(3, 2), torch.zeros(2, 3), torch.zeros(2, 3), [0]), "one action per box"),
    ],
)
def test_bad_input_is_a_one_line_acoe_error(call, match):
    with pytest.raises(AcoeError, match=match) as info:
        call()
    assert "\n" not in str(info.value)


# -- SB3 policies ------------------------------------------------------------------------------------
def _actor_out(policy, obs):
    """action_net's output the way SB3's `get_distribution` computes it (shared extractor or not)."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    features = super(ActorCriticPolicy, policy).extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
@pytest.mark.parametrize("method", B.METHODS)
def test_sb3_ppo_policy_bounds_contain_outputs(env_id, method):
    import gymnasium as gym
    from stable_baselines3.common.policies import ActorCriticPolicy

    torch.manual_seed(12)
    env = gym.make(env_id)
    policy = ActorCriticPolicy(
        env.observation_space,
        env.action_space,
        LR,
        net_arch=dict(pi=[32, 32], vf=[16]),
        share_features_extractor=env_id == "CartPole-v1",
    )
    obs = torch.as_tensor(np.stack([env.observation_space.sample() for _ in range(6)])).float()
    lo, hi = B.box(obs, 0.05)
    low, up = B.policy_output_bounds(policy, lo, hi, method=method)
    assert low.shape == (6, env.action_space.shape[0] if env_id == "Pendulum-v1" else 2)
    assert_contains(lambda s: _actor_out(policy, s), lo, hi, low, up, n=1000)
    if env_id == "Pendulum-v1":  # the Gaussian mean SB3's own distribution uses
        with torch.no_grad():
            mean = policy.get_distribution(obs).distribution.mean
        assert bool((mean >= low - TOL).all() and (mean <= up + TOL).all())
    v_low, v_up = B.value_bounds(policy, lo, hi, method=method)
    assert v_low.shape == (6,)
    assert_contains(policy.predict_values, lo, hi, v_low.unsqueeze(1), v_up.unsqueeze(1), n=1000)
    x0 = B.policy_output_bounds(policy, obs, obs, method=method)
    assert torch.allclose(x0[0], _actor_out(policy, obs), atol=1e-6) and torch.equal(*x0)
    with pytest.raises(AcoeError, match="policy_output_bounds"):
        B.interval(policy, lo, hi)


def test_sb3_mlp_extractor_interval_and_shared_layers():
    from stable_baselines3.common.torch_layers import MlpExtractor

    torch.manual_seed(13)
    ext = MlpExtractor(4, dict(pi=[8], vf=[6, 6]), nn.Tanh, device="cpu")
    lo, hi = B.box(torch.randn(5, 4), 0.1)
    (pi_lo, pi_hi), (vf_lo, vf_hi) = B.interval(ext, lo, hi)
    assert pi_lo.shape == (5, 8) and vf_lo.shape == (5, 6)
    assert_contains(ext.forward_actor, lo, hi, pi_lo, pi_hi, n=500)
    assert_contains(ext.forward_critic, lo, hi, vf_lo, vf_hi, n=500)
    ext.shared_net = nn.Sequential(nn.Linear(4, 4), nn.ReLU())  # older SB3 layouts
    (pi_lo, pi_hi), _ = B.interval(ext, lo, hi)
    assert_contains(lambda s: ext.policy_net(ext.shared_net(s)), lo, hi, pi_lo, pi_hi, n=500)
    with pytest.raises(AcoeError, match="two outputs"):
        B.bound(ext, lo, hi)


@pytest.mark.parametrize("method", B.METHODS)
def test_sb3_dqn_mlp_policy_q_and_margin_bounds(method):
    import gymnasium as gym
    from stable_baselines3.dqn.policies import DQNPolicy

    torch.manual_seed(14)
    env = gym.make("CartPole-v1")
    policy = DQNPolicy(env.observation_space, env.action_space, LR, net_arch=[32, 32])
    obs = torch.as_tensor(np.stack([env.observation_space.sample() for _ in range(6)])).float().clamp(-3, 3)
    lo, hi = B.box(obs, 0.05)
    low, up = B.q_bounds(policy, lo, hi, method=method)
    assert low.shape == (6, 2)
    assert_contains(policy.q_net, lo, hi, low, up, n=1000)
    a = policy.q_net(obs).argmax(-1)
    margin = B.q_margin_lower(policy, lo, hi, a, method=method)
    q = outputs_at(policy.q_net, samples(lo, hi, 1000))
    assert bool((q[torch.arange(6), :, a].unsqueeze(-1) - q >= margin.unsqueeze(1) - TOL).all())
    assert torch.equal(B.q_bounds(policy.q_net, lo, hi, method=method)[0], low)  # QNetwork alone
    with pytest.raises(AcoeError, match="q_bounds"):
        B.interval(policy, lo, hi)


@pytest.mark.parametrize("method", B.METHODS)
def test_sb3_cnn_policies_take_0_255_inputs(method):
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticCnnPolicy
    from stable_baselines3.dqn.policies import CnnPolicy

    torch.manual_seed(15)
    image = spaces.Box(0, 255, (2, 36, 36), np.uint8)
    q_policy = CnnPolicy(image, spaces.Discrete(4), LR, net_arch=[16], features_extractor_kwargs=dict(features_dim=16))
    ppo = ActorCriticCnnPolicy(image, spaces.Discrete(3), LR, features_extractor_kwargs=dict(features_dim=16))
    x = torch.rand(3, 2, 36, 36)  # policy inputs in [0, 1]
    lo, hi = B.box(x, 4 / 255, 0.0, 1.0)
    lo255, hi255 = lo * 255, hi * 255  # what Victim._sb3_obs feeds the SB3 network
    exact = B.q_bounds(q_policy, x * 255, x * 255, method=method)
    assert torch.allclose(exact[0], q_policy.q_net(x * 255), atol=1e-5) and torch.equal(*exact)
    low, up = B.q_bounds(q_policy, lo255, hi255, method=method)
    assert_contains(q_policy.q_net, lo255, hi255, low, up, n=200)
    a = q_policy.q_net(x * 255).argmax(-1)
    margin = B.q_margin_lower(q_policy, lo255, hi255, a, method=method)
    assert bool((margin >= low[torch.arange(3), a].unsqueeze(1) - up - 1e-5).all())
    low, up = B.policy_output_bounds(ppo, lo255, hi255, method=method)
    assert_contains(lambda s: _actor_out(ppo, s), lo255, hi255, low, up, n=200)
