"""RAD (Belaire, Varakantham, Nguyen, Lo; AAMAS 2024): RAD-PPO, PPO on a regret-corrected
advantage, and RAD-DQN, DQN acting on Q − w·δ.

RAD's cumulative contradictory expected regret is δ(s, a) = R(s, a) − Σ_{ŝ ∈ N(s)} R(ŝ, a) +
γ·E δ(s', π(s')), N(s) the ε-neighbourhood of the observation (its author page). RAD-PPO's code
estimates the neighbourhood term by R̲, the reward under the attack an ε-bounded attacker would
make (the action it forces changes); RAD-DQN below keeps the definition's R(ŝ, a), action fixed. As the
released code (on its WocaR base) learns it, after WocaR's worst-attack critic Q̲ has taken its TD
steps on the rollout (`worst_q.WorstAttackCritic`), the regret network δ(s, a) takes
`rad_epochs` × `rad_minibatches` MSE steps toward

    y = r − (Q̲(s, a⁻) − Q̲(s', a'⁻)) + γ·(1 − terminal)·δ⁻(s', μ(s')),

with a⁻, a'⁻ the attacker-reachable actions at s and s' (the IBP box of μ over the ball of radius
`worst_eps`, as WocaR's) that minimize δ itself (the code's ``worst_action_pgd`` on the regret
network), Q̲(s, a⁻) − Q̲(s', a'⁻) the code's estimate of the reward under that attack, δ⁻ a target
network soft-updated by `rad_tau` after each step. The policy runs on
norm(Â) − w_t·norm(δ⁻(s, a)), w_t on WocaR's schedules (`schedules.progress_weight`), plus SA-PPO's
SGLD smoothness term κ·max-KL (`StateAdversarialKL`).

For a categorical policy (ours: RAD releases only continuous-action PPO) the attacker-reachable
actions are those not dominated under IBP bounds of the logits, and E δ⁻(s', π(s')) averages
over π(·|s'). The attacker radius `worst_eps` is the training ε (the paper's ε-neighbourhood) except in the
MuJoCo preset (version 2: the code's 0.01, as WocaR-PPO's). Departures from the released code:
the IBP bounds are sound; a⁻ and a'⁻ are searched once per epoch, not per minibatch.

RAD-DQN (`rad-dqn`, ours: RAD releases no DQN code, and its RAD-DRN's training details are not in
any source we could read) follows the regret's definition directly on δ-DQN's machinery
(`delta_dqn`): δ_R(s, a) = r_φ(s, a) − mean_{ŝ ∈ N(s)} r_φ(ŝ, a), N(s) `neighbours` points uniform in
the ε-ball (the definition's sum over the neighbourhood, as an expectation) and r_φ a learned
reward model (model-free RL never sees R at ŝ); δ(s, ·) learned by TD toward
δ_R + γ·δ⁻(s', π(s')), π the acting rule argmax(Q − w·δ); w = 0.2, RAD's 1:4 weighting of regret
and reward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..core.errors import AcoeError
from .base import Part
from .cacoe.blocks import minibatches, soft_td_step, td_targets, training_victim, with_target
from .cacoe.delta_dqn import DeltaDQNParams, delta_dqn_parts, delta_dqn_policy
from .recording import StepRecorder, rollout_tensors
from .registry import method
from .sa_ppo import SAPPOParams, StateAdversarialKL
from .schedules import PROGRESS_WEIGHTS, progress_weight
from .worst_q import WorstAttackCritic, WorstQParams

RAD_ATTACK_REWARDS = ("code", "bellman")


class RegretCritic(Part):
    """RAD's regret network δ(s, a) and the regret-corrected advantage (see the module docstring)."""

    prefix = "rad"
    seed_offset = 6_053_911

    def setup(self, algo) -> None:
        h = self.hp
        critic = self.critic(algo)
        self.n_actions = critic.n_actions
        obs_dim, act_dim = critic.obs_dim, critic.act_dim
        with algo.part_rng(self.seed_offset):
            self.regret_net, self.regret_target = with_target(
                obs_dim, act_dim, self.n_actions, h.rad_layers, algo.device
            )
        self.regret_optimizer = torch.optim.Adam(self.regret_net.parameters(), lr=h.rad_lr)
        self.gen = self.generator(algo)
        self.recorder: StepRecorder | None = None

    @staticmethod
    def critic(algo) -> WorstAttackCritic:
        return WorstAttackCritic.of(algo)

    def modules(self) -> dict:
        return {
            "regret_net": self.regret_net,
            "regret_target": self.regret_target,
            "regret_optimizer": self.regret_optimizer,
        }

    def wrap_env(self, env):
        self.recorder = env if isinstance(env, StepRecorder) else StepRecorder(env)
        return self.recorder

    def rollout_start(self, algo) -> None:
        assert self.recorder is not None  # set by wrap_env
        self.recorder.clear()

    @torch.no_grad()
    def worst_reward(
        self, algo, victim, x: torch.Tensor, x_next: torch.Tensor, discount: torch.Tensor | float = 1.0
    ) -> torch.Tensor:
        """Q̲(s, a⁻) − discount·Q̲(s', a'⁻) ``[N]``: the reward under the attack that minimizes δ at s
        and s'. The code's estimate has `discount` 1; `rad_attack_reward=bellman` passes
        γ·(1 − terminal) ``[N]``, the Bellman identity's reward."""
        critic = self.critic(algo)
        a_minus = critic.worst_actions(algo, victim, x, q=self.regret_net)
        a_next = critic.worst_actions(algo, victim, x_next, q=self.regret_net)
        return critic.worst_q(x, a_minus) - discount * critic.worst_q(x_next, a_next)

    def after_collect(self, algo) -> None:
        h = self.hp
        assert self.recorder is not None  # set by wrap_env
        t = rollout_tensors(algo, self.recorder)
        victim = training_victim(algo)
        with torch.no_grad():
            nd = victim.dist(t.x_next)
        mu = nd.mean.float() if nd.is_gaussian else None
        probs = None if nd.is_gaussian else torch.softmax(nd.logits, -1)
        discount = algo.gamma * t.not_terminal if h.rad_attack_reward == "bellman" else 1.0
        losses, regret_reward = [], []
        for _ in range(h.rad_epochs):
            low = self.worst_reward(algo, victim, t.x, t.x_next, discount)
            regret_reward.append(float((t.rewards - low).mean()))
            for idx in minibatches(t.n, h.rad_minibatches, self.gen, algo.device):
                y = td_targets(
                    self.regret_target,
                    t.rewards[idx] - low[idx],
                    t.x_next[idx],
                    None if mu is None else mu[idx],
                    None if probs is None else probs[idx],
                    t.not_terminal[idx],
                    algo.gamma,
                )
                losses.append(
                    soft_td_step(
                        self.regret_net,
                        self.regret_target,
                        self.regret_optimizer,
                        (t.x[idx], t.acts[idx]),
                        y,
                        h.rad_tau,
                    )
                )
        with torch.no_grad():
            self.regret = self.regret_target(t.x, t.acts).double().cpu().view(t.T, t.E)
        self.record(algo, "regret_loss", sum(losses) / len(losses) if losses else 0.0)
        self.record(algo, "regret_reward", regret_reward[-1] if regret_reward else 0.0)
        self.record(algo, "regret_mean", float(self.regret.mean()))

    def advantages(self, algo, adv: torch.Tensor) -> torch.Tensor:
        h = self.hp
        w = progress_weight(h.rad_schedule, h.rad_weight, 1.0 - algo._current_progress_remaining)
        self.record(algo, "weight", w)
        if w <= 0:
            return adv
        if h.normalize_terms:
            norm = lambda v: (v - v.mean()) / (v.std() + 1e-8)  # noqa: E731
            return norm(adv) - w * norm(self.regret)
        return adv - w * self.regret


