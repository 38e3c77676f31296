"""SA-DQN (Zhang et al., NeurIPS 2020): DQN + κ·R(θ), a regularizer on the greedy action's margin
over the ε-ball, as a replay-batch loss part on `RobustDQN`.

With a* = argmax_a Q(s, a) (the current greedy action, no gradient) and hinge constant c:

* ``solver=convex`` (SA-DQN's default): R = mean_s −min(min_{y≠a*} LB[Q(ŝ,a*) − Q(ŝ,y)], c), LB
  a certified lower bound of the margin over the ball (`acoe.bounds.q_margin_lower`, the margin
  folded into the last layer). With ``bound=crown-ibp`` LB = β·CROWN-IBP + (1 − β)·IBP, β =
  (ε_max − ε)/ε_max (CROWN-IBP while ε is small, pure IBP at ε_max), as SA-DQN; ``bound=ibp``
  is IBP throughout (SA-DQN's ``convex_start_beta=0``).
* ``solver=pgd``: R = mean_s clamp(max_{y≠a*} Q(ŝ,y) − Q(ŝ,a*), min=−c), ŝ from `sa_pgd_steps`
  signed-gradient steps maximizing that margin in the ball (5 in SA-DQN's training).

ε (policy-input units: [0, 1] pixels, so Atari's 1/255) ramps from 0 to `sa_eps` between
`sa_start` and `sa_start + sa_length` (fractions of the run's steps; SA-DQN starts at 1.5M of 6M
frames and ramps over 4M) on SA-DQN's "smoothed" curve (`sa_schedule`, `acoe.algorithms.schedules.ramp`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..core.errors import AcoeError
from .base import Part
from .cacoe.blocks import training_victim
from .dqn import DQNParams
from .registry import method
from .schedules import check_ramp, ramp


def _others_min(margins: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """min over y ≠ a* of ``margins`` ``[N, A]`` → ``[N]`` (the a* column ignored)."""
    masked = margins.clone()
    masked.scatter_(1, actions.view(-1, 1), float("inf"))
    return masked.min(-1).values


class CertifiedMargin(Part):
    """κ·R on every replay batch (see the module docstring)."""

    prefix = "sa"
    seed_offset = 5_915_587

    def setup(self, algo) -> None:
        self.gen = self.generator(algo)

    def eps_fraction(self, algo) -> float:

        h = self.hp
        return ramp(algo.num_timesteps / max(algo._total_timesteps, 1), h.sa_start, h.sa_length, h.sa_schedule)

    def loss(self, algo, data, out) -> dict:
        h = self.hp
        frac = self.eps_fraction(algo)
        eps = h.sa_eps * frac
        self.record(algo, "eps", eps)
        if eps <= 0:
            return {"hinge": (h.kappa, torch.zeros((), device=out["q"].device))}
        victim = training_victim(algo, decision=False)
        q_net = algo.policy.q_net
        x = victim.to_input(data.observations)
        greedy = out["q"].detach().argmax(-1)
        threat = victim.threat(eps, h.sa_eps_units)
        if h.solver == "convex":
            from .. import bounds

            lo, hi = threat.box(x)
            dtype = next(q_net.parameters()).dtype  # the box in the network's precision
            lo, hi = victim._sb3_obs(lo.to(dtype)), victim._sb3_obs(hi.to(dtype))
            lb = bounds.q_margin_lower(q_net, lo, hi, greedy, method="ibp")
            beta = 1.0 - frac  # CROWN-IBP's share: 1 at the start of the ramp, 0 at ε_max
            if h.bound == "crown-ibp" and beta > 0:
                lb = beta * bounds.q_margin_lower(q_net, lo, hi, greedy, method="crown-ibp") + (1 - beta) * lb
            worst = _others_min(lb, greedy)
            reg = -torch.clamp(worst, max=h.hinge_c)
            self.record(algo, "certified", float((worst.detach() > 0).float().mean()))
        else:
            from ..policy.ascent import signed_ascent

            def margin(v):  # max_{y≠a*} Q(v, y) − Q(v, a*), to be maximized
                q = q_net(victim._sb3_obs(v))
                return -_others_min(q.gather(1, greedy.view(-1, 1)) - q, greedy)

            x_hat = signed_ascent(
                margin,
                x,
                threat,
                h.sa_pgd_steps,
                threat.radius_like(x) / max(h.sa_pgd_steps, 1),
                self.gen,
                start="clean",
                keep_best=False,
            )
            reg = torch.clamp(margin(x_hat.detach()), min=-h.hinge_c)
        return {"hinge": (h.kappa, reg.mean())}


def sa_dqn_parts(hp) -> tuple:
    return (CertifiedMargin,)


@method(
    "sa-dqn",
    base="dqn",
    label="SA-DQN",
    summary="DQN + κ·hinge on the certified (IBP) or PGD margin of the greedy action",
    parts=sa_dqn_parts,
    preset="sa-dqn",
    cost=4.4,
    log_prefix="sa",
)
@dataclass
class SADQNParams(DQNParams):
    """DQN settings plus SA-DQN's (ε in `sa_eps_units`, policy-input by default)."""

    solver: str = field(default="convex", metadata={"help": "convex (certified margin bound) | pgd (attacked margin)"})
    kappa: float = field(default=0.005, metadata={"help": "κ, weight of the regularizer"})
    sa_eps: float = field(default=1 / 255, metadata={"help": "radius ε of the ball at the end of the ramp"})
    sa_eps_units: str = field(default="policy", metadata={"help": "units of sa_eps: policy | raw"})
    sa_start: float = field(default=0.25, metadata={"help": "fraction of the run at which ε starts ramping from 0"})
    sa_length: float = field(default=2 / 3, metadata={"help": "fraction of the run over which ε ramps to sa_eps"})
    sa_schedule: str = field(default="smoothed", metadata={"help": "ε ramp: smoothed (SA-DQN's) | linear | expo"})
    hinge_c: float = field(default=1.0, metadata={"help": "hinge constant c"})
    sa_pgd_steps: int = field(default=5, metadata={"help": "PGD steps of solver=pgd"})
    bound: str = field(
        default="crown-ibp",
        metadata={"help": "convex solver's bounds: crown-ibp (mixed into IBP as ε grows, SA-DQN) | ibp"},
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if self.solver not in ("convex", "pgd"):
            raise AcoeError(f"unknown solver '{self.solver}' (use convex or pgd)")
        if self.bound not in ("ibp", "crown-ibp"):
            raise AcoeError(f"unknown bound '{self.bound}' (use ibp or crown-ibp)")
        if self.kappa < 0 or not self.sa_eps >= 0 or self.hinge_c < 0 or self.sa_pgd_steps < 0:
            raise AcoeError("kappa, sa_eps, hinge_c and sa_pgd_steps must be non-negative")

        check_ramp(self, "sa")
