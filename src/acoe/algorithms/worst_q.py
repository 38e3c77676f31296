"""The worst-attack critic Q̲(s, a) (WocaR, Liang et al. 2022), as a part other methods compose.

Q̲ learns the worst-attack Bellman operator, Q̲(s, a) = r + γ·min_{a' ∈ A_adv(s')} Q̲(s', a'), where
A_adv(s') = {π(ŝ) : ŝ ∈ B∞(s', ε_w)} are the actions an ε_w-bounded attacker can make the policy
take, over-approximated by certified bounds (`acoe.bounds`): for a Gaussian policy the IBP box
[l, u] of μ over the ball, in which the minimizing action is found by `worst_steps` signed steps
of size (u − l)/K from μ(s') (`worst_gaussian_action`); for a categorical policy the actions not
dominated under IBP bounds of the logits (`undominated`), of which the one with the least Q̲. As
in the released code, a⁻ is searched on the online Q̲ and the target reads Q̲_target(s', a⁻).
After every rollout Q̲ takes `q_epochs` × `q_minibatches` TD steps (MSE, a target network updated
softly by `q_tau` after each step) on the rollout's transitions.

`WorstAttackCritic` trains Q̲ and offers `worst_actions` at any inputs and radius; it leaves the
advantages alone. WocaR-PPO (`wocar.WorstCaseCritic`) adds Q̲ to its advantage; the official
A3B recipe (`a3b-ppo profile=official`) reads Q̲ in its reward proxy and its A3B denominator.
Its settings are `WorstQParams`, mixed into each method's hyperparameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from .. import bounds
from ..core.errors import AcoeError
from ..policy.mlp_backprop import MLPHead
from .base import Part
from .cacoe.blocks import RewardModel, minibatches, soft_td_step, training_victim, with_target
from .recording import StepRecorder, rollout_tensors


@dataclass
class WorstQParams:
    """The worst-attack critic's settings (ε_w in `worst_q_units()`)."""

    worst_eps: float = field(
        default=0.075,
        metadata={
            "help": "ε_w, radius of the attacker set A_adv (WocaR's paper: the training ε; its code and the MuJoCo presets: 0.01)"
        },
    )
    worst_steps: int = field(default=50, metadata={"help": "signed steps of the worst-action search in the IBP box"})
    q_lr: float = field(default=4e-4, metadata={"help": "Adam learning rate of Q̲"})
    q_epochs: int = field(default=10, metadata={"help": "Q̲ epochs per rollout"})
    q_minibatches: int = field(default=32, metadata={"help": "Q̲ minibatches per epoch"})
    q_tau: float = field(default=0.001, metadata={"help": "soft update rate of Q̲'s target network"})
    q_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "hidden sizes of Q̲ (tanh)"})

    def worst_q_units(self) -> str:
        """The units of `worst_eps` (the method's own ε units)."""
        return "policy"

    def validate_worst_q(self) -> None:
        if not self.worst_eps >= 0 or self.worst_steps < 0:
            raise AcoeError("worst_eps and worst_steps must be non-negative")
        if not 0 < self.q_tau <= 1:
            raise AcoeError(f"q_tau must be in (0, 1], got {self.q_tau}")
        if self.q_epochs < 0 or self.q_minibatches < 1:
            raise AcoeError("q_epochs must be ≥ 0 and q_minibatches ≥ 1")


