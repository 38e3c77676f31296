"""Interval bound propagation: boxes, layer lists and interval arithmetic through each layer.

A box is a pair ``(lo, hi)`` of tensors of one shape ``[N, *shape]`` with ``lo <= hi``. Affine
layers are bounded in centre–radius form (``W·c + b ± |W|·r``); monotone activations map the two
ends; reshapes reshape them. Everything is plain torch, batched over N and differentiable
w.r.t. the layers' parameters. Bounds are sound up to floating-point rounding (about one ulp of
the layer outputs per layer).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeGuard, TypeVar, cast

import torch
import torch.nn.functional as F
from torch import nn

from ..core.errors import AcoeError
from ..policy.dueling import DuelingHead
from ..policy.threat import ThreatModel

Box = tuple[torch.Tensor, torch.Tensor]


class PixelScale(nn.Module):
    """SB3's image preprocessing as a layer: ``x / 255`` (0–255 intensities → [0, 1])."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x / 255.0


# Elementwise non-decreasing activations: the image of [lo, hi] is [f(lo), f(hi)].
def _monotone(m: nn.Module):
    if isinstance(m, nn.ReLU):
        return torch.relu
    if isinstance(m, nn.Tanh):
        return torch.tanh
    if isinstance(m, nn.Sigmoid):
        return torch.sigmoid
    if isinstance(m, nn.LeakyReLU):
        if m.negative_slope < 0:
            raise AcoeError(f"LeakyReLU with a negative slope ({m.negative_slope}) is not monotone: unsupported")
        return lambda t: F.leaky_relu(t, m.negative_slope)
    if isinstance(m, nn.ELU):
        if m.alpha < 0:
            raise AcoeError(f"ELU with a negative alpha ({m.alpha}) is not monotone: unsupported")
        return lambda t: F.elu(t, m.alpha)
    return None


_ACTIVATIONS = (nn.ReLU, nn.Tanh, nn.Sigmoid, nn.LeakyReLU, nn.ELU)
_LEAVES = (nn.Linear, nn.Conv2d, nn.Flatten, nn.Identity, PixelScale) + _ACTIVATIONS


def _unsupported(m: Any) -> AcoeError:
    return AcoeError(
        f"bound propagation does not support {type(m).__name__} layers "
        "(supported: Linear, Conv2d, ReLU, Tanh, Sigmoid, LeakyReLU, ELU, Flatten, Identity, "
        "Sequential, SB3 FlattenExtractor/NatureCNN/MlpExtractor/QNetwork)"
    )


_M = TypeVar("_M", bound=nn.Module)


def _own_forward(m: object, cls: type[_M]) -> TypeGuard[_M]:
    """Whether `m` computes what `cls` computes (a subclass may override `forward`)."""
    return isinstance(m, cls) and type(m).forward is cls.forward


def _sb3():
    from stable_baselines3.common import torch_layers
    from stable_baselines3.dqn.policies import QNetwork

    return torch_layers, QNetwork


def preprocess_layers(policy: Any) -> list[nn.Module]:
    """What SB3's `preprocess_obs` does to a `Box` observation before the features extractor of
    `policy` (a BasePolicy): ``[PixelScale()]`` for images when it normalizes them, else ``[]``."""
    from gymnasium import spaces
    from stable_baselines3.common.preprocessing import is_image_space

    space = getattr(policy, "observation_space", None)
    if not isinstance(space, spaces.Box):
        raise AcoeError(f"bounds need a Box observation space, not {type(space).__name__}")
    return [PixelScale()] if getattr(policy, "normalize_images", True) and is_image_space(space) else []


def layers_of(module: nn.Module | Sequence[nn.Module]) -> list[nn.Module]:
    """The flat list of leaf layers that `module` applies in order (Sequential, SB3's
    FlattenExtractor / NatureCNN / QNetwork are unrolled; a QNetwork starts with its input
    preprocessing). An unsupported layer is a one-line AcoeError naming its type."""
    if isinstance(module, (list, tuple)):
        return [leaf for m in module for leaf in layers_of(m)]
    if _own_forward(module, nn.Sequential):
        return [leaf for m in module for leaf in layers_of(m)]
    torch_layers, QNetwork = _sb3()
    if _own_forward(module, torch_layers.FlattenExtractor):
        return layers_of(module.flatten)
    if _own_forward(module, torch_layers.NatureCNN):
        return layers_of(module.cnn) + layers_of(module.linear)
    if _own_forward(module, torch_layers.MlpExtractor):
        raise AcoeError(
            "an MlpExtractor has two outputs: bound both branches with interval(), or use policy_output_bounds"
        )
    if _own_forward(module, QNetwork):
        return preprocess_layers(module) + layers_of(module.features_extractor) + layers_of(module.q_net)

    if isinstance(module, DuelingHead):
        return layers_of(module.as_sequential())
    for cls in _LEAVES:
        if _own_forward(module, cls):
            return [module]
    raise _unsupported(module)


