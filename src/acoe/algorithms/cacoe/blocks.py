"""C-ACoE building blocks (`eq:c-acoe`, on observations `eq:delta`): the reward model, δ_R at a
belief, the C-ACoE-to-go, the δ-network.

Notation (policy inputs x ``[N, *obs]``, actions a ``[N]`` or ``[N, A]``, beliefs over a
neighbourhood of n points ``[N, n, *obs]`` with weights ``[N, n]``):

* `RewardModel` r_φ(x, a): an MLP regressed on the transitions collected so far (model-free RL
  never sees R at a neighbour, so the reward at a belief comes from this model).
* `delta_r`: δ_R(s_o, a) = r_φ(s_o, a) − Σ_k b(s_k) r_φ(s_k, a), the immediate term of `eq:delta`
  — the model in both terms, so its bias does not leak into δ_R.
* `delta_to_go`: δ̂_t = Σ_k γ^k δ_R,t+k (the C-ACoE-to-go of `alg:a3b-ppo`, line 5) within each
  episode, bootstrapped from the δ-network at a truncation or at the rollout's end, never across a
  termination.
* `DeltaNet` δ_ψ(x): an MLP fitted to δ̂ by MSE.
* `q_proxy` (the official code's estimator): a critic Q(x, a) (same MLP as r_φ) fitted by
  expected-SARSA TD, `td_targets`; the reward proxy r̂_k = Q(s_k, a) − Q(s', μ(s')) makes
  δ_R(s_o, a) = Q(s_o, a) − Σ_k b_k Q(s_k, a), because Σ_k b_k = 1 cancels the s' term.
  Here Q is the policy's own Q^π; the official code's worst-case Q comes with WocaR.

For pixel inputs every network here takes the policy's (detached) CNN features instead of
the flattened image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.errors import AcoeError
from ...policy.inputs import PolicyInput
from ...policy.threat import check_units
from ...policy.victim import Victim
from . import beliefs as B
from .beliefs import SCHEMES


def mlp(inp: int, out: int, hidden: list[int], activation=nn.Tanh) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), activation()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return nn.Sequential(*layers)


def action_features(actions: torch.Tensor, n_actions: int | None) -> torch.Tensor:
    """Continuous actions as they are ``[N, A]``; discrete ones one-hot ``[N, n_actions]``."""
    if n_actions is None:
        return actions.float().view(len(actions), -1)
    return F.one_hot(actions.long().view(-1), n_actions).float()


class RewardModel(nn.Module):
    """r_φ(x, a) ``[N]``: MLP over [flattened input, action features]."""

    def __init__(self, obs_dim: int, act_dim: int, n_actions: int | None, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        self.n_actions = n_actions
        self.net = mlp(obs_dim + act_dim, 1, list(hidden))

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x.flatten(1).float(), action_features(a, self.n_actions)], -1)).squeeze(-1)


def with_target(
    obs_dim: int, act_dim: int, n_actions: int | None, hidden: list[int], device=None
) -> tuple[RewardModel, RewardModel]:
    """A critic over (x, a) and its target network: the same architecture, the target a frozen copy
    of the critic's initial weights (the two are initialized in turn from the global RNG)."""
    net = RewardModel(obs_dim, act_dim, n_actions, list(hidden)).to(device)
    target = RewardModel(obs_dim, act_dim, n_actions, list(hidden)).to(device)
    target.load_state_dict(net.state_dict())
    target.requires_grad_(False)
    return net, target


