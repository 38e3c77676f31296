"""WocaR-PPO (Liang et al., NeurIPS 2022): PPO with a worst-case-aware advantage.

A worst-attack critic Q̲(s, a) learns the worst-attack Bellman operator over the actions an
ε_w-bounded attacker can make the policy take, over-approximated by IBP bounds
(`worst_q.WorstAttackCritic`: its search in the IBP box of μ, WocaR's ``worst_action_pgd``, for a
Gaussian policy; the IBP-undominated actions for a categorical one, ours: WocaR defines no
discrete PPO).

The policy's advantage is Â + w_t·Q̲_target(s, a), both terms normalized over the rollout
(`normalize_terms`, as the code normalizes both), with w_t = min(1, q_weight·t/T) (``linear``),
min(1, (q_weight·t/T)³) (``exp``) or q_weight (``constant``), t/T the run's progress
(`schedules.progress_weight`); plus SA-PPO's
SGLD smoothness term κ·max-KL (`StateAdversarialKL`: the settings `kappa`, `sa_eps`, … of SA-PPO).

The attacker set's radius ε_w is `worst_eps`: the paper's training ε by default here and in the
highway and classic presets, the released code's 0.01 in the MuJoCo preset (version 2), where the
IBP box of μ at the training ε is wider than the action range (docs/methods.md, WocaR-PPO).
Departures from the released code (the method as its paper defines it): its IBP bounds are sound (the code's walk of the Gaussian policy is not; BASELINES.md). The
state-importance weight the paper mentions is absent from the released loss and here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..core.errors import AcoeError
from .registry import method
from .sa_ppo import SAPPOParams, StateAdversarialKL
from .schedules import PROGRESS_WEIGHTS, progress_weight
from .worst_q import WorstAttackCritic, WorstQParams, undominated, worst_gaussian_action  # noqa: F401 (re-exported)

SCHEDULES = PROGRESS_WEIGHTS


class WorstCaseCritic(WorstAttackCritic):
    """Q̲ and the worst-case-aware advantage Â + w_t·Q̲ (see the module docstring)."""

    def weight(self, algo) -> float:
        return progress_weight(self.hp.q_schedule, self.hp.q_weight, 1.0 - algo._current_progress_remaining)

    def advantages(self, algo, adv: torch.Tensor) -> torch.Tensor:
        w = self.weight(algo)
        self.record(algo, "weight", w)
        if w <= 0:
            return adv
        if self.hp.normalize_terms:
            norm = lambda t: (t - t.mean()) / (t.std() + 1e-8)  # noqa: E731
            return norm(adv) + w * norm(self.q_taken)
        return adv + w * self.q_taken


def wocar_parts(hp) -> tuple:
    return (WorstCaseCritic, StateAdversarialKL) if hp.kappa > 0 else (WorstCaseCritic,)


# cost 2.7: benchmarks/method_cost.py (the grid's 1M-step Hopper-v5 runs, two at a time: 4,835–4,924 s
# against PPO's 1,100–1,450 s)
@method(
    "wocar-ppo",
    base="ppo",
    label="WocaR-PPO",
    summary="PPO with a worst-attack critic Q̲ (IBP attacker set) in its advantage, plus SA-PPO's SGLD term",
    parts=wocar_parts,
    preset="wocar-ppo",
    cost=2.7,
    log_prefix="wocar",
)
@dataclass
class WocarPPOParams(WorstQParams, SAPPOParams):
    """PPO + SA-PPO's SGLD term (κ, sa_eps, …) + WocaR's worst-attack critic (ε_w in `sa_eps_units`)."""

    kappa: float = field(
        default=0.1, metadata={"help": "κ, weight of the SGLD smoothness term (WocaR: robust_ppo_reg)"}
    )
    q_weight: float = field(
        default=0.8, metadata={"help": "w: weight of Q̲ in the advantage at the end of its schedule"}
    )
    q_schedule: str = field(default="linear", metadata={"help": "w_t: linear | exp | constant"})
    normalize_terms: bool = field(default=True, metadata={"help": "normalize Â and Q̲ over the rollout before adding"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if self.q_schedule not in SCHEDULES:
            raise AcoeError(f"unknown q_schedule '{self.q_schedule}' (use {', '.join(SCHEDULES)})")
        self.validate_worst_q()
        if self.q_weight < 0:
            raise AcoeError(f"q_weight must be non-negative, got {self.q_weight}")

    def worst_q_units(self) -> str:
        return self.sa_eps_units