def check_box(lo: Any, hi: Any) -> Box:
    """`(lo, hi)` as floating tensors of one shape ``[N, *shape]``, finite, ``lo <= hi``; else a
    one-line AcoeError."""
    lo, hi = torch.as_tensor(lo), torch.as_tensor(hi)
    if not lo.is_floating_point():
        lo = lo.to(torch.get_default_dtype())
    if hi.dtype != lo.dtype:
        hi = hi.to(lo.dtype)
    if lo.shape != hi.shape:
        raise AcoeError(f"box ends have different shapes: {tuple(lo.shape)} and {tuple(hi.shape)}")
    if lo.dim() < 1:
        raise AcoeError("a box needs a batch dimension: [N, *shape]")
    if not bool(torch.isfinite(lo).all() and torch.isfinite(hi).all()):
        raise AcoeError("box ends must be finite (clip unbounded inputs first)")
    if not bool((lo <= hi).all()):
        raise AcoeError("empty box: some lower ends exceed their upper ends")
    return lo, hi


def box(x: Any, threat_or_radius: Any, low: Any = None, high: Any = None) -> Box:
    """The L∞ box around `x` ``[N, *obs]``: ``[max(x − r, low), min(x + r, high)]``.

    `threat_or_radius` is a `ThreatModel` (its per-coordinate `radius_like(x)` and its own
    low/high), or a radius: a float or a tensor broadcastable to `x`, finite and ≥ 0, in the units
    of `x`. `low`/`high` (scalars or tensors broadcastable to `x`) clip further. As in
    `ThreatModel.box`, an `x` outside [low, high] stays inside its own box. Returns `(lo, hi)`,
    each shaped like `x`.
    """
    x = torch.as_tensor(x)
    if not x.is_floating_point():
        x = x.to(torch.get_default_dtype())
    if x.dim() < 1:
        raise AcoeError("box needs inputs with a batch dimension: [N, *obs]")
    if isinstance(threat_or_radius, ThreatModel):
        threat_or_radius.linf_only("interval bounds")
        lo, hi = threat_or_radius.box(x)
    else:
        if isinstance(threat_or_radius, (str, bytes)) or threat_or_radius is None:
            raise AcoeError(f"box needs a ThreatModel or a radius, not {threat_or_radius!r}")
        r = torch.as_tensor(threat_or_radius, dtype=x.dtype, device=x.device)
        if not bool(torch.isfinite(r).all() and (r >= 0).all()):
            raise AcoeError("the box radius must be finite and non-negative in every coordinate")
        try:
            fits = torch.broadcast_shapes(r.shape, x.shape) == x.shape
        except RuntimeError:
            fits = False
        if not fits:
            raise AcoeError(
                f"a radius of shape {tuple(r.shape)} does not broadcast to inputs of shape {tuple(x.shape)}"
            )
        lo, hi = x - r, x + r
    if low is not None:
        lo = torch.maximum(lo, torch.as_tensor(low, dtype=x.dtype, device=x.device))
    if high is not None:
        hi = torch.minimum(hi, torch.as_tensor(high, dtype=x.dtype, device=x.device))
    return torch.minimum(lo, x), torch.maximum(hi, x)


def _center_radius(lo: torch.Tensor, hi: torch.Tensor) -> Box:
    return (lo + hi) / 2, (hi - lo) / 2


def _check_dtype(m: nn.Module, lo: torch.Tensor) -> None:
    w = m.weight
    if w.dtype != lo.dtype:
        raise AcoeError(f"bounds are {lo.dtype} but the {type(m).__name__} weights are {w.dtype} (convert one of them)")


def linear_box(weight: torch.Tensor, bias: torch.Tensor | None, lo: torch.Tensor, hi: torch.Tensor) -> Box:
    """Bounds of ``x·Wᵀ + b`` over the box: `weight` ``[out, in]``, `lo`/`hi` ``[N, in]`` →
    ``[N, out]`` each."""
    c, r = _center_radius(lo, hi)
    mid = F.linear(c, weight, bias)
    rad = F.linear(r, weight.abs())
    return mid - rad, mid + rad


