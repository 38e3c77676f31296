"""Bounds on what SB3 policies output: the actor's head, the critic, Q-values, Q-margins, dueling Q.

Inputs are boxes of SB3 network inputs ``[N, *obs]`` (see the package docstring for pixels).
`method` is ``"ibp"`` or ``"crown-ibp"`` (`acoe.bounds.crown`) wherever it is offered.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ..core.errors import AcoeError, suggest
from ..policy.dueling import DuelingHead
from .crown import crown_ibp_layers
from .ibp import (
    Box,
    _own_forward,
    _sb3,
    check_box,
    extractor_branches,
    ibp_layers,
    layers_of,
    linear_box,
    margin_linear_lower,
    preprocess_layers,
    split_last_linear,
)

METHODS = ("ibp", "crown-ibp")


def _check_method(method: Any) -> str:
    if method not in METHODS:
        raise AcoeError(
            f"unknown bound method {method!r}{suggest(str(method), METHODS)} (choose from: {', '.join(METHODS)})"
        )
    return method


def bound(module: Any, lo: Any, hi: Any, method: str = "ibp", spec: torch.Tensor | None = None) -> Box:
    """Bounds of ``module(x)`` ``[N, out]`` — or of ``C·module(x)`` ``[N, M]`` given `spec` C
    ``[N, M, out]`` — over the box ``[lo, hi]`` ``[N, *in]``. `module` is a supported module tree
    or a list of leaf layers. Without a spec, IBP also works on outputs of any shape."""
    _check_method(method)
    lo, hi = check_box(lo, hi)
    layers = layers_of(module)
    if method == "crown-ibp":
        return crown_ibp_layers(layers, lo, hi, spec)
    if spec is None:
        return ibp_layers(layers, lo, hi)
    # the backward pass over no layers is the IBP bound of C·f (C folded into a final Linear)
    cut = len(layers) - 1 if layers and isinstance(layers[-1], nn.Linear) else len(layers)
    return crown_ibp_layers(layers[cut:], *ibp_layers(layers[:cut], lo, hi), spec, backward=False)


# -- actor-critic policies ----------------------------------------------------------------
def _actor_critic(policy: Any):
    from stable_baselines3.common.policies import ActorCriticPolicy

    if not isinstance(policy, ActorCriticPolicy):
        raise AcoeError(f"expected an SB3 ActorCriticPolicy, got {type(policy).__name__}")
    if hasattr(policy, "lstm_actor"):
        raise AcoeError("bounds through recurrent (LSTM) policies are not supported")
    torch_layers, _ = _sb3()
    if not _own_forward(policy.mlp_extractor, torch_layers.MlpExtractor):
        raise AcoeError(f"bound propagation does not support {type(policy.mlp_extractor).__name__} layers")
    return extractor_branches(policy.mlp_extractor)


def actor_layers(policy: Any) -> list[nn.Module]:
    """Leaf layers from SB3 network input to the output of `action_net` of an ActorCriticPolicy:
    preprocessing, the actor's features extractor, `mlp_extractor`'s policy branch, `action_net`."""
    pi, _ = _actor_critic(policy)
    return preprocess_layers(policy) + layers_of(policy.pi_features_extractor) + pi + layers_of(policy.action_net)


def critic_layers(policy: Any) -> list[nn.Module]:
    """Leaf layers from SB3 network input to the value V(s) ``[N, 1]`` of an ActorCriticPolicy."""
    _, vf = _actor_critic(policy)
    return preprocess_layers(policy) + layers_of(policy.vf_features_extractor) + vf + layers_of(policy.value_net)


def policy_output_bounds(policy: Any, lo: Any, hi: Any, method: str = "ibp") -> Box:
    """Bounds ``[N, A]`` on `action_net`'s output of an SB3 ActorCriticPolicy — the Gaussian mean μ
    (action units, before any clipping) or the categorical logits — over the box ``[lo, hi]`` of
    SB3 network inputs ``[N, *obs]``."""
    _check_method(method)
    lo, hi = check_box(lo, hi)
    layers = actor_layers(policy)
    return crown_ibp_layers(layers, lo, hi) if method == "crown-ibp" else ibp_layers(layers, lo, hi)


def value_bounds(policy: Any, lo: Any, hi: Any, method: str = "ibp") -> Box:
    """Bounds ``[N]`` on the critic V(s) of an SB3 ActorCriticPolicy over the box ``[lo, hi]``."""
    _check_method(method)
    lo, hi = check_box(lo, hi)
    layers = critic_layers(policy)
    low, up = crown_ibp_layers(layers, lo, hi) if method == "crown-ibp" else ibp_layers(layers, lo, hi)
    return low.squeeze(-1), up.squeeze(-1)


# -- Q-networks -----------------------------------------------------------------------------
def q_layers(q_policy: Any) -> list[nn.Module]:
    """Leaf layers from SB3 network input to Q ``[N, A]``: of an SB3 DQNPolicy (its `q_net`, a
    QNetwork with preprocessing and features extractor), a QNetwork, or any supported module tree
    (a Sequential ending in a Linear, say), which gets no preprocessing."""
    from stable_baselines3.dqn.policies import DQNPolicy

    if isinstance(q_policy, DQNPolicy):
        q_policy = q_policy.q_net
    return layers_of(q_policy)


def dueling_streams(q_policy: Any) -> tuple[list[nn.Module], nn.Sequential, nn.Sequential] | None:
    """(trunk layers, value stream, advantage stream) of a dueling SB3 Q-network (a DQNPolicy or
    QNetwork whose head is `acoe.policy.dueling.DuelingHead`), else None."""
    from stable_baselines3.dqn.policies import DQNPolicy

    net = q_policy.q_net if isinstance(q_policy, DQNPolicy) else q_policy
    head = getattr(net, "q_net", None)
    if not isinstance(head, DuelingHead):
        return None
    return preprocess_layers(net) + layers_of(net.features_extractor), head.value, head.advantage


def q_bounds(q_policy: Any, lo: Any, hi: Any, method: str = "ibp") -> Box:
    """Bounds ``[N, A]`` on the Q-values of `q_policy` (see `q_layers`; a dueling head is bounded as
    its equivalent MLP) over the box ``[lo, hi]`` of SB3 network inputs ``[N, *obs]``."""
    _check_method(method)
    lo, hi = check_box(lo, hi)
    layers = q_layers(q_policy)
    return crown_ibp_layers(layers, lo, hi) if method == "crown-ibp" else ibp_layers(layers, lo, hi)


def check_actions(actions: Any, n: int, n_actions: int, device: torch.device) -> torch.Tensor:
    """`actions` as a long tensor ``[N]`` of indices in [0, A); else a one-line AcoeError."""
    a = torch.as_tensor(actions, device=device)
    if a.is_floating_point() or a.dtype == torch.bool:
        raise AcoeError(f"actions must be integer indices, got {a.dtype}")
    a = a.long().reshape(-1) if a.dim() == 2 and a.shape[-1] == 1 else a.long()
    if a.shape != (n,):
        raise AcoeError(f"expected one action per box ([{n}]), got actions of shape {tuple(a.shape)}")
    if n and not bool(((a >= 0) & (a < n_actions)).all()):
        raise AcoeError(f"actions must lie in [0, {n_actions})")
    return a


def margin_spec(actions: torch.Tensor, n_actions: int, dtype: torch.dtype) -> torch.Tensor:
    """The specification ``[N, A, A]`` whose row y is ``e_{a*} − e_y`` (zero at y = a*)."""
    eye = torch.eye(n_actions, dtype=dtype, device=actions.device)
    return eye[actions].unsqueeze(1) - eye.unsqueeze(0)


def q_margin_lower(q_policy: Any, lo: Any, hi: Any, actions: Any, method: str = "ibp") -> torch.Tensor:
    """Lower bounds ``[N, A]`` of ``Q(s, a*) − Q(s, y)`` for every action y over the box ``[lo, hi]``
    ``[N, *obs]``, with a* = `actions` ``[N]``; 0 at y = a*. The difference is folded into the last
    Linear (``W[a*] − W[y]``), so the bound is at least ``lower(Q(a*)) − upper(Q(y))``; with
    ``crown-ibp`` the difference is the specification of the backward pass."""
    _check_method(method)
    lo, hi = check_box(lo, hi)
    body, last = split_last_linear(q_layers(q_policy))
    a = check_actions(actions, lo.shape[0], last.out_features, lo.device)
    if method == "crown-ibp":
        return crown_ibp_layers(body + [last], lo, hi, margin_spec(a, last.out_features, lo.dtype))[0]
    l, u = ibp_layers(body, lo, hi)
    return margin_linear_lower(last.weight, last.bias, l, u, a)


def certified(q_policy: Any, lo: Any, hi: Any, actions: Any, method: str = "ibp") -> torch.Tensor:
    """Bool ``[N]``: whether a* = `actions` provably stays the greedy action over the box, i.e.
    the lower margin bound is > 0 for every other action."""
    margin = q_margin_lower(q_policy, lo, hi, actions, method)
    a = torch.as_tensor(actions, device=margin.device).long().reshape(-1)  # checked by q_margin_lower
    own = torch.nn.functional.one_hot(a, margin.shape[1]).bool()
    return ((margin > 0) | own).all(-1)


# -- dueling Q-networks ---------------------------------------------------------------------
def _dueling_fold(trunk: Any, value: Any, advantage: Any, lo: torch.Tensor, hi: torch.Tensor):
    """(W, b, l, u): the exact linear layer Q = W·[h_v; h_a] + b over the box [l, u] of the two
    streams' last hidden layers, with A's mean subtracted in W and b."""
    if trunk is not None:
        lo, hi = ibp_layers(layers_of(trunk), lo, hi)
    body_v, lin_v = split_last_linear(value)
    body_a, lin_a = split_last_linear(advantage)
    if lin_v.out_features != 1:
        raise AcoeError(f"the value stream must end in Linear(·, 1), not Linear(·, {lin_v.out_features})")
    lv, uv = ibp_layers(body_v, lo, hi)
    la, ua = ibp_layers(body_a, lo, hi)
    if lv.dim() != 2 or la.dim() != 2:
        raise AcoeError("the dueling streams' last hidden layers must be flat: [N, features]")
    n_actions = lin_a.out_features
    w_a = lin_a.weight - lin_a.weight.mean(0, keepdim=True)
    weight = torch.cat([lin_v.weight.expand(n_actions, -1), w_a], dim=1)
    bias = None
    if lin_v.bias is not None or lin_a.bias is not None:
        bias = torch.zeros(n_actions, dtype=weight.dtype, device=weight.device)
        if lin_v.bias is not None:
            bias = bias + lin_v.bias
        if lin_a.bias is not None:
            bias = bias + lin_a.bias - lin_a.bias.mean()
    return weight, bias, torch.cat([lv, la], dim=1), torch.cat([uv, ua], dim=1)


def dueling_q_bounds(trunk: Any, value: Any, advantage: Any, lo: Any, hi: Any) -> Box:
    """IBP bounds ``[N, A]`` of a dueling ``Q = V + A − mean_a A`` over the box ``[lo, hi]``.

    `trunk` (or None) maps inputs to shared features; `value` ends in ``Linear(·, 1)`` and
    `advantage` in ``Linear(·, A)``, each after any hidden layers of its own. The mean subtraction
    and the sum are folded into one exact linear layer over the streams' last hidden layers
    (weights ``[w_v; W_a − mean_rows(W_a)]``), so V, A and mean(A) are never bounded apart."""
    lo, hi = check_box(lo, hi)
    weight, bias, l, u = _dueling_fold(trunk, value, advantage, lo, hi)
    return linear_box(weight, bias, l, u)


def dueling_advantage_bounds(trunk: Any, advantage: Any, lo: Any, hi: Any) -> Box:
    """IBP bounds ``[N, A]`` of a dueling network's centred advantage ``A − mean_a A`` over the box
    (the mean folded into the advantage stream's last layer; V not included)."""
    lo, hi = check_box(lo, hi)
    if trunk is not None:
        lo, hi = ibp_layers(layers_of(trunk), lo, hi)
    body, last = split_last_linear(advantage)
    l, u = ibp_layers(body, lo, hi)
    weight = last.weight - last.weight.mean(0, keepdim=True)
    bias = None if last.bias is None else last.bias - last.bias.mean()
    return linear_box(weight, bias, l, u)


def dueling_margin_lower(trunk: Any, value: Any, advantage: Any, lo: Any, hi: Any, actions: Any) -> torch.Tensor:
    """Lower bounds ``[N, A]`` of ``Q(a*) − Q(y)`` of a dueling network (see `dueling_q_bounds`),
    folded into the same linear layer (V and mean(A) cancel exactly); 0 at y = a*."""
    lo, hi = check_box(lo, hi)
    weight, bias, l, u = _dueling_fold(trunk, value, advantage, lo, hi)
    a = check_actions(actions, lo.shape[0], weight.shape[0], lo.device)
    return margin_linear_lower(weight, bias, l, u, a)
