"""Strategically-Timed attack (Lin et al. 2017): perturb only the steps where it matters.

At each step the victim's action preference is scored,
  c(s) = max_a π(a|s) − min_a π(a|s)  for discrete actions (softmax of Q for DQN),
  c(s) = Σ_a |μ_a(s)| / σ_a(s) / |A|  for Gaussian actions (how far the mean is from "no
         action", in σ units — the continuous analogue of a strong preference),
and the inner attack (`inner`, a myopic attack name) is applied when c(s) ≥ `threshold` and
fewer than `budget` steps of this episode were attacked. `budget` is the strength knob the
paper sweeps; budget 0 is no attack. The inner attack shares the threat model (ε, its units and
per-dimension radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core.errors import AcoeError
from .base import Attack, is_myopic, make_attack, register


def preference(victim, x: torch.Tensor) -> torch.Tensor:
    """The action-preference score c(s) ``[B]`` (see module docstring)."""
    with torch.no_grad():
        d = victim.dist(x)
        if d.is_gaussian:
            return (d.mean.abs() / d.log_std.exp()).mean(-1)
        p = torch.softmax(d.logits, -1)
        return p.max(-1).values - p.min(-1).values


@dataclass
class TimedParams:
    budget: int = 100  # attacked steps per episode, at most
    threshold: float = 0.0  # minimum preference score c(s) to attack
    inner: str = "pgd"  # the myopic attack applied at chosen steps

    def validate(self) -> None:
        if self.budget < 0:
            raise AcoeError(f"budget must be non-negative, got {self.budget}")
        if not is_myopic(self.inner):
            raise AcoeError(f"inner attack must be myopic, got '{self.inner}'")


@register
class Timed(Attack):
    name = "timed"
    label = "Timed"
    kind = "timed"
    myopic = False
    Params = TimedParams
    summary = "Strategically-Timed: inner attack only where the action preference is strong, within a budget"

    def __init__(self, threat, seed: int = 0, **params):
        super().__init__(threat, seed=seed, **params)
        self.inner = make_attack(self.params.inner, threat, seed=seed)
        self.used = np.zeros(0, dtype=np.int64)

    def check(self, victim) -> None:
        super().check(victim)
        self.inner.check(victim)

    def run(self, victim, x):
        if len(self.used) < len(x):
            self.used = np.concatenate([self.used, np.zeros(len(x) - len(self.used), dtype=np.int64)])
        chosen = (preference(victim, x) >= self.params.threshold).cpu().numpy() & (
            self.used[: len(x)] < self.params.budget
        )
        if not chosen.any():
            return x
        self.used[: len(x)] += chosen
        idx = torch.as_tensor(np.flatnonzero(chosen), device=x.device)
        out = x.clone()
        out[idx] = self.inner(victim, x[idx])
        return out

    def end_episode(self, env_index: int):
        attacked = int(self.used[env_index]) if env_index < len(self.used) else 0
        if env_index < len(self.used):
            self.used[env_index] = 0
        return {"attacked_steps": attacked}