def worst_gaussian_action(
    q: torch.nn.Module, x: torch.Tensor, mu: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, steps: int
) -> torch.Tensor:
    """argmin_a Q̲(x, a) over the box ``[lo, hi]`` ``[N, A]`` by `steps` signed steps of size
    (hi − lo)/steps from `mu`, clipped to the box (no gradient to Q̲'s parameters). Per row the
    iterate with the least Q̲ is kept, the start included (the code returns the last one), so
    Q̲(x, a⁻) ≤ Q̲(x, μ) always. One forward per iterate: the forward whose gradient takes the
    step also scores the iterate (steps + 1 forwards, `steps` backwards). A `RewardModel` over
    continuous actions with a Linear/Tanh/ReLU stack is run forward and back without a graph
    (`critic_value_and_action_grad`: autograd's numbers bit for bit); any other `q` with autograd."""
    value_and_grad = critic_value_and_action_grad(q, x)
    if value_and_grad is None:
        return _worst_gaussian_action_autograd(q, x, mu, lo, hi, steps)
    a = torch.minimum(torch.maximum(mu.detach(), lo), hi)
    step = (hi - lo) / max(steps, 1)
    best, best_q = a.clone(), torch.full(a.shape[:1], float("inf"), device=a.device)
    for i in range(steps + 1):
        last = i == steps
        value, grad = value_and_grad(a, not last)
        better = value < best_q  # the start always (best_q begins at +inf)
        best = torch.where(better.unsqueeze(-1), a, best)
        best_q = torch.where(better, value, best_q)
        if not last:
            assert grad is not None
            a = torch.minimum(torch.maximum(a - step * grad.sign(), lo), hi)
    return best


def critic_value_and_action_grad(q: torch.nn.Module, x: torch.Tensor):
    """``(a, with_grad) → (Q(x, a) [N], ∂ΣQ/∂a [N, A] or None)`` for a `RewardModel` `q` over
    continuous actions whose net is Linear/Tanh/ReLU layers ending in a Linear(·, 1), through its
    `MLPHead` (forward, then `autograd_input_grad` of ones, of which the action columns), so the
    values and gradients are autograd's bit for bit; None for any other `q`."""

    head = MLPHead.of_stack(q.net) if type(q) is RewardModel and q.n_actions is None else None
    if head is None or head.layers[-1][0].shape[0] != 1:
        return None
    xf = x.flatten(1).float()
    ones = torch.ones(len(x), 1, dtype=xf.dtype, device=xf.device)

    def value_and_grad(a: torch.Tensor, with_grad: bool):
        out, kept = head.forward(torch.cat([xf, a.float().view(len(a), -1)], -1))
        grad = head.autograd_input_grad(kept, ones)[:, xf.shape[1] :] if with_grad else None
        return out.squeeze(-1), grad

    return value_and_grad


def _worst_gaussian_action_autograd(
    q: torch.nn.Module, x: torch.Tensor, mu: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, steps: int
) -> torch.Tensor:
    """`worst_gaussian_action` through autograd (any differentiable `q`)."""
    a = torch.minimum(torch.maximum(mu.detach(), lo), hi)
    step = (hi - lo) / max(steps, 1)
    best, best_q = a.clone(), torch.full(a.shape[:1], float("inf"), device=a.device)
    for i in range(steps + 1):
        last = i == steps
        a = a.detach().requires_grad_(not last)
        with torch.set_grad_enabled(not last):  # a search called inside no_grad still needs its gradient
            value = q(x, a)
            grad = None if last else torch.autograd.grad(value.sum(), a)[0]
        better = value.detach() < best_q  # the start always (best_q begins at +inf)
        best = torch.where(better.unsqueeze(-1), a.detach(), best)
        best_q = torch.where(better, value.detach(), best_q)
        if not last:
            assert grad is not None
            a = torch.minimum(torch.maximum(a - step * grad.sign(), lo), hi)
    return best