def rad_parts(hp) -> tuple:
    return (WorstAttackCritic, RegretCritic) + ((StateAdversarialKL,) if hp.kappa > 0 else ())


@method(
    "rad-ppo",
    base="ppo",
    label="RAD-PPO",
    summary="PPO on Â − w·δ, δ RAD's regret (CCER) learned by TD against WocaR's worst-attack critic, plus SGLD",
    parts=rad_parts,
    preset="rad-ppo",
    cost=3.9,
    log_prefix="rad",
)
@dataclass
class RADPPOParams(WorstQParams, SAPPOParams):
    """PPO + SA-PPO's SGLD term (κ, sa_eps, …) + WocaR's Q̲ (`WorstQParams`, ε_w in `sa_eps_units`)
    + RAD's regret network."""

    kappa: float = field(default=0.1, metadata={"help": "κ, weight of the SGLD smoothness term (robust_ppo_reg)"})
    rad_weight: float = field(default=0.8, metadata={"help": "w: weight of the regret at the end of its schedule"})
    rad_schedule: str = field(default="linear", metadata={"help": "w_t: linear | exp | constant (WocaR's)"})
    rad_lr: float = field(default=4e-4, metadata={"help": "Adam learning rate of the regret network"})
    rad_epochs: int = field(default=10, metadata={"help": "regret TD epochs per rollout"})
    rad_minibatches: int = field(default=32, metadata={"help": "regret TD minibatches per epoch"})
    rad_tau: float = field(default=0.001, metadata={"help": "soft update rate of the regret's target network"})
    rad_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "hidden sizes of δ (tanh)"})
    normalize_terms: bool = field(default=True, metadata={"help": "normalize Â and δ over the rollout before mixing"})
    rad_attack_reward: str = field(
        default="code",
        metadata={
            "help": "the reward under attack R̲: code: Q̲(s, a⁻) − Q̲(s', a'⁻) (released code) | "
            "bellman: Q̲(s, a⁻) − γ(1 − terminal)·Q̲(s', a'⁻) (ours)"
        },
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        self.validate_worst_q()
        if self.rad_attack_reward not in RAD_ATTACK_REWARDS:
            raise AcoeError(
                f"unknown rad_attack_reward '{self.rad_attack_reward}' (use {', '.join(RAD_ATTACK_REWARDS)})"
            )
        if self.rad_schedule not in PROGRESS_WEIGHTS:
            raise AcoeError(f"unknown rad_schedule '{self.rad_schedule}' (use {', '.join(PROGRESS_WEIGHTS)})")
        if self.rad_weight < 0:
            raise AcoeError(f"rad_weight must be non-negative, got {self.rad_weight}")
        if not 0 < self.rad_tau <= 1:
            raise AcoeError(f"rad_tau must be in (0, 1], got {self.rad_tau}")
        if self.rad_epochs < 0 or self.rad_minibatches < 1:
            raise AcoeError("rad_epochs must be ≥ 0 and rad_minibatches ≥ 1")

    def worst_q_units(self) -> str:
        return self.sa_eps_units


@method(
    "rad-dqn",
    base="dqn",
    label="RAD-DQN",
    summary="DQN acting on Q − w·δ, δ RAD's regret over a uniform ε-neighbourhood (ours: no released DQN code)",
    parts=delta_dqn_parts,
    preset="rad-dqn",
    cost=2.1,
    log_prefix="cacoe",
    customize=delta_dqn_policy,
)
@dataclass
class RADDQNParams(DeltaDQNParams):
    """δ-DQN's settings with RAD's choices: uniform weights over N(s) (the regret's expectation),
    the policy-consistent δ target δ⁻(s', π(s')), and w = `robust_lambda` 0.2 (RAD's 1:4)."""

    belief: str = field(
        default="uniform", metadata={"help": "uniform: RAD's expectation over N(s) (a2b | a3b: C-ACoE)"}
    )
    delta_target: str = field(
        default="policy",
        metadata={"help": "policy (RAD: δ⁻(s', π(s')), π = argmax(Q − wδ)) | min (δ-DQN's paper target)"},
    )
