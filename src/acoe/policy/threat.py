"""The threat model: an L∞, L2 or L1 ball around the policy input, inside its bounds.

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

The **norm** (`ThreatModel.norm`, one of `NORMS`) is ``linf`` (default), ``l2`` or ``l1``, each
over the whole flattened policy input and in policy-input units only (raw units are per-dimension
radii: an L∞ notion). `project` maps onto the ball (L2: scaling δ to length ε; L1: the exact
Euclidean projection onto the L1 ball, by sorting), then clips to the input bounds — which only
shortens δ, so the result stays in the ball. `sample` draws uniformly in the ball, then clips.
`box` is the L∞ box that holds the ball (for an L2/L1 ball a superset of the feasible set).

A **partial** threat model (`ThreatModel.restrict`) attacks only some dimensions, with a radius
of its own on each: `dims` are the attacked dimensions (indices into the flattened policy input;
every other dimension has radius 0), `eps_dim` one multiplier per dimension of the flattened
input (radius of dimension i: ``ε·eps_dim_i·scale_i``, 0 outside `dims`). Both are given as text
(`parse_dims`, `parse_eps_dim`): dims as comma- or ``+``-separated indices, inclusive ranges
``5-10`` and, where the input names its features (`features`: name → flat indices, see
`envs.feature_names`), names. A partial threat is an L∞ notion (per-dimension radii, as raw
units): L2/L1 balls refuse it. Without either, the threat model is exactly the full one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from ..core.errors import AcoeError, suggest

EPS_UNITS = ("policy", "raw")
#: The balls a threat model can be (`ThreatModel.norm`).
NORMS = ("linf", "l2", "l1")


def check_norm(norm: Any) -> str:
    """`norm` if it is one of `NORMS`, else a one-line AcoeError."""
    if not isinstance(norm, str) or norm not in NORMS:
        raise AcoeError(f"unknown norm {norm!r} (choose from: {', '.join(NORMS)})")
    return norm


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


def parse_dims(text: Any, size: int | None = None, features: Any = None) -> tuple[int, ...]:
    """The sorted flat indices named by `text` (``"5-10"``, ``"0,3,7"``, ``"vx+vy"``, or a sequence
    of ints/names): indices, inclusive ranges ``a-b`` and names of `features` (name → flat
    indices). Checked against `size` (the flattened input size) where given; names need
    `features` unless `size` is None (a syntax check only). A one-line AcoeError otherwise."""
    items = [str(t).strip() for t in (text.replace("+", ",").split(",") if isinstance(text, str) else text)]
    if not any(items):
        raise AcoeError("an empty set of attacked dimensions (dims): name at least one index or feature")
    out: set[int] = set()
    for item in items:
        if not item:
            continue
        lo, dash, hi = item.partition("-")
        if item.isdigit() or (dash and lo.isdigit() and hi.isdigit()):
            a, b = (int(item), int(item)) if not dash else (int(lo), int(hi))
            if a > b:
                raise AcoeError(f"dims range '{item}' runs backwards")
            if size is not None and b >= size:
                raise AcoeError(f"dims index {b} out of range: the policy input has {size} dimensions (0-{size - 1})")
            out.update(range(a, b + 1))
        elif features is not None and item in features:
            out.update(int(i) for i in features[item])
        elif size is None and features is None:
            continue  # a name, checked once the input is known
        elif features is None:
            raise AcoeError(
                f"dims '{item}': this env names no features; give indices"
                + (f" (0-{size - 1})" if size is not None else "")
            )
        else:
            raise AcoeError(
                f"unknown feature '{item}' in dims{suggest(item, list(features))}; known: {', '.join(features)}"
            )
    if size is not None and not out:
        raise AcoeError("an empty set of attacked dimensions (dims): name at least one index or feature")
    return tuple(sorted(out))


def parse_eps_dim(text: Any, size: int | None = None) -> tuple[float, ...]:
    """Per-dimension ε multipliers from `text` (comma- or ``+``-separated numbers, or a sequence),
    one per dimension of the flattened input (`size` where known), each finite and ≥ 0."""
    items = [t for t in (text.replace("+", ",").split(",") if isinstance(text, str) else text) if str(t).strip()]
    try:
        values = tuple(float(t) for t in items)
    except ValueError:
        raise AcoeError(f"eps_dim must be numbers, got {text!r}") from None
    if not values:
        raise AcoeError("eps_dim is empty: give one ε multiplier per input dimension")
    if not all(np.isfinite(v) and v >= 0 for v in values):
        raise AcoeError(f"eps_dim values must be finite and non-negative, got {text!r}")
    if size is not None and len(values) != size:
        raise AcoeError(f"eps_dim has {len(values)} values; the policy input has {size} dimensions")
    return values


def partial_label(params: dict[str, Any]) -> str:
    """How tables and printouts name a partial threat from an evaluation's attack params:
    ``dims 5-10`` (indices as compact inclusive ranges), `` ε/dim`` where per-dimension ε
    multipliers are given; "" for the full threat."""
    parts = []
    dims = params.get("dims")
    if dims:
        runs: list[list[int]] = []
        for i in sorted(int(d) for d in dims):
            if runs and i == runs[-1][1] + 1:
                runs[-1][1] = i
            else:
                runs.append([i, i])
        parts.append("dims " + ",".join(f"{a}" if a == b else f"{a}-{b}" for a, b in runs))
    if params.get("eps_dim") is not None:
        parts.append("ε/dim")
    return " ".join(parts)


def _as_bound(value: Any) -> torch.Tensor | None:
    if value is None:
        return None
    return torch.as_tensor(np.asarray(value, dtype=np.float32))


@dataclass
class ThreatModel:
    """Ball of nominal radius `eps` (in `units`) in `norm` (``linf`` | ``l2`` | ``l1``), clipped
    to [`low`, `high`] where given.

    `scale` is None (radius `eps` on every coordinate) or an array broadcastable to one policy
    input holding policy-input units per unit of ε: the radius of coordinate i is ``eps·scale_i``.
    `low`/`high` are scalars or arrays broadcastable to one policy input, or None (unbounded).
    `size` (flattened input size) and `features` (name → flat indices) describe the input for
    `restrict`; `dims`/`eps_dim` (resolved, see the module docstring) make the threat partial.
    """

    eps: float
    norm: str = "linf"
    low: Any = None
    high: Any = None
    units: str = "policy"
    scale: Any = None
    size: int | None = None
    features: Any = None
    dims: tuple[int, ...] | None = None
    eps_dim: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        check_norm(self.norm)
        check_units(self.units)
        if self.norm != "linf" and (self.units != "policy" or self.scale is not None):
            raise AcoeError(f"an {self.norm} ball is in policy-input units only (raw units are per-dimension radii)")
        if self.norm != "linf" and self.partial:
            raise AcoeError(f"a partial threat (dims, eps_dim) is an L∞ box; not with norm {self.norm}")
        self.eps = check_eps(self.eps)
        self._low = _as_bound(self.low)
        self._high = _as_bound(self.high)
        self._scale = _as_bound(self.scale)
        if self._scale is not None and not bool(torch.all(torch.isfinite(self._scale) & (self._scale >= 0))):
            raise AcoeError("ε scale must be finite and non-negative in every dimension")
        self._weight = None
        if self.partial:
            n = self.size if self.size is not None else (max(self.dims) + 1 if self.dims else len(self.eps_dim or ()))
            w = (
                torch.ones(n, dtype=torch.float64)
                if self.eps_dim is None
                else torch.tensor(self.eps_dim, dtype=torch.float64)
            )
            if len(w) != n:
                raise AcoeError(f"eps_dim has {len(w)} values; the policy input has {n} dimensions")
            if self.dims is not None:
                if not self.dims or min(self.dims) < 0 or max(self.dims) >= n:
                    raise AcoeError(f"dims {list(self.dims)} do not fit a policy input of {n} dimensions")
                mask = torch.zeros(n, dtype=torch.bool)
                mask[list(self.dims)] = True
                w = torch.where(mask, w, 0.0)
            self._weight = w

    @property
    def partial(self) -> bool:
        """Whether only some dimensions are attacked or each has its own ε (`dims`, `eps_dim`)."""
        return self.dims is not None or self.eps_dim is not None

    def restrict(self, dims: Any = None, eps_dim: Any = None) -> ThreatModel:
        """This threat model attacking only `dims` with per-dimension multipliers `eps_dim` (text
        or sequences, see `parse_dims` / `parse_eps_dim`; None keeps the current setting). Before
        the input is known (`size` None) it checks the syntax only and returns itself."""
        if dims is None and eps_dim is None:
            return self
        d = None if dims is None else parse_dims(dims, self.size, self.features)
        w = None if eps_dim is None else parse_eps_dim(eps_dim, self.size)
        if self.size is None:
            return self
        return replace(self, dims=self.dims if d is None else d, eps_dim=self.eps_dim if w is None else w)

    def describe(self) -> dict[str, Any]:
        """The partial threat as stored with an evaluation (``dims``, ``eps_dim``; {} when full)."""
        out: dict[str, Any] = {}
        if self.dims is not None:
            out["dims"] = list(self.dims)
        if self.eps_dim is not None:
            out["eps_dim"] = list(self.eps_dim)
        return out

    def radius_like(self, x: torch.Tensor) -> torch.Tensor:
        """Per-coordinate radius (policy-input units) broadcastable to `x` ``[B, *obs]``."""
        if self._weight is not None:
            obs = x.shape[1:]
            if int(np.prod(obs, dtype=np.int64)) != len(self._weight):
                raise AcoeError(
                    f"a partial threat of {len(self._weight)} dimensions does not fit inputs {tuple(x.shape)}"
                )
            base = self.eps if self._scale is None else self.eps * self._scale.to(torch.float64)
            r = torch.broadcast_to(torch.as_tensor(base, dtype=torch.float64), obs).reshape(-1) * self._weight
            return r.reshape(obs).to(x).unsqueeze(0)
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
        return self.eps if self._scale is None and self._weight is None else self.radius_like(x)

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
        """The point of the feasible set around `x` closest to `x_adv` (L∞: coordinate-wise; L2/L1:
        the Euclidean projection onto the ball, then clipped to the bounds)."""
        lo, hi = self.box(x)
        x_adv = x_adv.detach()
        if self.norm != "linf":
            x_adv = x + project_ball(x_adv - x, self.eps, self.norm)
        return torch.clamp(x_adv, lo, hi)

    def sample(self, x: torch.Tensor, generator: torch.Generator | None = None, n: int | None = None) -> torch.Tensor:
        """Uniform samples of the feasible set: ``[B, *obs]``, or ``[B, n, *obs]`` when `n` is given
        (L2/L1: uniform in the ball, then clipped to the bounds)."""
        lo, hi = self.box(x)
        if n is not None:
            lo, hi = lo.unsqueeze(1).expand(-1, n, *lo.shape[1:]), hi.unsqueeze(1).expand(-1, n, *hi.shape[1:])
        if self.norm != "linf":
            centre = x if n is None else x.unsqueeze(1)
            shape = lo.shape[: 1 if n is None else 2] + x.shape[1:]
            return torch.clamp(centre + sample_ball(shape, self.eps, self.norm, generator, x), lo, hi)
        u = torch.rand(lo.shape, generator=generator, dtype=x.dtype, device="cpu").to(x.device)
        return lo + u * (hi - lo)

    def contains(self, x_adv: torch.Tensor, x: torch.Tensor, tol: float = 1e-6) -> bool:
        """Whether every row of `x_adv` lies in the feasible set around `x` (to `tol`)."""
        lo, hi = self.box(x)
        inside = bool(torch.all(x_adv >= lo - tol) and torch.all(x_adv <= hi + tol))
        if self.norm == "linf" or not inside:
            return inside
        return bool(torch.all(row_norm(x_adv - x, self.norm) <= self.eps + tol))

    def with_norm(self, norm: str) -> ThreatModel:
        """The same threat model in another `norm` (itself when it is already in it)."""
        return self if norm == self.norm else replace(self, norm=norm)

    def linf_only(self, what: str) -> None:
        """Refuse, in one line, a non-L∞ ball where `what` handles L∞ balls (boxes) only."""
        if self.norm != "linf":
            raise AcoeError(f"{what} handles L∞ balls only, not norm {self.norm}")


def norm_label(norm: str) -> str:
    """The norm as tables name it: ``L∞``, ``L2``, ``L1``."""
    return {"linf": "L∞", "l2": "L2", "l1": "L1"}[check_norm(norm)]


def row_norm(delta: torch.Tensor, norm: str) -> torch.Tensor:
    """‖δ_b‖ ``[B]`` of each row of `delta` ``[B, *obs]``, flattened, in `norm`."""
    flat = delta.flatten(1)
    if norm == "linf":
        return flat.abs().amax(1)
    return flat.norm(p=2 if norm == "l2" else 1, dim=1)


def project_ball(delta: torch.Tensor, eps: float, norm: str) -> torch.Tensor:
    """The Euclidean projection of each row of `delta` ``[B, *obs]`` onto the `norm` ball of
    radius `eps`: L∞ clamps; L2 scales rows longer than ε to length ε; L1 soft-thresholds each
    row at the θ ≥ 0 with ‖max(|δ| − θ, 0)‖₁ = ε (θ found by sorting |δ|; θ = 0 inside the ball)."""
    if norm == "linf":
        return delta.clamp(-eps, eps)
    flat = delta.flatten(1)
    if norm == "l2":
        length = flat.norm(dim=1, keepdim=True)
        factor = torch.where(length > eps, eps / length.clamp_min(torch.finfo(flat.dtype).tiny), 1.0)
        return (flat * factor).view_as(delta)
    size = flat.abs()
    u = size.sort(dim=1, descending=True).values
    cs = u.cumsum(1) - eps
    k = torch.arange(1, u.shape[1] + 1, dtype=flat.dtype, device=flat.device)
    rho = ((u - cs / k) > 0).sum(1, keepdim=True).clamp_min(1)  # the support size (a prefix of u)
    theta = (cs.gather(1, rho - 1) / rho.to(flat.dtype)).clamp_min(0)
    theta = torch.where(size.sum(1, keepdim=True) > eps, theta, 0.0)
    return (flat.sign() * (size - theta).clamp_min(0)).view_as(delta)


def sample_ball(shape, eps: float, norm: str, generator: torch.Generator | None, like: torch.Tensor) -> torch.Tensor:
    """Points ``shape`` (``[*lead, *obs]``, obs = `like`'s trailing dims) uniform in the `norm`
    ball of radius `eps` over the flattened obs dims, in `like`'s dtype and device. L2: a
    Gaussian direction at radius ε·U^(1/d); L1: ε·(e₁..e_d)/Σe₁..e_{d+1} with e_i ~ Exp(1)
    (uniform in the simplex's cone) and random signs; L∞: U(−ε, ε) per coordinate."""
    lead = tuple(shape[: len(shape) - (like.dim() - 1)])
    d = int(np.prod(shape[len(lead) :], dtype=np.int64))
    dtype = like.dtype

    def rand(*size: int) -> torch.Tensor:
        return torch.rand(size, generator=generator, dtype=dtype, device="cpu")

    if norm == "linf":
        out = (2 * rand(*lead, d) - 1) * eps
    elif norm == "l2":
        g = torch.randn((*lead, d), generator=generator, dtype=dtype, device="cpu")
        r = rand(*lead, 1) ** (1.0 / d)
        out = g / g.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(dtype).tiny) * (eps * r)
    else:
        e = -torch.log1p(-rand(*lead, d + 1))  # Exp(1), finite: rand < 1
        sign = torch.where(rand(*lead, d) < 0.5, -1.0, 1.0).to(dtype)
        out = sign * e[..., :d] / e.sum(-1, keepdim=True) * eps
    return out.reshape(shape).to(like.device)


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


def make_threat(
    eps: float,
    units: str = "policy",
    low: Any = None,
    high: Any = None,
    scale: Any = None,
    size: int | None = None,
    features: Any = None,
) -> ThreatModel:
    """The threat model of a policy at nominal radius `eps` in `units` (``policy`` or ``raw``).

    `scale` is the policy's `raw_scale` (policy-input units per raw unit); it applies only to
    ``raw`` units. `low`/`high` are the policy-input bounds. Every caller that attacks a
    policy or builds a neighbourhood for one goes through here, by way of
    `inputs.PolicyInput.threat` (`Agent.threat`, `Victim.threat`). `size` and `features` (the
    flattened input size, its feature names) let `ThreatModel.restrict` resolve a partial threat.
    """
    check_units(units)
    return ThreatModel(
        eps, low=low, high=high, units=units, scale=scale if units == "raw" else None, size=size, features=features
    )
