"""WocaR-PPO (Liang et al., NeurIPS 2022): PPO with a worst-case-aware advantage.

A worst-attack critic Q̲(s, a) learns the worst-attack Bellman operator,
Q̲(s, a) = r + γ·min_{a' ∈ A_adv(s')} Q̲(s', a'), A_adv(s') = {π(ŝ) : ŝ ∈ B∞(s', ε_w)} the actions an
ε_w-bounded attacker can make the policy take, over-approximated by certified bounds
(`acoe.bounds`): for a Gaussian policy the IBP box [l, u] of μ over the ball, in which the
minimizing action is found by `worst_steps` signed steps of size (u − l)/K from μ(s') (as the code's
``worst_action_pgd``); for a categorical policy (ours: WocaR defines no discrete PPO) the actions
not dominated under IBP bounds of the logits (u_i ≥ l_j for every j, as WocaR-DQN's mask), of which
the one with the least Q̲. After every rollout Q̲ takes `q_epochs` × `q_minibatches` TD steps (MSE,
a target network updated softly by `q_tau` after each step) on the rollout's transitions.

The policy's advantage is Â + w_t·Q̲_target(s, a), both terms normalized over the rollout
(`normalize_terms`, as the code normalizes both), with w_t = min(1, q_weight·t/T) (``linear``),
min(1, (q_weight·t/T)³) (``exp``) or q_weight (``constant``), t/T the run's progress; plus SA-PPO's
SGLD smoothness term κ·max-KL (`StateAdversarialKL`: the settings `kappa`, `sa_eps`, … of SA-PPO).

Departures from the released code (the method as its paper defines it): the attacker set uses the
training radius ε_w = `worst_eps` (the code hard-codes 0.01; `--set worst_eps=0.01` restores it),
and its IBP bounds are sound (the code's walk of the Gaussian policy is not; BASELINES.md). The
state-importance weight the paper mentions is absent from the released loss and here too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from ..cacoe import RewardModel, training_victim
from ..errors import AcoeError
from .base import Part
from .delta_ppo import StepRecorder, next_observations
from .registry import method
from .sa_ppo import SAPPOParams, StateAdversarialKL

SCHEDULES = ("linear", "exp", "constant")


def worst_gaussian_action(q: torch.nn.Module, x: torch.Tensor, mu: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor,
                          steps: int) -> torch.Tensor:
    """argmin_a Q̲(x, a) over the box ``[lo, hi]`` ``[N, A]`` by `steps` signed steps of size
    (hi − lo)/steps from `mu`, clipped to the box (no gradient to Q̲'s parameters). Per row the
    iterate with the least Q̲ is kept, the start included (the code returns the last one), so
    Q̲(x, a⁻) ≤ Q̲(x, μ) always."""
    a = torch.minimum(torch.maximum(mu.detach(), lo), hi)
    step = (hi - lo) / max(steps, 1)
    with torch.no_grad():
        best, best_q = a.clone(), q(x, a)
    for _ in range(steps):
        a = a.detach().requires_grad_(True)
        with torch.enable_grad():
            (grad,) = torch.autograd.grad(q(x, a).sum(), a)
        a = torch.minimum(torch.maximum(a - step * grad.sign(), lo), hi).detach()
        with torch.no_grad():
            value = q(x, a)
            better = value < best_q
            best = torch.where(better.unsqueeze(-1), a, best)
            best_q = torch.where(better, value, best_q)
    return best


def undominated(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Bool ``[N, A]``: actions whose logit upper bound reaches every lower bound (u_i ≥ max_j l_j),
    i.e. that an attacker within the box can make the argmax."""
    return hi >= lo.max(-1, keepdim=True).values


class WorstCaseCritic(Part):
    """Q̲ and the worst-case-aware advantage (see the module docstring)."""

    prefix = "wocar"
    seed_offset = 8_180_623

    def setup(self, algo) -> None:
        h = self.hp
        space = algo.action_space
        if len(algo.observation_space.shape) != 1:
            raise AcoeError("wocar-ppo supports vector observations (its critic reads [s, a]); use wocar-dqn for pixels")
        self.n_actions = int(space.n) if isinstance(space, gym.spaces.Discrete) else None
        act_dim = self.n_actions or int(np.prod(space.shape))
        obs_dim = int(np.prod(algo.observation_space.shape))
        with algo.part_rng(self.seed_offset):  # the policy's RNG stream stays untouched
            self.worst_q = RewardModel(obs_dim, act_dim, self.n_actions, list(h.q_layers)).to(algo.device)
            self.worst_q_target = RewardModel(obs_dim, act_dim, self.n_actions, list(h.q_layers)).to(algo.device)
        self.worst_q_target.load_state_dict(self.worst_q.state_dict())
        self.worst_q_target.requires_grad_(False)
        self.q_optimizer = torch.optim.Adam(self.worst_q.parameters(), lr=h.q_lr)
        self.gen = self.generator(algo)
        self.recorder: StepRecorder | None = None

    def modules(self) -> dict:
        return {"worst_q": self.worst_q, "worst_q_target": self.worst_q_target, "q_optimizer": self.q_optimizer}

    def wrap_env(self, env):
        self.recorder = env if isinstance(env, StepRecorder) else StepRecorder(env)
        return self.recorder

    def rollout_start(self, algo) -> None:
        self.recorder.clear()

    def weight(self, algo) -> float:
        h = self.hp
        t = 1.0 - algo._current_progress_remaining
        if h.q_schedule == "constant":
            return min(1.0, h.q_weight)
        if h.q_schedule == "exp":
            return min(1.0, (h.q_weight * t) ** 3)
        return min(1.0, h.q_weight * t)

    def worst_actions(self, algo, victim, x: torch.Tensor) -> torch.Tensor:
        """a⁻ ``[N, A]`` (continuous) or ``[N]`` (discrete): the attacker-reachable action with the
        least Q̲_target at policy inputs `x`."""
        from .. import bounds

        dtype = next(algo.policy.parameters()).dtype
        lo, hi = victim.network_box(x, victim.threat(self.hp.worst_eps, self.hp.sa_eps_units), dtype)
        with torch.no_grad():
            l, u = bounds.policy_output_bounds(algo.policy, lo, hi, method="ibp")
        if self.n_actions is None:
            with torch.no_grad():
                mu = victim.dist(x).mean
            return worst_gaussian_action(self.worst_q_target, x.float(), mu.float(), l.float(), u.float(),
                                         self.hp.worst_steps)
        n, k = len(x), self.n_actions
        with torch.no_grad():
            every = torch.arange(k, device=x.device).repeat(n)
            q_all = self.worst_q_target(x.repeat_interleave(k, 0), every).view(n, k)
            q_all = q_all.masked_fill(~undominated(l, u), float("inf"))
        return q_all.argmin(-1)

    def after_collect(self, algo) -> None:
        h, buf, rec = self.hp, algo.rollout_buffer, self.recorder
        T, E = buf.buffer_size, buf.n_envs
        shape = algo.observation_space.shape
        victim = training_victim(algo)
        x = victim.to_input(buf.observations.reshape(T * E, *shape)).float()
        x_next = victim.to_input(next_observations(algo, rec).reshape(T * E, *shape)).float()
        acts = torch.as_tensor(buf.actions.reshape(T * E, -1), device=algo.device).float()
        if self.n_actions is not None:
            acts = acts.view(-1).long()
        rewards = torch.as_tensor(np.stack(rec.rewards), dtype=torch.float32, device=algo.device).view(T * E)
        done = np.stack(rec.dones) & ~np.stack(rec.truncated)
        not_terminal = torch.as_tensor(~done, dtype=torch.float32, device=algo.device).view(T * E)
        n = T * E
        batch = max(n // max(h.q_minibatches, 1), 1)
        losses = []
        for _ in range(h.q_epochs):
            # a⁻ for the whole rollout once per epoch (the code: per minibatch; Q̲_target moves by
            # q_tau per step, so within an epoch the two differ by at most q_minibatches·q_tau)
            a_minus = self.worst_actions(algo, victim, x_next)
            order = torch.randperm(n, generator=self.gen).to(algo.device)
            for start in range(0, n - batch + 1, batch):
                idx = order[start:start + batch]
                with torch.no_grad():
                    target = rewards[idx] + algo.gamma * not_terminal[idx] * self.worst_q_target(x_next[idx],
                                                                                                 a_minus[idx])
                loss = F.mse_loss(self.worst_q(x[idx], acts[idx]), target)
                self.q_optimizer.zero_grad()
                loss.backward()
                self.q_optimizer.step()
                with torch.no_grad():
                    for p, pt in zip(self.worst_q.parameters(), self.worst_q_target.parameters()):
                        pt.mul_(1 - h.q_tau).add_(h.q_tau * p)
                losses.append(float(loss.detach()))
        with torch.no_grad():
            self.q_taken = self.worst_q_target(x, acts).double().cpu().view(T, E)
        self.record(algo, "q_loss", float(np.mean(losses)) if losses else 0.0)
        self.record(algo, "worst_q_mean", float(self.q_taken.mean()))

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


@method("wocar-ppo", base="ppo", label="WocaR-PPO",
        summary="PPO with a worst-attack critic Q̲ (IBP attacker set) in its advantage, plus SA-PPO's SGLD term",
        parts=wocar_parts, preset="wocar-ppo", cost=2.2, log_prefix="wocar")
@dataclass
class WocarPPOParams(SAPPOParams):
    """PPO + SA-PPO's SGLD term (κ, sa_eps, …) + WocaR's worst-attack critic (ε_w in `sa_eps_units`)."""

    kappa: float = field(default=0.1, metadata={"help": "κ, weight of the SGLD smoothness term (WocaR: robust_ppo_reg)"})
    worst_eps: float = field(default=0.075, metadata={
        "help": "ε_w, radius of the attacker set A_adv (WocaR's paper: the training ε; its code: 0.01)"})
    worst_steps: int = field(default=50, metadata={"help": "signed steps of the worst-action search in the IBP box"})
    q_weight: float = field(default=0.8, metadata={"help": "w: weight of Q̲ in the advantage at the end of its schedule"})
    q_schedule: str = field(default="linear", metadata={"help": "w_t: linear | exp | constant"})
    q_lr: float = field(default=4e-4, metadata={"help": "Adam learning rate of Q̲"})
    q_epochs: int = field(default=10, metadata={"help": "Q̲ epochs per rollout"})
    q_minibatches: int = field(default=32, metadata={"help": "Q̲ minibatches per epoch"})
    q_tau: float = field(default=0.001, metadata={"help": "soft update rate of Q̲'s target network"})
    q_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "hidden sizes of Q̲ (tanh)"})
    normalize_terms: bool = field(default=True, metadata={"help": "normalize Â and Q̲ over the rollout before adding"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        if self.q_schedule not in SCHEDULES:
            raise AcoeError(f"unknown q_schedule '{self.q_schedule}' (use {', '.join(SCHEDULES)})")
        if not self.worst_eps >= 0 or self.q_weight < 0 or self.worst_steps < 0:
            raise AcoeError("worst_eps, q_weight and worst_steps must be non-negative")
        if not 0 < self.q_tau <= 1:
            raise AcoeError(f"q_tau must be in (0, 1], got {self.q_tau}")
        if self.q_epochs < 0 or self.q_minibatches < 1:
            raise AcoeError("q_epochs must be ≥ 0 and q_minibatches ≥ 1")