def _conv2d_box(m: nn.Conv2d, lo: torch.Tensor, hi: torch.Tensor) -> Box:
    if lo.dim() not in (3, 4) or lo.shape[-3] != m.in_channels:
        raise AcoeError(f"bounds of shape {tuple(lo.shape)} do not fit Conv2d with {m.in_channels} input channels")
    c, r = _center_radius(lo, hi)
    padding: str | int | tuple[int, ...] = m.padding
    if m.padding_mode != "zeros":  # reflect/replicate/circular copy input values: pad both ends alike
        c = F.pad(c, m._reversed_padding_repeated_twice, mode=m.padding_mode)
        r = F.pad(r, m._reversed_padding_repeated_twice, mode=m.padding_mode)
        padding = 0
    mid = F.conv2d(c, m.weight, m.bias, m.stride, padding, m.dilation, m.groups)
    rad = F.conv2d(r, m.weight.abs(), None, m.stride, padding, m.dilation, m.groups)
    return mid - rad, mid + rad


def ibp_layer(m: nn.Module, lo: torch.Tensor, hi: torch.Tensor) -> Box:
    """Interval bounds of one leaf layer `m` (one of `layers_of`'s leaves) over ``[lo, hi]``."""
    if isinstance(m, nn.Linear):
        _check_dtype(m, lo)
        if lo.shape[-1] != m.in_features:
            raise AcoeError(f"bounds of shape {tuple(lo.shape)} do not fit Linear({m.in_features}, {m.out_features})")
        return linear_box(m.weight, m.bias, lo, hi)
    if isinstance(m, nn.Conv2d):
        _check_dtype(m, lo)
        return _conv2d_box(m, lo, hi)
    f = _monotone(m)
    if f is not None:
        return f(lo), f(hi)
    if isinstance(m, nn.Identity):
        return lo, hi
    if isinstance(m, (nn.Flatten, PixelScale)):
        return m(lo), m(hi)
    raise _unsupported(m)


def ibp_layers(layers: Sequence[nn.Module], lo: torch.Tensor, hi: torch.Tensor) -> Box:
    """Interval bounds through a list of leaf layers applied in order."""
    for m in layers:
        lo, hi = ibp_layer(m, lo, hi)
    return lo, hi


def split_last_linear(module: nn.Module | Sequence[nn.Module]) -> tuple[list[nn.Module], nn.Linear]:
    """(the layers before it, the final `nn.Linear`) of a network whose last layer (trailing
    Identity layers aside) is an `nn.Linear`; else a one-line AcoeError."""
    layers = [m for m in layers_of(module)]
    while layers and isinstance(layers[-1], nn.Identity):
        layers.pop()
    if not layers or not isinstance(layers[-1], nn.Linear):
        last = type(layers[-1]).__name__ if layers else "nothing"
        raise AcoeError(f"this bound needs a network whose last layer is nn.Linear, not {last}")
    return layers[:-1], layers[-1]


def extractor_branches(extractor: nn.Module) -> tuple[list[nn.Module], list[nn.Module]]:
    """(policy-branch layers, value-branch layers) of an SB3 `MlpExtractor`, each starting with
    its shared layers where the extractor has any (`shared_net`, older SB3)."""
    # torch types a Module's attributes as Tensor | Module: these branches are Modules
    shared = layers_of(cast(nn.Module, extractor.shared_net)) if hasattr(extractor, "shared_net") else []
    policy_net, value_net = cast(nn.Module, extractor.policy_net), cast(nn.Module, extractor.value_net)
    return shared + layers_of(policy_net), shared + layers_of(value_net)


def interval(module: nn.Module, lo: Any, hi: Any) -> Any:
    """IBP bounds of `module`'s output over the box ``[lo, hi]`` ``[N, *in]``.

    Returns `(lo, hi)` shaped like ``module(x)``. For an SB3 `MlpExtractor`, whose output is the
    pair (latent_pi, latent_vf), it is ``((lo_pi, hi_pi), (lo_vf, hi_vf))``. An SB3 QNetwork
    takes SB3 network inputs (0–255 for images; see the package docstring).
    """
    lo, hi = check_box(lo, hi)
    torch_layers, _ = _sb3()
    if _own_forward(module, torch_layers.MlpExtractor):
        pi, vf = extractor_branches(module)
        return ibp_layers(pi, lo, hi), ibp_layers(vf, lo, hi)
    _refuse_policies(module)
    return ibp_layers(layers_of(module), lo, hi)


