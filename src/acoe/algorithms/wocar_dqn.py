"""WocaR-DQN (Liang et al., NeurIPS 2022; the released RADIAL-based "RA-DQN"): DQN with a worst-attack
Q-network and RADIAL's IBP loss.

* Worst-attack critic Q̲ (a Q-network of the run's architecture, no target network, as the code):
  every `worst_rate` replay batches one step on min(δ², |δ|) toward
  r + γ·(1 − d)·min_{a' ∈ A_adv(s')} Q̲(s', a'), A_adv(s') the actions an ε_w-bounded attacker can
  make greedy: those not dominated under IBP bounds of Q over B∞(s', ε_w) (u_i ≥ l_j for every j).
* Main loss on every replay batch: κ_t·TD + (1 − κ_t)·L_adv. TD is the natural loss (double-DQN,
  min(δ², |δ|)) with the next action chosen by argmax[(1 − ρ)·Q(s') + ρ·Q̲(s')] (ρ = `worst_ratio`,
  0.05); L_adv is RADIAL's "approach 1": Σ_y min(d², d), d = max(|Q_u(s, y) − t_y|, |Q_l(s, y) − t_y|),
  t the TD target for the taken action and Q(s, y) for the others, bounds over B∞(s, ε_t). κ_t goes
  linearly from 1 to `kappa_end` (0.5) on ε's ramp.

Departures from the released code, following the paper: A_adv is bounded at s' with the training
ε (`worst_eps`; the code uses ε 1e-3 and the mask of s for s'), and ε reaches its final value within
the run (the code's ramp, f / max(3M, total frames), stops at ⅔ of 1/255 in a 2M-frame run).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..core.errors import AcoeError
from .base import Part, td_error_loss
from .cacoe.blocks import training_victim
from .dqn import NaturalDQNParams
from .radial import _policy_input, bounded_td_loss, q_bounds_over
from .registry import method
from .schedules import check_ramp, ramp
from .wocar import undominated


class WorstAttackQ(Part):
    """Q̲ and WocaR-DQN's loss on every replay batch (see the module docstring)."""

    prefix = "wocar"
    seed_offset = 9_412_117

    def setup(self, algo) -> None:
        with algo.part_rng(self.seed_offset):
            self.worst_q = algo.policy.make_q_net()
        self.worst_optimizer = torch.optim.Adam(self.worst_q.parameters(), lr=self.hp.worst_lr)
        self.calls, self.worst_loss = 0, 0.0

    def modules(self) -> dict:
        return {"worst_q": self.worst_q, "worst_optimizer": self.worst_optimizer}

    def fraction(self, algo) -> float:
        h = self.hp
        return ramp(algo.num_timesteps / max(algo._total_timesteps, 1), h.wocar_start, h.wocar_length, h.wocar_schedule)

    def base_weight(self, algo) -> float:
        return 0.0  # the TD loss is this part's own (its next action mixes in Q̲)

    def loss(self, algo, data, out) -> dict:
        h = self.hp
        frac = self.fraction(algo)
        eps = h.wocar_eps * frac
        kappa = 1.0 - frac * (1.0 - h.kappa_end)
        self.record(algo, "eps", eps)
        self.record(algo, "kappa", kappa)
        q = out["q"]
        a = data.actions.long().view(-1, 1)
        discounts = data.discounts if data.discounts is not None else algo.gamma
        with torch.no_grad():
            mixed = (1 - h.worst_ratio) * algo.q_net(data.next_observations) + h.worst_ratio * self.worst_q(
                data.next_observations
            )
            best = mixed.argmax(dim=1, keepdim=True)
            target = data.rewards + (1 - data.dones) * discounts * algo.q_net_target(data.next_observations).gather(
                1, best
            )
        td = td_error_loss(q.gather(1, a) - target, h.td_loss).mean()
        victim = training_victim(algo, decision=False)
        terms = {"td": (kappa, td)}
        if eps > 0 and kappa < 1:
            lower, upper = q_bounds_over(algo, victim, _policy_input(victim, data.observations), eps, h.wocar_eps_units)
            terms["radial"] = (1 - kappa, bounded_td_loss(q, lower, upper, a, target).mean())
        else:
            terms["radial"] = (0.0, torch.zeros((), device=q.device))
        self.calls += 1
        if self.calls % max(h.worst_rate, 1) == 1 or h.worst_rate <= 1:  # the first batch, then every worst_rate
            self.worst_loss = self.worst_step(algo, victim, data, discounts)
        self.record(algo, "worst_loss", self.worst_loss)
        return terms

    def worst_step(self, algo, victim, data, discounts) -> float:
        """One TD step of Q̲ toward the least Q̲ over the attacker-reachable next actions."""
        h = self.hp
        x_next = _policy_input(victim, data.next_observations)
        with torch.no_grad():
            lower, upper = q_bounds_over(algo, victim, x_next, h.worst_eps, h.wocar_eps_units)
            q_next = self.worst_q(data.next_observations).masked_fill(~undominated(lower, upper), float("inf"))
            target = (
                data.rewards.flatten()
                + (1 - data.dones.flatten()) * torch.as_tensor(discounts).flatten() * q_next.min(-1).values
            )
        pred = self.worst_q(data.observations).gather(1, data.actions.long().view(-1, 1)).squeeze(1)
        loss = td_error_loss(pred - target, "min-sq-abs").mean()
        self.worst_optimizer.zero_grad()
        loss.backward()
        self.worst_optimizer.step()
        self.worst_optimizer.zero_grad(set_to_none=True)
        return float(loss.detach())


