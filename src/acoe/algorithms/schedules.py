"""Ramps of a robustness radius or weight over a run, on fractions of the run's steps.

`ramp(progress, start, length, kind)` is the fraction ``[0, 1]`` of the final value reached when
`progress` (steps done / total steps) of the run is behind us; the ramp begins at `start` and
reaches 1 at `start + length` (both fractions of the run). Three shapes, as the robust-RL codes
use them:

* ``linear`` — (progress − start) / length.
* ``smoothed`` — the "smoothed" schedule of certified training (DeepMind's IBP, auto_LiRPA's
  SmoothedScheduler, used by SA-DQN, RADIAL, CAR-DQN): u^β growth up to the mid point m of the
  ramp, then linear to 1, joined with a continuous derivative (defaults m 0.25, β 4). On the
  ramp's own fraction u: α·u^β for u < m with α = 1 / (m^(β−1)·((1 − m)·β + m)), and
  v_m + (1 − v_m)·(u − m)/(1 − m) after, v_m = α·m^β.
* ``expo`` — RADIAL-PPO's exponential ramp: from `floor` (a fraction of the final value; the
  code's 1e-10 absolute) geometric growth up to the mid point, then linear; the growth r over
  [0, m] solves r·ln r = c = m/((1 − m)·floor), i.e. r = exp(W(c)) (W: Lambert's W), so that
  the two pieces meet with (nearly) equal slopes.

Before `start` every shape is 0 (``expo``: `floor`), after `start + length` it is 1.

`progress_weight(kind, weight, progress)` is WocaR's weight schedule (RAD's too), a weight rather
than a fraction: min(1, w·t) (``linear``), min(1, (w·t)³) (``exp``) or min(1, w) (``constant``).
"""

from __future__ import annotations

import math
from typing import Any

KINDS = ("linear", "smoothed", "expo")
PROGRESS_WEIGHTS = ("linear", "exp", "constant")


def progress_weight(kind: str, weight: float, progress: float) -> float:
    """WocaR's weight at `progress` (steps done / total): see the module docstring."""
    if kind == "constant":
        return min(1.0, weight)
    if kind == "exp":
        return min(1.0, (weight * progress) ** 3)
    if kind == "linear":
        return min(1.0, weight * progress)
    raise ValueError(f"unknown weight schedule '{kind}' (use {', '.join(PROGRESS_WEIGHTS)})")


def _lambert_w(c: float) -> float:
    """Principal branch of Lambert's W for c > 0 (Newton on w·e^w = c; 50 iterations is ample)."""
    w = math.log1p(c) if c < 3 else math.log(c) - math.log(math.log(c))
    for _ in range(50):
        ew = math.exp(w)
        step = (w * ew - c) / (ew * (w + 1))
        w -= step
        if abs(step) < 1e-15 * max(1.0, abs(w)):
            break
    return w


def ramp(
    progress: float,
    start: float,
    length: float,
    kind: str = "linear",
    mid: float = 0.25,
    beta: float = 4.0,
    floor: float = 1e-10,
) -> float:
    """The fraction of the final value at `progress` (see the module docstring)."""
    if kind not in KINDS:
        raise ValueError(f"unknown schedule '{kind}' (use {', '.join(KINDS)})")
    if length <= 0:
        return 1.0 if progress >= start else (floor if kind == "expo" else 0.0)
    u = (progress - start) / length
    if u >= 1:
        return 1.0
    if u <= 0:
        return floor if kind == "expo" else 0.0
    if kind == "linear":
        return u
    if kind == "smoothed":
        if mid <= 0:
            return u
        alpha = 1.0 / (mid ** (beta - 1) * ((1 - mid) * beta + mid))
        v_mid = alpha * mid**beta
        if u < mid:
            return alpha * u**beta
        return v_mid + (1 - v_mid) * (u - mid) / (1 - mid)
    # expo
    if mid <= 0:
        return u
    ratio = math.exp(_lambert_w(mid / (1 - mid) / floor))
    v_mid = min(floor * ratio, 1.0)
    if u < mid:
        return floor * ratio ** (u / mid)
    return v_mid + (1 - v_mid) * (u - mid) / (1 - mid)


def check_ramp(hp: Any, prefix: str, schedule_key: str | None = None) -> None:
    """One-line AcoeError unless the settings `hp` hold a valid ramp under `prefix`:
    ``{prefix}_eps`` ≥ 0 in ``{prefix}_eps_units``, fractions ``{prefix}_start`` and
    ``{prefix}_length`` in [0, 1], a shape ``{schedule_key or prefix + '_schedule'}`` of `KINDS`."""
    from ..core.errors import AcoeError
    from ..policy.threat import check_units

    eps, start, length = (getattr(hp, f"{prefix}_{k}") for k in ("eps", "start", "length"))
    key = schedule_key or f"{prefix}_schedule"
    if not eps >= 0:
        raise AcoeError(f"{prefix}_eps must be non-negative, got {eps}")
    if not (0 <= start <= 1 and 0 <= length <= 1):
        raise AcoeError(f"{prefix}_start and {prefix}_length are fractions of the run, in [0, 1]")
    if getattr(hp, key) not in KINDS:
        raise AcoeError(f"unknown {key} '{getattr(hp, key)}' (use {', '.join(KINDS)})")
    try:
        check_units(getattr(hp, f"{prefix}_eps_units"))
    except AcoeError as exc:
        raise AcoeError(f"{prefix}_eps_units: {exc}") from None
