"""CAR-DQN (Li et al., ICML 2024): DQN that minimizes a surrogate of the Bellman ∞-error, the
worst case over the batch's states of the worst-case TD error over each state's ε-ball.

On a replay batch with double-DQN targets y_i and the natural TD loss h (the method's
`td_loss`: CAR-DQN's IBP code uses min(x², x), its PGD code the smooth L1):

* ``solver=ibp`` (CAR-DQN's default): ℓ_i = h(max(|Q_u(s_i, a_i) − y_i|, |Q_l(s_i, a_i) − y_i|)),
  [Q_l, Q_u] IBP bounds of Q over B∞(s_i, ε) (`acoe.bounds`; a dueling head folded into one
  linear layer, tighter than the code's V and A bounded apart).
* ``solver=pgd``: ℓ_i = h(Q(ŝ_i, a_i) − y_i), ŝ_i from `car_pgd_steps` signed-gradient steps
  from a random start maximizing that TD loss in the ball (5 in CAR-DQN's PGD defaults).

The sup over the batch is softened: p = softmax(ℓ / λ) (no gradient), L = Σ_i p_i·ℓ_i, λ =
`car_lambda` (1). CAR-DQN trains on L alone (``td_weight`` 0); `td_weight` κ mixes in the natural
loss as κ·TD + (1 − κ)·L (its ``trades`` option); κ 1 is the natural variant alone. ε follows
`acoe.algorithms.schedules.ramp` over fractions of the run (IBP: smoothed, 50k → 4M of 4.5M frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..core.errors import AcoeError
from ..policy.ascent import signed_ascent
from .base import Part, td_error_loss
from .dqn import NaturalDQNParams
from .radial import _policy_input, collection_victim, q_bounds_over
from .registry import method
from .schedules import check_ramp, ramp

SOLVERS = ("ibp", "pgd")
HEADS = ("folded", "streams")


def soft_worst(losses: torch.Tensor, lam: float) -> torch.Tensor:
    """Σ_i p_i·ℓ_i with p = softmax(ℓ / λ) detached: a smooth max over the batch ``[N]`` → scalar,
    between mean(ℓ) (λ → ∞) and max(ℓ) (λ → 0)."""
    p = torch.softmax(losses.detach() / lam, dim=0)
    return (p * losses).sum()


class BellmanInfError(Part):
    """CAR-DQN's loss on every replay batch (see the module docstring)."""

    prefix = "car"
    seed_offset = 7_340_021

    def setup(self, algo) -> None:
        self.gen = self.generator(algo)

    def eps(self, algo) -> float:
        h = self.hp
        return h.car_eps * ramp(
            algo.num_timesteps / max(algo._total_timesteps, 1), h.car_start, h.car_length, h.car_schedule
        )

    def base_weight(self, algo) -> float:
        return self.hp.td_weight

    def loss(self, algo, data, out) -> dict:
        h = self.hp
        eps = self.eps(algo)
        self.record(algo, "eps", eps)
        if h.td_weight >= 1:
            return {}
        q, y = out["q"], out["target"].flatten()
        a = data.actions.long().view(-1, 1)
        if eps <= 0:
            err = q.gather(1, a).squeeze(1) - y
        elif h.solver == "ibp":
            victim = collection_victim(self, algo)
            lower, upper = q_bounds_over(
                algo, victim, _policy_input(victim, data.observations), eps, h.car_eps_units, head=h.car_ibp_head
            )
            err = torch.maximum((upper.gather(1, a).squeeze(1) - y).abs(), (lower.gather(1, a).squeeze(1) - y).abs())
        else:
            err = self.pgd_error(algo, data, a, y, eps)
        per_state = td_error_loss(err, h.td_loss)
        loss = soft_worst(per_state, h.car_lambda)
        self.record(algo, "mean_loss", float(per_state.detach().mean()))
        return {"inf_loss": (1 - h.td_weight, loss)}

    def pgd_error(self, algo, data, a, y, eps: float) -> torch.Tensor:

        h = self.hp
        victim = collection_victim(self, algo)
        q_net = algo.policy.q_net
        x = _policy_input(victim, data.observations)
        threat = victim.threat(eps, h.car_eps_units)

        def td(v):  # per-state TD loss at v, to be maximized
            return td_error_loss(q_net(victim._sb3_obs(v)).gather(1, a).squeeze(1) - y, h.td_loss)

        steps = max(h.car_pgd_steps, 1)
        x_hat = signed_ascent(
            td, x, threat, h.car_pgd_steps, threat.radius_like(x) / steps, self.gen, start="ball", keep_best=False
        )
        return q_net(victim._sb3_obs(x_hat.detach())).gather(1, a).squeeze(1) - y


def car_parts(hp) -> tuple:
    return (BellmanInfError,)


@method(
    "car-dqn",
    base="dqn",
    label="CAR-DQN",
    summary="DQN on a softmax-weighted worst-case (IBP or PGD) TD error: the Bellman ∞-error surrogate",
    parts=car_parts,
    preset="car-dqn",
    cost=5.2,
    log_prefix="car",
)
@dataclass
class CARDQNParams(NaturalDQNParams):
    """DQN settings with CAR-DQN's natural variant (dueling, double-DQN, h = min(δ², |δ|) for its
    IBP solver, huber for PGD) and its ∞-error loss (ε in `car_eps_units`, policy-input by default:
    Atari's 1/255)."""

    solver: str = field(default="ibp", metadata={"help": "ibp (certified worst-case TD error) | pgd (attacked)"})
    car_eps: float = field(default=1 / 255, metadata={"help": "radius ε of the ball at the end of the ramp"})
    car_eps_units: str = field(default="policy", metadata={"help": "units of car_eps: policy | raw"})
    car_lambda: float = field(default=1.0, metadata={"help": "λ, softmax temperature of the batch weights"})
    td_weight: float = field(default=0.0, metadata={"help": "κ of κ·TD + (1 − κ)·L (CAR-DQN: 0, L alone)"})
    car_pgd_steps: int = field(default=5, metadata={"help": "PGD steps of solver=pgd"})
    car_ibp_head: str = field(
        default="folded",
        metadata={
            "help": "IBP through a dueling head: folded (one MLP, block-diagonal hidden layers) | streams (each "
            "stream apart: the same bounds up to float32 rounding, about half the cost)"
        },
    )
    car_start: float = field(
        default=50_000 / 4_500_000,
        metadata={"help": "fraction of the run at which ε starts ramping (CAR-DQN IBP: 50k of 4.5M frames)"},
    )
    car_length: float = field(
        default=3_950_000 / 4_500_000,
        metadata={"help": "fraction of the run over which ε ramps (CAR-DQN IBP: 50k → 4M of 4.5M frames)"},
    )
    car_schedule: str = field(default="smoothed", metadata={"help": "ε ramp: smoothed | expo | linear"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        check_ramp(self, "car")
        if self.solver not in SOLVERS:
            raise AcoeError(f"unknown solver '{self.solver}' (use {', '.join(SOLVERS)})")
        if self.car_ibp_head not in HEADS:
            raise AcoeError(f"unknown car_ibp_head '{self.car_ibp_head}' (use {', '.join(HEADS)})")
        if self.car_pgd_steps < 0:
            raise AcoeError("car_pgd_steps must be non-negative")
        if not self.car_lambda > 0:
            raise AcoeError(f"car_lambda must be positive, got {self.car_lambda}")
        if not 0 <= self.td_weight <= 1:
            raise AcoeError(f"td_weight must be in [0, 1], got {self.td_weight}")
