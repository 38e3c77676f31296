"""`MLPHead`: a policy's action head run forward and differentiated by hand, and PA-AD's actor on it.

The hand path must give autograd's numbers (up to float rounding) and the same perturbations; it
must refuse every network that is not a plain Linear/activation stack.
"""

import pytest
import torch
import torch.nn as nn
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

from acoe.attacks.learned import paad_actor
from acoe.policy.inputs import PolicyInput
from acoe.policy.mlp_backprop import MLPHead
from acoe.policy.threat import ThreatModel
from acoe.policy.victim import Victim


def _ppo(env_id: str, activation=nn.Tanh, arch=(64, 64), seed=0):
    env = make_vec_env(env_id, n_envs=1, seed=seed)
    return PPO(
        "MlpPolicy",
        env,
        seed=seed,
        n_steps=64,
        batch_size=64,
        device="cpu",
        policy_kwargs={"activation_fn": activation, "net_arch": list(arch)},
    )


def _victim(model):
    return Victim(model, PolicyInput.from_model(model))


@pytest.mark.parametrize("activation", [nn.Tanh, nn.ReLU])
@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_forward_and_input_gradient_equal_autograd(env_id, activation):
    model = _ppo(env_id, activation, arch=(32, 16, 8))
    victim = _victim(model)
    head = victim.mlp_head()
    assert head is not None and [a for _, _, a in head.layers] == [ACT[activation]] * 3 + [None]
    torch.manual_seed(1)
    x = torch.randn(7, *model.observation_space.shape, dtype=torch.float64)
    out, kept = head.forward(x)
    dist = victim.dist(x)
    ref = dist.mean if dist.is_gaussian else dist.logits
    assert torch.allclose(out, ref, atol=1e-6)
    g_out = torch.randn_like(out)
    xs = x.clone().requires_grad_(True)
    d = victim.dist(xs)
    ((d.mean if d.is_gaussian else d.logits) * g_out).sum().backward()
    assert torch.allclose(head.input_grad(kept, g_out).double(), xs.grad, atol=1e-6)


ACT = {nn.Tanh: "tanh", nn.ReLU: "relu"}


def test_paad_actor_by_hand_gives_the_autograd_perturbation(monkeypatch):
    model = _ppo("Pendulum-v1")
    victim = _victim(model)
    threat = ThreatModel(0.2, low=-8.0, high=8.0)
    torch.manual_seed(2)
    x = torch.randn(64, 3) * 2
    direction = torch.nn.functional.normalize(torch.randn(64, 1), dim=-1)
    fast = paad_actor(victim, threat, x, direction, 10, torch.Generator().manual_seed(5))
    monkeypatch.setattr(Victim, "mlp_head", lambda self: None)  # autograd's path
    slow = paad_actor(victim, threat, x, direction, 10, torch.Generator().manual_seed(5))
    assert (fast - x).abs().max() <= 0.2 + 1e-6
    assert torch.allclose(fast, slow, atol=1e-6)  # same signs at every step: the same iterates
    assert not torch.equal(fast, x)


def test_the_hand_objective_equals_autograds(monkeypatch):
    from acoe.attacks import learned

    model = _ppo("Pendulum-v1")
    victim = _victim(model)
    torch.manual_seed(3)
    x = torch.randn(16, 3)
    clean = victim.dist(x)
    direction = torch.randn(16, 1)
    scale = clean.log_std.exp().mean(-1, keepdim=True)
    vg = learned._paad_gaussian_value_and_grad(victim.mlp_head(), clean.mean.detach(), direction, scale.detach())
    xa = (x + 0.1 * torch.randn_like(x)).requires_grad_(True)
    delta = victim.dist(xa).mean - clean.mean.detach()
    f = torch.nn.functional.cosine_similarity(delta, direction, dim=-1, eps=1e-8) + (delta / scale.detach()).norm(
        dim=-1
    )
    f.sum().backward()
    value, grad = vg(xa.detach())
    assert torch.allclose(value, f.detach(), atol=1e-5) and torch.allclose(grad, xa.grad, atol=1e-5)


def test_only_plain_stacks_qualify():
    model = _ppo("Pendulum-v1")
    assert MLPHead.of(model.policy) is not None
    model.policy.mlp_extractor.policy_net.append(nn.LayerNorm(64))
    assert MLPHead.of(model.policy) is None  # any other layer: autograd's path
    model = _ppo("Pendulum-v1")
    model.policy.action_net = nn.Sequential(nn.Linear(64, 1))
    assert MLPHead.of(model.policy) is None
    assert MLPHead.of(nn.Linear(3, 1)) is None
    from sb3_contrib import RecurrentPPO

    lstm = RecurrentPPO("MlpLstmPolicy", make_vec_env("Pendulum-v1", n_envs=1, seed=0), n_steps=32, device="cpu")
    assert MLPHead.of(lstm.policy) is None  # an LSTM between the extractor and the stack