def _refuse_policies(module: Any) -> None:
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy

    if isinstance(module, ActorCriticPolicy):
        raise AcoeError(
            "an ActorCriticPolicy outputs sampled actions: bound it with policy_output_bounds or value_bounds"
        )
    if isinstance(module, DQNPolicy):
        raise AcoeError("a DQNPolicy outputs greedy actions: bound its Q-values with q_bounds or q_margin_lower")


def margin_linear_lower(
    weight: torch.Tensor, bias: torch.Tensor | None, lo: torch.Tensor, hi: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """Lower bounds ``[N, A]`` of ``q(a*) − q(y)`` for every y, where ``q = x·Wᵀ + b`` and x ranges
    over the box ``[lo, hi]`` ``[N, in]``; `actions` ``[N]`` holds a* per row. The difference is
    folded into the layer (``W[a*] − W[y]``, ``b[a*] − b[y]``) before bounding, so the result is at
    least ``lower(q(a*)) − upper(q(y))``; it is exactly 0 at y = a*."""
    c, r = _center_radius(lo, hi)
    w_diff = weight[actions].unsqueeze(1) - weight.unsqueeze(0)  # [N, A, in]
    low = torch.einsum("nai,ni->na", w_diff, c) - torch.einsum("nai,ni->na", w_diff.abs(), r)
    if bias is not None:
        low = low + (bias[actions].unsqueeze(1) - bias.unsqueeze(0))
    return low


def spec_linear_box(
    spec: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, lo: torch.Tensor, hi: torch.Tensor
) -> Box:
    """Bounds ``[N, M]`` of ``C·(x·Wᵀ + b)`` over the box ``[lo, hi]`` ``[N, in]`` with the
    specification `spec` C ``[N, M, out]`` folded into the layer first (``C·W``, ``C·b``)."""
    c, r = _center_radius(lo, hi)
    w = torch.matmul(spec, weight)  # [N, M, in]
    mid = torch.einsum("nmi,ni->nm", w, c)
    if bias is not None:
        mid = mid + torch.matmul(spec, bias)
    rad = torch.einsum("nmi,ni->nm", w.abs(), r)
    return mid - rad, mid + rad


def spec_box(spec: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> Box:
    """Bounds ``[N, M]`` of ``C·y`` for y in the box ``[lo, hi]`` ``[N, out]`` (interval arithmetic)."""
    pos, neg = spec.clamp(min=0), spec.clamp(max=0)
    low = torch.einsum("nmo,no->nm", pos, lo) + torch.einsum("nmo,no->nm", neg, hi)
    up = torch.einsum("nmo,no->nm", pos, hi) + torch.einsum("nmo,no->nm", neg, lo)
    return low, up


def attained_extremes(
    f,
    lo: torch.Tensor,
    hi: torch.Tensor,
    steps: int = 40,
    halve_every: int = 10,
    generator: torch.Generator | None = None,
) -> Box:
    """(max, min) ``[N, out]`` of every output of `f` found inside each box ``[lo, hi]`` ``[N, *in]``
    by signed-gradient ascent / descent from a random start (one copy of the input per output,
    batched; the step starts at a quarter of the box and halves every `halve_every` steps).
    Values that `f` attains: an inner estimate of its range, against which certified bounds'
    soundness and tightness are measured."""
    n = lo.shape[0]
    with torch.no_grad():
        out = f(lo).shape[-1]
    shape = (n, out) + tuple(lo.shape[1:])
    lo_, hi_ = lo.unsqueeze(1).expand(shape), hi.unsqueeze(1).expand(shape)
    found = []
    for sign in (1.0, -1.0):
        x = lo_ + torch.rand(shape, dtype=lo.dtype, generator=generator) * (hi_ - lo_)
        step = (hi_ - lo_) / 4
        for i in range(steps):
            x = x.detach().requires_grad_(True)
            y = f(x.reshape(n * out, *lo.shape[1:])).reshape(n, out, out)
            (g,) = torch.autograd.grad(sign * torch.diagonal(y, dim1=1, dim2=2).sum(), x)
            x = torch.minimum(torch.maximum(x + step * g.sign(), lo_), hi_)
            if i % halve_every == halve_every - 1:
                step = step / 2
        with torch.no_grad():
            y = f(x.reshape(n * out, *lo.shape[1:])).reshape(n, out, out)
        found.append(torch.diagonal(y, dim1=1, dim2=2))
    return found[0], found[1]
