"""EXP3 over K arms: the test-time adaptation of Protected (Liu et al., ICLR 2024) over its set of
non-dominated policies, one arm per policy and one episode per round.

As Protected's code sets it (umd-huang-lab/PROTECTED, ``policy_gradients/exp3.py`` and
``dynamic_attack.py``): weights w start at 1; each round draws arm i with p = w / Σ w, observes the
episode's return r, and updates only that arm,

    w_i ← w_i · exp(η · r̂),   r̂ = (r / normalizer) / (p_i + γ),

with η = lr · √(ln K / (K·T)) for a horizon of T rounds and γ = η / 2 (the implicit-exploration
estimator: no uniform mixing in p). The code's defaults: lr 5.0 (its CLI; 2.0 in the class),
normalizer 6000 (MuJoCo returns), T 2,000 rounds (the paper reports 800).

Here the weights are kept as logarithms (p = softmax(log w)), so long horizons cannot overflow;
the probabilities are the code's wherever its weights are finite. Draws come from the instance's
own generator, seeded explicitly, so a run of rounds is reproducible from (seed, rewards).

How fast it concentrates: if arm b's mean normalized reward exceeds every other's by Δ, its
log-weight gains about η·Δ per round on each other arm (E[r̂_i] = μ_i · p_i / (p_i + γ) ≈ μ_i), so
p_b ≥ 1 − δ once (K − 1)·exp(−η·Δ·t) ≤ δ, i.e. after t ≈ ln((K − 1)/δ) / (η·Δ) rounds.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.errors import AcoeError


class EXP3:
    """EXP3 over `k` arms for a horizon of `rounds` (see the module docstring)."""

    def __init__(self, k: int, rounds: int, lr: float = 5.0, normalizer: float = 1.0, seed: int = 0):
        if k < 1:
            raise AcoeError(f"EXP3 needs at least one arm, got {k}")
        if rounds < 1:
            raise AcoeError(f"EXP3 needs at least one round, got {rounds}")
        if not lr > 0 or not normalizer > 0:
            raise AcoeError(f"EXP3's lr and normalizer must be positive, got {lr} and {normalizer}")
        self.k, self.rounds, self.lr, self.normalizer = k, rounds, lr, normalizer
        self.eta = lr * math.sqrt(math.log(k) / (k * rounds)) if k > 1 else 0.0
        self.gamma = self.eta / 2
        self.log_w = np.zeros(k)
        self.rng = np.random.default_rng(seed)

    def probs(self) -> np.ndarray:
        """p ``[K]``: the current sampling distribution, softmax(log w)."""
        z = np.exp(self.log_w - self.log_w.max())
        return z / z.sum()

    def sample(self) -> int:
        """An arm drawn from `probs` with the instance's generator."""
        return int(self.rng.choice(self.k, p=self.probs()))

    def update(self, arm: int, reward: float) -> None:
        """The played `arm` saw `reward` (in the env's units; divided by `normalizer`)."""
        if not 0 <= arm < self.k:
            raise AcoeError(f"EXP3 arm {arm} is not in 0..{self.k - 1}")
        p = self.probs()[arm]
        self.log_w[arm] += self.eta * (reward / self.normalizer) / (p + self.gamma)

    def state_dict(self) -> dict:
        """Everything needed to continue the same rounds (`load_state_dict`): weights and generator."""
        return {"log_w": self.log_w.tolist(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.log_w = np.asarray(state["log_w"], dtype=np.float64)
        self.rng.bit_generator.state = state["rng"]
