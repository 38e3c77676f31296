"""What a policy reads, and the threat model around it: one place for pixels, bounds and ε units.

A `PolicyInput` describes the policy input (the space attacks perturb and beliefs sample):
pixels scaled to [0, 1] or a vector, its shape, its bounds in policy-input units, and
`raw_scale`, the policy-input units per raw observation unit (see `threat.raw_scale`).
`PolicyInput.threat(eps, units)` is the `ThreatModel` of that input at radius ε in ``policy`` or
``raw`` units. Two sources cover every policy acoe attacks or trains:

* a trained policy with its frozen normalizer: built by `acoe.runs.agent.Agent.input`;
* `from_model(model)` — an SB3 model being trained: bounds from its VecNormalize ``clip_obs``
  (unbounded without observation normalization), [0, 1] for pixels (3-D observations), and
  `raw_scale` from the normalizer's statistics as they are now.

`flat()` is the same input read as one vector (an LSTM's view of highway's 2-D observations).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .threat import ThreatModel, make_threat, raw_scale


def _flat(value: Any, shape: tuple[int, ...]) -> Any:
    """A bound or scale as one vector ``[prod(shape)]`` (float32); scalars and None unchanged."""
    if value is None or np.ndim(value) == 0:
        return value
    return np.broadcast_to(np.asarray(value, dtype=np.float32), shape).reshape(-1).copy()


@dataclass(frozen=True, eq=False)
class PolicyInput:
    """The policy input: `shape` of one input, `pixels` (frames scaled to [0, 1]), bounds `low`
    and `high` (scalars or arrays broadcastable to `shape`, policy-input units; None: unbounded)
    and `raw_scale` (None where raw and policy-input units coincide, else a float or an array
    ``[*shape]`` of policy-input units per raw unit); `features` maps the env's feature names to
    indices of the flattened input (None: the env names none; see `envs.feature_names`)."""

    shape: tuple[int, ...]
    pixels: bool = False
    low: Any = None
    high: Any = None
    raw_scale: Any = None
    features: Any = None

    def threat(self, eps: float, units: str = "policy", dims: Any = None, eps_dim: Any = None) -> ThreatModel:
        """The `ThreatModel` at radius `eps` in `units` (``policy`` | ``raw``) inside the bounds;
        `dims`/`eps_dim` make it partial (`ThreatModel.restrict`: by index or by feature name)."""
        size = int(np.prod(self.shape, dtype=np.int64))
        threat = make_threat(
            eps, units, low=self.low, high=self.high, scale=self.raw_scale, size=size, features=self.features
        )
        return threat.restrict(dims, eps_dim)

    def flat(self) -> PolicyInput:
        """The same input as one vector ``[prod(shape)]``: array bounds and scale flattened."""
        size = int(np.prod(self.shape, dtype=np.int64))
        return replace(
            self,
            shape=(size,),
            low=_flat(self.low, self.shape),
            high=_flat(self.high, self.shape),
            raw_scale=_flat(self.raw_scale, self.shape),
        )

    @classmethod
    def from_model(cls, model) -> PolicyInput:
        """The input of an SB3 `model` being trained: ±``clip_obs`` of its VecNormalize where it
        normalizes observations, [0, 1] for pixels (3-D observations), unbounded otherwise; the
        raw-unit scale from the normalizer's running statistics now (they move as training goes)."""
        shape = tuple(model.observation_space.shape)
        pixels = len(shape) == 3
        venv = model.get_vec_normalize_env()
        normalized = venv is not None and venv.norm_obs
        clip = venv.clip_obs if normalized else None
        low, high = (0.0, 1.0) if pixels else ((-clip, clip) if clip is not None else (None, None))
        scale = raw_scale(venv.obs_rms if normalized else None, venv.epsilon if normalized else 1e-8, pixels)
        return cls(shape, pixels=pixels, low=low, high=high, raw_scale=scale)