class DeltaNet(nn.Module):
    """δ_ψ(x) ``[N]``: the C-ACoE-to-go of a policy input."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)):
        super().__init__()
        self.net = mlp(obs_dim, 1, list(hidden))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.flatten(1).float()).squeeze(-1)


class OnFeatures(nn.Module):
    """Adapter: a network over features ``net(f, *rest)`` applied to inputs, ``net(encode(x), *rest)``
    (pixel policies: the policy's detached CNN features). Holds no parameters of its own."""

    def __init__(self, net, encode):
        super().__init__()
        self.net, self.encode = net, encode

    def forward(self, x, *rest):
        return self.net(self.encode(x), *rest)


def regress(
    model: nn.Module,
    optimizer,
    inputs: tuple[torch.Tensor, ...],
    target: torch.Tensor,
    updates: int,
    batch_size: int,
    generator: torch.Generator,
) -> float:
    """`updates` minibatch MSE steps of ``model(*inputs)`` on `target` (minibatches drawn without
    replacement, reshuffled when exhausted); returns the mean loss of the steps.

    Uses its own `generator` for shuffling, so it never touches the global RNG.
    """
    n = len(target)
    batch_size = min(batch_size, n)
    order, pos, total = torch.randperm(n, generator=generator), 0, 0.0
    for _ in range(updates):
        if pos + batch_size > n:
            order, pos = torch.randperm(n, generator=generator), 0
        idx = order[pos : pos + batch_size]
        pos += batch_size
        loss = F.mse_loss(model(*(t[idx] for t in inputs)), target[idx])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        total += float(loss.detach())
    return total / max(updates, 1)


def minibatches(n: int, count: int, generator: torch.Generator, device=None):
    """One epoch of `count` minibatches of ⌊n / count⌋ shuffled indices over ``range(n)`` (a
    remainder smaller than a minibatch is left out), shuffled with `generator` only."""
    order = torch.randperm(n, generator=generator).to(device)
    batch = max(n // max(count, 1), 1)
    for start in range(0, n - batch + 1, batch):
        yield order[start : start + batch]


def soft_td_step(
    net: nn.Module, target_net: nn.Module, optimizer, inputs: tuple[torch.Tensor, ...], target: torch.Tensor, tau: float
) -> float:
    """One MSE step of ``net(*inputs)`` toward `target` ``[B]``, then the soft update
    θ⁻ ← (1 − τ)·θ⁻ + τ·θ of `target_net`; returns the step's loss."""
    loss = F.mse_loss(net(*inputs), target)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    with torch.no_grad():
        for p, pt in zip(net.parameters(), target_net.parameters()):
            pt.mul_(1 - tau).add_(tau * p)
    return float(loss.detach())


@torch.no_grad()
def expected_q(
    q: nn.Module, x_next: torch.Tensor, next_actions: torch.Tensor | None, next_probs: torch.Tensor | None
) -> torch.Tensor:
    """E_{a'~π(s')} Q(s', a') ``[N]``: Q at π's mean `next_actions` ``[N, A]`` (continuous), or the
    expectation over `next_probs` ``[N, n_actions]`` (discrete; then `next_actions` is ignored)."""
    if next_probs is None:
        return q(x_next, next_actions)
    N, K = next_probs.shape
    every = torch.arange(K, device=x_next.device).repeat(N)
    return (q(x_next.repeat_interleave(K, 0), every).view(N, K) * next_probs).sum(-1)


@torch.no_grad()
def td_targets(
    q: nn.Module,
    rewards: torch.Tensor,
    x_next: torch.Tensor,
    next_actions: torch.Tensor | None,
    next_probs: torch.Tensor | None,
    not_terminal: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """Expected-SARSA targets ``[N]``: r + γ·(1 − terminal)·E_{a'~π(s')} Q(s', a') (`expected_q`)."""
    return rewards.float() + gamma * not_terminal.float() * expected_q(q, x_next, next_actions, next_probs)


@torch.no_grad()
def delta_r(
    reward_model: nn.Module, x_obs: torch.Tensor, actions: torch.Tensor, points: torch.Tensor, weights: torch.Tensor
) -> torch.Tensor:
    """δ_R(s_o, a) = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a), ``[N]`` (float64)."""
    N, n = points.shape[:2]
    r_obs = reward_model(x_obs, actions).double()
    a_rep = actions.repeat_interleave(n, 0)
    r_nb = reward_model(points.flatten(0, 1), a_rep).double().view(N, n)
    return r_obs - (weights * r_nb).sum(-1)


def delta_to_go(delta: torch.Tensor, dones: torch.Tensor, bootstrap: torch.Tensor, gamma: float) -> torch.Tensor:
    """C-ACoE-to-go over a rollout ``[T, E]`` (time × envs).

    δ̂_t = δ_t + γ·(bootstrap_t + (1 − done_t)·δ̂_{t+1}), δ̂_T = 0, where `dones[t]` marks an
    episode ending after step t (terminated or truncated) and `bootstrap[t]` is δ_ψ of the
    next state where the sum must be continued by the network: at a truncation, and at the
    last step when the episode goes on past the rollout; 0 elsewhere (and at terminations).
    """
    out = torch.zeros_like(delta)
    acc = torch.zeros_like(delta[0])
    for t in range(delta.shape[0] - 1, -1, -1):
        acc = delta[t] + gamma * (bootstrap[t] + (1.0 - dones[t]) * acc)
        out[t] = acc
    return out


#: Each belief's own softmax temperature, used wherever the user does not set `temperature`:
#: A2B's is the paper's T = 1; A3B's is the official code's softmax(100·z).
BELIEF_TEMPERATURE = {"a2b": 1.0, "a3b": 0.01}


@dataclass
class BeliefParams:
    """The C-ACoE settings δ-PPO and δ-DQN share (ε in `belief_eps_units`: policy-input by default)."""

    robust_lambda: float = field(default=0.2, metadata={"help": "λ, weight of the C-ACoE term"})
    belief: str = field(default="a3b", metadata={"help": "a2b | a3b | uniform (ablation)"})
    neighbours: int = field(default=10, metadata={"help": "n, neighbourhood samples per input"})
    belief_eps: float = field(default=0.1, metadata={"help": "neighbourhood radius ε (in belief_eps_units)"})
    belief_eps_units: str = field(
        default="policy",
        metadata={
            "help": "units of belief_eps: policy (policy-input) | raw (raw observation units: per-dimension radius "
            "ε / sqrt(σ_i² + 1e-8) from the normalization statistics at each rollout; ε/255 for pixels)"
        },
    )
    neighbourhood: str = field(default="uniform", metadata={"help": "uniform (L∞ ball) | reference (official code)"})
    include_observed: bool = field(default=False, metadata={"help": "include s_o itself in N(s_o)"})
    pgd_steps: int = field(default=50, metadata={"help": "A3B surrogate attack steps"})
    pgd_step: float = field(default=0.05, metadata={"help": "A3B surrogate step size, fraction of ε"})
    temperature: float = field(
        default=0.01,
        metadata={
            "help": "belief softmax temperature T; unset, the belief's own: A2B 1 (paper), "
            "A3B 0.01 (official code; paper's literal: 1)"
        },
    )
    delta_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "δ-network hidden sizes"})
    delta_lr: float = field(default=3e-4, metadata={"help": "δ-network learning rate"})
    reward_layers: list[int] = field(default_factory=lambda: [64, 64], metadata={"help": "r_φ hidden sizes"})
    reward_lr: float = field(default=1e-3, metadata={"help": "r_φ learning rate"})

    def apply_profile(self, explicit: set[str]) -> None:
        """Unless the user set `temperature` (a config file, a CLI option or ``--set``), give the
        belief in use its own T, `BELIEF_TEMPERATURE`: A2B keeps 1 whatever the algorithm's name
        (``belief=a2b`` on ``a3b-*``) or profile (``reference``, whose T 0.01 is A3B's) says."""
        if "temperature" not in explicit and self.belief in BELIEF_TEMPERATURE:
            self.temperature = BELIEF_TEMPERATURE[self.belief]

    def validate_belief(self) -> None:

        if self.belief not in ("a2b", "a3b", "uniform"):
            raise AcoeError(f"unknown belief '{self.belief}' (use a2b, a3b, uniform)")
        if self.neighbourhood not in SCHEMES:
            raise AcoeError(f"unknown neighbourhood '{self.neighbourhood}' (use {', '.join(SCHEMES)})")
        if self.neighbours < 1:
            raise AcoeError(f"neighbours must be at least 1, got {self.neighbours}")
        if not self.belief_eps >= 0:
            raise AcoeError(f"belief_eps must be non-negative, got {self.belief_eps}")

        try:
            check_units(self.belief_eps_units)
        except AcoeError as exc:
            raise AcoeError(f"belief_eps_units: {exc}") from None
        if self.belief_eps_units != "policy" and hasattr(self, "history_topk"):
            raise AcoeError("the LSTM variants take belief_eps in policy-input units (belief_eps_units=policy)")
        if not self.temperature > 0:
            raise AcoeError(f"temperature must be positive, got {self.temperature}")
        if self.robust_lambda < 0:
            raise AcoeError(f"robust_lambda must be non-negative, got {self.robust_lambda}")
        if self.pgd_steps < 0 or not self.pgd_step > 0:
            raise AcoeError("pgd_steps must be non-negative and pgd_step positive")


def belief_over_neighbourhood(victim, x: torch.Tensor, p: BeliefParams, generator: torch.Generator):
    """(points ``[N, n, *obs]``, Belief) for inputs `x` under the settings `p` (radius `belief_eps`
    in `belief_eps_units`, per dimension where raw: see `Victim.threat`)."""
    threat = victim.threat(p.belief_eps, getattr(p, "belief_eps_units", "policy"))
    pts = B.neighbourhood(x, threat, p.neighbours, p.neighbourhood, p.include_observed, generator)
    if p.belief == "a2b":
        return pts, B.a2b(victim, x, pts, p.temperature)
    if p.belief == "a3b":
        return pts, B.a3b(victim, x, pts, threat, p.pgd_steps, p.pgd_step, p.temperature, generator)
    return pts, B.uniform(pts)


def training_victim(model, decision: bool = True):
    """A `Victim` over a model being trained, on `PolicyInput.from_model(model)`: inputs bounded by
    its normalization clip (±clip_obs), [0, 1] for pixels, unbounded otherwise; its raw-unit scale
    from the normalization statistics as they are now (a rollout's raw-unit radius uses the
    statistics at that rollout). `victim.threat(eps, units)` is the threat model of that input."""
    return Victim(model, PolicyInput.from_model(model), decision=decision)
