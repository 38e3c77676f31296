"""CROWN-IBP: interval bounds for the hidden layers, a linear (CROWN) backward pass for the output.

Each activation σ on a pre-activation box [l, u] (from IBP) is enclosed between two lines,
``a_L·z + b_L ≤ σ(z) ≤ a_U·z + b_U``. Going backwards from a specification C ``[N, M, out]``
(the identity when none is given), the coefficients of the output bound are carried back to the
input, where a linear function has exact bounds over the box. Relaxations:

- ReLU: identity / zero on stable neurons; on unstable ones (l < 0 < u) the upper chord
  ``u(z − l)/(u − l)`` and the lower line z or 0, whichever has the smaller area (u ≥ −l → z).
- Tanh, Sigmoid (convex below 0, concave above, derivative largest at 0): on [l, u] ⊂ (−∞, 0]
  the chord above and the tangent at the midpoint below (mirrored on [0, ∞)); an interval that
  straddles 0, or is too narrow for a well-conditioned chord, gets two parallel lines of slope
  ``min(σ'(l), σ'(u))`` through (l, σ(l)) and (u, σ(u)) — valid because σ' ≥ that slope on [l, u].

The backward pass covers a suffix of Linear, ReLU, Tanh, Sigmoid, Flatten and Identity layers
(SB3 pixel scaling too); layers before it (Conv2d, other activations) are bounded by IBP and
their output box is the input box of the backward pass. The result is intersected with the IBP
bound of the same quantity (both are sound), so it is never looser than IBP.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..core.errors import AcoeError
from .ibp import Box, PixelScale, _center_radius, ibp_layer, ibp_layers, spec_box, spec_linear_box

_BACKWARD = (nn.Linear, nn.ReLU, nn.Tanh, nn.Sigmoid, nn.Identity, nn.Flatten, PixelScale)

#: Narrower pre-activation intervals than this get parallel lines instead of a chord.
CHORD_MIN_WIDTH = 1e-4


def _relu_relax(l: torch.Tensor, u: torch.Tensor):
    unstable = (l < 0) & (u > 0)
    active = (l >= 0).to(l.dtype)
    denom = torch.where(unstable, u - l, torch.ones_like(l))
    a_up = torch.where(unstable, u / denom, active)
    b_up = torch.where(unstable, -l * u / denom, torch.zeros_like(l))
    a_low = torch.where(unstable, (u >= -l).to(l.dtype), active)
    return a_low, torch.zeros_like(l), a_up, b_up


def _s_relax(f, df, l: torch.Tensor, u: torch.Tensor):
    fl, fu = f(l), f(u)
    k = torch.minimum(df(l), df(u))
    a_low, b_low, a_up, b_up = k, fl - k * l, k, fu - k * u  # parallel lines: valid everywhere
    wide = (u - l) > CHORD_MIN_WIDTH
    width = torch.where(wide, u - l, torch.ones_like(l))
    chord = (fu - fl) / width
    m = (l + u) / 2
    fm, dm = f(m), df(m)
    convex = wide & (u <= 0)  # chord above, tangent below
    concave = wide & (l >= 0)  # chord below, tangent above
    a_up = torch.where(convex, chord, torch.where(concave, dm, a_up))
    b_up = torch.where(convex, fl - chord * l, torch.where(concave, fm - dm * m, b_up))
    a_low = torch.where(concave, chord, torch.where(convex, dm, a_low))
    b_low = torch.where(concave, fl - chord * l, torch.where(convex, fm - dm * m, b_low))
    return a_low, b_low, a_up, b_up


def _tanh_d(z: torch.Tensor) -> torch.Tensor:
    return 1 - torch.tanh(z) ** 2


def _sigmoid_d(z: torch.Tensor) -> torch.Tensor:
    s = torch.sigmoid(z)
    return s * (1 - s)


def relaxation(m: nn.Module, l: torch.Tensor, u: torch.Tensor):
    """(a_L, b_L, a_U, b_U), each shaped like `l`: lines enclosing activation `m` on [l, u]."""
    if isinstance(m, nn.ReLU):
        return _relu_relax(l, u)
    if isinstance(m, nn.Tanh):
        return _s_relax(torch.tanh, _tanh_d, l, u)
    if isinstance(m, nn.Sigmoid):
        return _s_relax(torch.sigmoid, _sigmoid_d, l, u)
    raise AcoeError(f"CROWN has no linear relaxation for {type(m).__name__}")


def _split_suffix(layers: list[nn.Module]) -> int:
    """Index where the longest suffix the backward pass covers begins."""
    start = len(layers)
    while start > 0 and isinstance(layers[start - 1], _BACKWARD):
        start -= 1
    return start


def _backward_activation(lam: torch.Tensor, bias: torch.Tensor, a_pos, b_pos, a_neg, b_neg):
    pos, neg = lam.clamp(min=0), lam.clamp(max=0)
    bias = bias + (pos * b_pos + neg * b_neg).flatten(2).sum(-1)
    return pos * a_pos + neg * a_neg, bias


def crown_ibp_layers(
    layers: Sequence[nn.Module],
    lo: torch.Tensor,
    hi: torch.Tensor,
    spec: torch.Tensor | None = None,
    intersect: bool = True,
    backward: bool = True,
) -> Box:
    """CROWN-IBP bounds of ``C·f(x)`` over the box ``[lo, hi]`` ``[N, *in]``, where f applies
    `layers` in order and ends in ``[N, out]``; `spec` C is ``[N, M, out]`` (None: the identity, so
    the bounds are of f itself, ``[N, out]``). Returns ``(lower, upper)`` ``[N, M]``. With
    `intersect` (default) the result is intersected with the IBP bound (C folded into a final
    Linear where there is one); without `backward` that IBP bound alone is returned."""
    layers = list(layers)
    start = _split_suffix(layers)
    lo, hi = ibp_layers(layers[:start], lo, hi)
    suffix = layers[start:]
    boxes = []
    l, u = lo, hi
    for m in suffix:
        boxes.append((l, u))
        l, u = ibp_layer(m, l, u)
    if l.dim() != 2:
        raise AcoeError(f"CROWN-IBP needs network outputs of shape [N, out], got {tuple(l.shape)}")
    n, out = l.shape
    if spec is None:
        spec = torch.eye(out, dtype=l.dtype, device=l.device).expand(n, out, out)
    elif spec.dim() != 3 or spec.shape[0] != n or spec.shape[2] != out:
        raise AcoeError(f"a specification for {n} inputs and {out} outputs is [N, M, out], got {tuple(spec.shape)}")
    spec = spec.to(l.dtype)
    # the IBP bound of the same quantity
    if suffix and isinstance(suffix[-1], nn.Linear):
        ibp_low, ibp_up = spec_linear_box(spec, suffix[-1].weight, suffix[-1].bias, *boxes[-1])
    else:
        ibp_low, ibp_up = spec_box(spec, l, u)
    if not suffix or not backward:
        return ibp_low, ibp_up
    n_spec = spec.shape[1]
    lam_low, lam_up = spec, spec
    bias_low = torch.zeros(n, n_spec, dtype=l.dtype, device=l.device)
    bias_up = torch.zeros_like(bias_low)
    for m, (l, u) in zip(reversed(suffix), reversed(boxes)):
        if isinstance(m, nn.Linear):
            if m.bias is not None:
                bias_low = bias_low + torch.matmul(lam_low, m.bias)
                bias_up = bias_up + torch.matmul(lam_up, m.bias)
            lam_low, lam_up = torch.matmul(lam_low, m.weight), torch.matmul(lam_up, m.weight)
        elif isinstance(m, (nn.Flatten, nn.Identity, PixelScale)):
            shape = (n, n_spec) + tuple(l.shape[1:])
            lam_low, lam_up = lam_low.reshape(shape), lam_up.reshape(shape)
            if isinstance(m, PixelScale):
                lam_low, lam_up = lam_low / 255.0, lam_up / 255.0
        else:
            a_l, b_l, a_u, b_u = (t.unsqueeze(1) for t in relaxation(m, l, u))
            lam_low, bias_low = _backward_activation(lam_low, bias_low, a_l, b_l, a_u, b_u)
            lam_up, bias_up = _backward_activation(lam_up, bias_up, a_u, b_u, a_l, b_l)
    c, r = _center_radius(lo.reshape(n, -1), hi.reshape(n, -1))
    lam_low, lam_up = lam_low.reshape(n, n_spec, -1), lam_up.reshape(n, n_spec, -1)
    low = torch.einsum("nmi,ni->nm", lam_low, c) - torch.einsum("nmi,ni->nm", lam_low.abs(), r) + bias_low
    up = torch.einsum("nmi,ni->nm", lam_up, c) + torch.einsum("nmi,ni->nm", lam_up.abs(), r) + bias_up
    if intersect:  # clamping into the IBP box keeps low ≤ up when both agree up to rounding
        low = torch.minimum(torch.maximum(low, ibp_low), ibp_up)
        up = torch.maximum(torch.minimum(up, ibp_up), ibp_low)
    return low, up