def undominated(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Bool ``[N, A]``: actions whose logit upper bound reaches every lower bound (u_i ≥ max_j l_j),
    i.e. that an attacker within the box can make the argmax."""
    return hi >= lo.max(-1, keepdim=True).values


class WorstAttackCritic(Part):
    """Q̲ trained after every rollout (see the module docstring); `worst_actions` for other parts."""

    @staticmethod
    def of(algo) -> WorstAttackCritic:
        """The worst-attack critic part of `algo` (for the parts that read Q̲)."""
        for p in algo.parts:
            if isinstance(p, WorstAttackCritic):
                return p
        raise AcoeError("this method has no worst-attack critic part (WorstAttackCritic) for Q̲ to be read from")

    prefix = "wocar"
    seed_offset = 8_180_623

    def setup(self, algo) -> None:
        h = self.hp
        space = algo.action_space
        if training_victim(algo).pixels:  # vectors and highway's [vehicles, features] arrays (flattened)
            raise AcoeError(
                f"{type(self).__name__}: the worst-attack critic Q̲ reads [s, a] of vector "
                "observations, not pixels (for Atari: wocar-dqn, a3b-dqn, rad-dqn)"
            )
        self.n_actions = int(space.n) if isinstance(space, gym.spaces.Discrete) else None
        self.act_dim = act_dim = self.n_actions or int(np.prod(space.shape))
        self.obs_dim = obs_dim = int(np.prod(algo.observation_space.shape))
        with algo.part_rng(self.seed_offset):  # the policy's RNG stream stays untouched
            self.worst_q, self.worst_q_target = with_target(obs_dim, act_dim, self.n_actions, h.q_layers, algo.device)
        self.q_optimizer = torch.optim.Adam(self.worst_q.parameters(), lr=h.q_lr)
        self.gen = self.generator(algo)
        self.recorder: StepRecorder | None = None

    def modules(self) -> dict:
        return {"worst_q": self.worst_q, "worst_q_target": self.worst_q_target, "q_optimizer": self.q_optimizer}

    def wrap_env(self, env):
        self.recorder = env if isinstance(env, StepRecorder) else StepRecorder(env)
        return self.recorder

    def rollout_start(self, algo) -> None:
        assert self.recorder is not None  # set by wrap_env
        self.recorder.clear()

    def worst_actions(
        self, algo, victim, x: torch.Tensor, threat=None, q: torch.nn.Module | None = None
    ) -> torch.Tensor:
        """a⁻ ``[N, A]`` (continuous) or ``[N]`` (discrete): the action an attacker in `threat`
        (default: the ball of radius ε_w) can make the policy take at policy inputs `x` that
        minimizes `q` (default: Q̲'s online network, as the code's search), read at `x`."""

        if threat is None:
            threat = victim.threat(self.hp.worst_eps, self.hp.worst_q_units())
        q = self.worst_q if q is None else q
        dtype = next(algo.policy.parameters()).dtype
        lo, hi = victim.network_box(x, threat, dtype)
        with torch.no_grad():
            l, u = bounds.policy_output_bounds(algo.policy, lo, hi, method="ibp")
        if self.n_actions is None:
            with torch.no_grad():
                mu = victim.dist(x).mean
            return worst_gaussian_action(q, x.float(), mu.float(), l.float(), u.float(), self.hp.worst_steps)
        n, k = len(x), self.n_actions
        with torch.no_grad():
            every = torch.arange(k, device=x.device).repeat(n)
            q_all = q(x.repeat_interleave(k, 0), every).view(n, k)
            q_all = q_all.masked_fill(~undominated(l, u), float("inf"))
        return q_all.argmin(-1)

    def after_collect(self, algo) -> None:
        h = self.hp
        assert self.recorder is not None  # set by wrap_env
        t = rollout_tensors(algo, self.recorder)
        victim = training_victim(algo)
        losses = []
        for _ in range(h.q_epochs):
            # a⁻ for the whole rollout once per epoch (the code: per minibatch; Q̲_target moves by
            # q_tau per step, so within an epoch the two differ by at most q_minibatches·q_tau)
            a_minus = self.worst_actions(algo, victim, t.x_next)
            for idx in minibatches(t.n, h.q_minibatches, self.gen, algo.device):
                with torch.no_grad():
                    target = t.rewards[idx] + algo.gamma * t.not_terminal[idx] * self.worst_q_target(
                        t.x_next[idx], a_minus[idx]
                    )
                losses.append(
                    soft_td_step(
                        self.worst_q, self.worst_q_target, self.q_optimizer, (t.x[idx], t.acts[idx]), target, h.q_tau
                    )
                )
        with torch.no_grad():
            self.q_taken = self.worst_q_target(t.x, t.acts).double().cpu().view(t.T, t.E)
        self.record(algo, "q_loss", float(np.mean(losses)) if losses else 0.0)
        self.record(algo, "worst_q_mean", float(self.q_taken.mean()))
