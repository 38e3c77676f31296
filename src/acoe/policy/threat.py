"""The threat model: an L∞ ball around the policy input, inside its bounds.

ε is stated in one of two **units** (`ThreatModel.units`):

- ``policy`` (default): policy-input units — normalized observations (running mean/std,
  clipped to ±10) for MuJoCo and highway, pixels scaled to [0, 1] for Atari, raw observations
  for classic control without normalization. The ball is a cube of radius ε.
- ``raw``: the env's raw observation units. With frozen normalization statistics (variance
  σ_i², VecNormalize's epsilon e) the ball is a per-dimension box of radius ε / sqrt(σ_i² + e)
  in policy-input space; for Atari pixels raw means 0–255 intensity units (radius ε/255); for
  unnormalized envs the two units coincide.

`ThreatModel.scale` carries that conversion (policy-input units per unit of ε, per dimension);
`radius_like` gives the per-coordinate radius. Every attack ends with `ThreatModel.project`, so
no attack can return a point outside the ball or the bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..core.errors import AcoeError

EPS_UNITS = ("policy", "raw")


def check_units(units: Any) -> str:
    """`units` if it is one of `EPS_UNITS`, else a one-line AcoeError."""
    if not isinstance(units, str) or units not in EPS_UNITS:
        raise AcoeError(f"unknown ε units {units!r} (choose from: {', '.join(EPS_UNITS)})")
    return units


def check_eps(eps: Any) -> float:
    """`eps` as a float if it is a finite non-negative number, else a one-line AcoeError (the
    check every `ThreatModel` makes, for validating ε before any threat model exists)."""
    if not np.isfinite(eps) or eps < 0:
        raise AcoeError(f"ε must be a finite non-negative number, got {eps}")
    return float(eps)


def _as_bound(value: Any) -> torch.Tensor | None:
    if value is None:
        return None
    return torch.as_tensor(np.asarray(value, dtype=np.float32))


@dataclass
class ThreatModel:
    """L∞ ball of nominal radius `eps` (in `units`), clipped to [`low`, `high`] where given.

    `scale` is None (radius `eps` on every coordinate) or an array broadcastable to one policy
    input holding policy-input units per unit of ε: the radius of coordinate i is ``eps·scale_i``.
    `low`/`high` are scalars or arrays broadcastable to one policy input, or None (unbounded).
    """

    eps: float
    norm: str = "linf"
    low: Any = None
    high: Any = None
    units: str = "policy"
    scale: Any = None

    def __post_init__(self) -> None:
        if self.norm != "linf":
            raise AcoeError(f"unsupported norm '{self.norm}' (only linf)")
        check_units(self.units)
        self.eps = check_eps(self.eps)
        self._low = _as_bound(self.low)
        self._high = _as_bound(self.high)
        self._scale = _as_bound(self.scale)
        if self._scale is not None and not bool(torch.all(torch.isfinite(self._scale) & (self._scale >= 0))):
            raise AcoeError("ε scale must be finite and non-negative in every dimension")

    def radius_like(self, x: torch.Tensor) -> torch.Tensor:
        """Per-coordinate radius (policy-input units) broadcastable to `x` ``[B, *obs]``."""
        if self._scale is None:
            return torch.full((1,) * x.dim(), self.eps, dtype=x.dtype, device=x.device)
        r = (self.eps * self._scale).to(x)
        try:
            fits = torch.broadcast_shapes(r.shape, x.shape[1:]) == x.shape[1:]
        except RuntimeError:
            fits = False
        if not fits:
            raise AcoeError(f"ε scale of shape {tuple(r.shape)} does not fit inputs of shape {tuple(x.shape)}")
        return r.reshape((1,) * (x.dim() - r.dim()) + tuple(r.shape))

    def radius(self, x: torch.Tensor) -> float | torch.Tensor:
        """`eps` itself (a float) without a per-dimension scale, else `radius_like(x)`: for step
        sizes, so that policy-unit attacks compute exactly what they did before units existed."""
        return self.eps if self._scale is None else self.radius_like(x)

    def box(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-coordinate (lo, hi) of the feasible set around `x` ``[B, *obs]``; always contains x."""
        r = self.radius_like(x)
        lo, hi = x - r, x + r
        if self._low is not None:
            lo = torch.maximum(lo, self._low.to(x))
        if self._high is not None:
            hi = torch.minimum(hi, self._high.to(x))
        # An x outside the bounds (never from our envs) keeps x itself feasible.
        return torch.minimum(lo, x), torch.maximum(hi, x)

    def project(self, x_adv: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """The point of the feasible set around `x` closest (coordinate-wise) to `x_adv`."""
        lo, hi = self.box(x)
        return torch.clamp(x_adv.detach(), lo, hi)

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None, n: int | None = None) -> torch.Tensor:
        """Uniform samples of the feasible set: ``[B, *obs]``, or ``[B, n, *obs]`` when `n` is given."""
        lo, hi = self.box(x)
        if n is not None:
            lo, hi = lo.unsqueeze(1).expand(-1, n, *lo.shape[1:]), hi.unsqueeze(1).expand(-1, n, *hi.shape[1:])
        u = torch.rand(lo.shape, generator=generator, dtype=x.dtype, device="cpu").to(x.device)
        return lo + u * (hi - lo)

    def contains(self, x_adv: torch.Tensor, x: torch.Tensor, tol: float = 1e-6) -> bool:
        """Whether every row of `x_adv` lies in the feasible set around `x` (to `tol`)."""
        lo, hi = self.box(x)
        return bool(torch.all(x_adv >= lo - tol) and torch.all(x_adv <= hi + tol))


def raw_scale(obs_rms: Any = None, epsilon: float = 1e-8, pixels: bool = False) -> np.ndarray | float | None:
    """Policy-input units per raw observation unit, per dimension (``[*obs]``), or None where
    they coincide. Normalized observations: 1 / sqrt(σ_i² + `epsilon`) from the frozen running
    variance (`obs_rms.var`; `epsilon` the normalizer's own); pixels: 1/255 (0–255 intensity
    units); both: the product."""
    scale: Any = None
    if obs_rms is not None:
        scale = 1.0 / np.sqrt(np.asarray(obs_rms.var, dtype=np.float64) + float(epsilon))
    if pixels:
        scale = (1.0 if scale is None else scale) / 255.0
    return None if scale is None else np.asarray(scale, dtype=np.float32) if np.ndim(scale) else float(scale)


def make_threat(eps: float, units: str = "policy", low: Any = None, high: Any = None, scale: Any = None) -> ThreatModel:
    """The threat model of a policy at nominal radius `eps` in `units` (``policy`` or ``raw``).

    `scale` is the policy's `raw_scale` (policy-input units per raw unit); it applies only to
    ``raw`` units. `low`/`high` are the policy-input bounds. Every caller that attacks a
    policy or builds a neighbourhood for one goes through here, by way of
    `inputs.PolicyInput.threat` (`Agent.threat`, `Victim.threat`).
    """
    check_units(units)
    return ThreatModel(eps, low=low, high=high, units=units, scale=scale if units == "raw" else None)