def wocar_dqn_parts(hp) -> tuple:
    return (WorstAttackQ,)


@method(
    "wocar-dqn",
    base="dqn",
    label="WocaR-DQN",
    summary="DQN with a worst-attack Q-network (IBP attacker set) in its target and RADIAL's IBP loss",
    parts=wocar_dqn_parts,
    preset="wocar-dqn",
    cost=2.5,
    log_prefix="wocar",
)
@dataclass
class WocarDQNParams(NaturalDQNParams):
    """DQN settings with WocaR-DQN's (double-DQN, min(δ², |δ|), no dueling head; ε in
    `wocar_eps_units`, policy-input by default: Atari's 1/255)."""

    dueling: bool = field(default=False, metadata={"help": "dueling Q-network (WocaR-DQN's are not)"})
    wocar_eps: float = field(default=1 / 255, metadata={"help": "radius ε of RADIAL's loss at the end of the ramp"})
    wocar_eps_units: str = field(default="policy", metadata={"help": "units of wocar_eps and worst_eps: policy | raw"})
    wocar_start: float = field(default=0.0, metadata={"help": "fraction of the run at which ε and κ start ramping"})
    wocar_length: float = field(default=1.0, metadata={"help": "fraction of the run over which they ramp"})
    wocar_schedule: str = field(default="linear", metadata={"help": "ramp: linear (WocaR-DQN's) | smoothed | expo"})
    worst_eps: float = field(
        default=1 / 255,
        metadata={"help": "ε_w, radius of the attacker set (the paper: the training ε; the code: 1e-3)"},
    )
    kappa_end: float = field(default=0.5, metadata={"help": "κ at the end of the ramp (from 1)"})
    worst_ratio: float = field(default=0.05, metadata={"help": "ρ: weight of Q̲ in the double-DQN action choice"})
    worst_rate: int = field(default=10, metadata={"help": "replay batches between Q̲ updates"})
    worst_lr: float = field(default=1.25e-4, metadata={"help": "Adam learning rate of Q̲"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        check_ramp(self, "wocar")
        if self.dueling:
            raise AcoeError("WocaR-DQN's networks are not dueling: leave dueling off")
        if not 0 <= self.kappa_end <= 1 or not 0 <= self.worst_ratio <= 1:
            raise AcoeError("kappa_end and worst_ratio must be in [0, 1]")
        if not self.worst_eps >= 0 or self.worst_rate < 1 or not self.worst_lr > 0:
            raise AcoeError("worst_eps must be ≥ 0, worst_rate ≥ 1 and worst_lr > 0")
