"""RADIAL-RL (Oikarinen et al., NeurIPS 2021): losses on certified (IBP) bounds over the ε-ball.

``radial-ppo`` (`RadialSurrogate`): IBP bounds [l, u] of the policy head over B∞(s, ε) give
bounds on log π(a|ŝ) for every ŝ in the ball, and the adversarial surrogate is the worst of the
six PPO-clip terms {r·Â, clip(r)·Â} for r the nominal ratio and the ratios at the upper and the
lower log-likelihood bound. The objective is (1 − w)·clean + w·adversarial surrogate (w 0.5, as
RADIAL-PPO), entropy and value terms unchanged; at ε 0 it is PPO's.

* Gaussian policies (RADIAL-PPO): per dimension the upper log-likelihood uses the distance from
  a to [l, u] (0 inside), the lower one max(|u − a|, |l − a|); σ is state-independent.
* Categorical policies (ours: RADIAL defines no discrete PPO): with logits z ∈ [l, u],
  log π(a) ≥ l_a − log(e^{l_a} + Σ_{y≠a} e^{u_y}) and ≤ u_a − log(e^{u_a} + Σ_{y≠a} e^{l_y}).

``radial-dqn`` (`RadialOverlap`): κ·L_std + (1 − κ)·L_adv on every replay batch, L_std the
natural loss (double-DQN target, min(δ², |δ|), dueling head: the method's DQN settings) and
RADIAL's "approach 2" overlap loss: with Q_diff(s, y) = max(0, Q(s, a) − Q(s, y)) (no gradient)
and IBP bounds of Q over the ball,
L_adv = mean_s Σ_y Q_diff(s, y)·max(0, Q_u(s, y) − Q_l(s, a) + Q_diff(s, y)/2) (+ 1e-4, as the
code). For a dueling network V is added to both bounds unbounded (it cancels in the overlap, as
in the code) and A − mean(A) is bounded with the mean folded into the advantage layer.

ε (policy-input units by default) follows `acoe.algorithms.schedules.ramp` over fractions of the run
(RADIAL-PPO: iterations 500 → 1,500 of 2,000, i.e. start 0.25, length 0.5, "smooth" on Hopper;
RADIAL-DQN: frames 50k → 4M of 4.5M, smoothed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gymnasium as gym
import torch

from .. import bounds
from ..core.errors import AcoeError
from .base import Part
from .cacoe.blocks import training_victim
from .dqn import NaturalDQNParams
from .ppo import PPOParams
from .registry import method
from .schedules import check_ramp, ramp


# -- log-likelihood bounds ----------------------------------------------------------------------
def gaussian_logp_bounds(
    actions: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, log_std: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(lower, upper) ``[N]`` of log N(a; μ, diag σ²) over μ ∈ [lo, hi] ``[N, D]`` for actions
    ``[N, D]``, log σ ``[D]`` (state-independent)."""
    sigma = log_std.exp()
    const = -(log_std.sum() + 0.5 * actions.shape[-1] * math.log(2 * math.pi))
    near = torch.clamp(lo - actions, min=0) + torch.clamp(actions - hi, min=0)
    far = torch.maximum((hi - actions).abs(), (lo - actions).abs())
    upper = const - 0.5 * ((near / sigma) ** 2).sum(-1)
    lower = const - 0.5 * ((far / sigma) ** 2).sum(-1)
    return lower, upper


def categorical_logp_bounds(
    actions: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(lower, upper) ``[N]`` of log softmax(z)_a over logits z ∈ [lo, hi] ``[N, A]``, actions ``[N]``."""
    a = actions.long().view(-1, 1)
    own = torch.zeros_like(lo, dtype=torch.bool).scatter_(1, a, True)
    lower = lo.gather(1, a).squeeze(1) - torch.logsumexp(torch.where(own, lo, hi), dim=1)
    upper = hi.gather(1, a).squeeze(1) - torch.logsumexp(torch.where(own, hi, lo), dim=1)
    return lower, upper


def worst_clipped_surrogate(
    log_prob: torch.Tensor,
    upper_lp: torch.Tensor,
    lower_lp: torch.Tensor,
    old_log_prob: torch.Tensor,
    adv: torch.Tensor,
    bound_adv: torch.Tensor,
    clip: float,
) -> torch.Tensor:
    """RADIAL-PPO's adversarial surrogate ``[N]``: the least of the six PPO-clip terms r·A and
    clip(r, 1 ± clip)·A, r = exp(log π − log π_old) for the nominal log-likelihood (with advantages
    `adv`) and for its upper and lower bounds over the ball (with `bound_adv`: the same advantages as
    the paper's formula; the released code's are the unnormalized ones). All inputs ``[N]``."""
    terms = []
    for lp, a in ((log_prob, adv), (upper_lp, bound_adv), (lower_lp, bound_adv)):
        ratio = torch.exp(lp - old_log_prob)
        terms += [ratio * a, torch.clamp(ratio, 1 - clip, 1 + clip) * a]
    return torch.stack(terms).min(0).values


def bounded_td_loss(
    q: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor, actions: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """RADIAL's "approach 1" ``[N]`` (the worse-bound form WocaR-DQN trains with): Σ_y min(d², d),
    d_y = max(|u_y − t_y|, |l_y − t_y|) for Q bounds [lower, upper] ``[N, A]`` over the ball, t_y the
    TD target ``[N, 1]`` (no gradient) for the taken action ``[N]`` and Q(s, y) ``[N, A]`` (with its
    gradient, as the code) for the others. At ε 0 (bounds = Q) it is min(δ², |δ|) of the taken action.
    Every term is at least the bound's half-width, so it pays for every action's spread over the ball."""
    own = torch.zeros_like(q, dtype=torch.bool).scatter_(1, actions.long().view(-1, 1), True)
    t = torch.where(own, target.detach().expand_as(q), q)
    d = torch.maximum((upper - t).abs(), (lower - t).abs())
    return torch.minimum(d**2, d).sum(1)


def _policy_input(victim, observations: torch.Tensor) -> torch.Tensor:
    return victim.to_input(observations) if observations.dtype == torch.uint8 else observations


class _Scheduled(Part):
    """ε on `acoe.algorithms.schedules.ramp` over the run's steps (settings `radial_*`)."""

    prefix = "radial"

    def progress(self, algo) -> float:
        return algo.num_timesteps / max(algo._total_timesteps, 1)

    def eps(self, algo) -> float:
        """ε from `radial_eps_start` (0 unless set: a curriculum's previous phase) to `radial_eps`."""
        h = self.hp
        start = float(getattr(h, "radial_eps_start", 0.0))
        return start + (h.radial_eps - start) * ramp(
            self.progress(algo), h.radial_start, h.radial_length, h.radial_schedule
        )


# -- RADIAL-PPO ---------------------------------------------------------------------------------
class RadialSurrogate(_Scheduled):
    """(1 − w)·clean + w·worst-case clipped surrogate on every PPO minibatch."""

    seed_offset = 4_118_231

    def progress(self, algo) -> float:  # the steps behind this update's rollout
        rollout = algo.n_steps * algo.n_envs
        return max(algo.num_timesteps - rollout, 0) / max(algo._total_timesteps, 1)

    def base_weight(self, algo) -> float:
        return 1.0 - self.hp.radial_weight if self.eps(algo) > 0 else 1.0

    def loss(self, algo, batch, out) -> dict:
        eps = self.eps(algo)
        self.record(algo, "eps", eps)
        if eps <= 0:  # PPO's objective (the same columns on every update: stats.csv's are fixed)
            self.record(algo, "logp_gap", 0.0)
            return {"adv_surrogate": (0.0, out["policy_loss"].detach())}
        victim = self.update_victim(algo)
        x = _policy_input(victim, batch.observations)
        dtype = next(algo.policy.parameters()).dtype
        lo, hi = victim.network_box(x, victim.threat(eps, self.hp.radial_eps_units), dtype)

        l, u = bounds.policy_output_bounds(algo.policy, lo, hi, method="ibp")
        actions = out["actions"]
        if isinstance(algo.action_space, gym.spaces.Box):
            low_lp, up_lp = gaussian_logp_bounds(actions, l, u, algo.policy.log_std)
        else:
            low_lp, up_lp = categorical_logp_bounds(actions, l, u)
        adv = out["advantages"]
        bound_adv = adv if self.hp.radial_bound_advantages == "normalized" else batch.advantages
        worst = worst_clipped_surrogate(
            out["log_prob"], up_lp, low_lp, batch.old_log_prob, adv, bound_adv, out["clip_range"]
        )
        self.record(algo, "logp_gap", float((up_lp - low_lp).detach().mean()))
        return {"adv_surrogate": (self.hp.radial_weight, -worst.mean())}


@method(
    "radial-ppo",
    base="ppo",
    label="RADIAL-PPO",
    summary="PPO + worst-case clipped surrogate on IBP log-likelihood bounds (RADIAL)",
    parts=lambda hp: (RadialSurrogate,),
    preset="radial-ppo",
    cost=1.4,
    log_prefix="radial",
)
@dataclass
class RadialPPOParams(PPOParams):
    """PPO settings plus RADIAL-PPO's (ε in `radial_eps_units`, policy-input by default)."""

    radial_eps: float = field(default=0.075, metadata={"help": "radius ε of the ball at the end of the ramp"})
    radial_eps_units: str = field(default="policy", metadata={"help": "units of radial_eps: policy | raw"})
    radial_start: float = field(default=0.25, metadata={"help": "fraction of the run at which ε starts ramping"})
    radial_length: float = field(default=0.5, metadata={"help": "fraction of the run over which ε ramps to radial_eps"})
    radial_schedule: str = field(default="smoothed", metadata={"help": "ε ramp: smoothed | expo | linear"})
    radial_weight: float = field(default=0.5, metadata={"help": "w: share of the adversarial surrogate (1 − w clean)"})
    radial_bound_advantages: str = field(
        default="normalized",
        metadata={
            "help": "advantages of the four bound terms: normalized (the paper's formula, as the nominal terms) "
            "| raw (the released code: unnormalized)"
        },
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        check_ramp(self, "radial")
        if not 0 <= self.radial_weight <= 1:
            raise AcoeError(f"radial_weight must be in [0, 1], got {self.radial_weight}")
        if self.radial_bound_advantages not in ("normalized", "raw"):
            raise AcoeError(f"radial_bound_advantages must be normalized or raw, got {self.radial_bound_advantages!r}")


# -- RADIAL-DQN ---------------------------------------------------------------------------------
def collection_victim(part, algo):
    """`training_victim(algo, decision=False)`, built once per collection: its input bounds and
    raw-unit scale come from the normalization statistics, which move only while the env steps,
    so every gradient step of one `train` call (one `num_timesteps` of one learner) shares one victim."""
    cached = getattr(part, "_victim", None)
    if cached is None or cached[0] is not algo or cached[1] != algo.num_timesteps:
        cached = part._victim = (algo, algo.num_timesteps, training_victim(algo, decision=False))
    return cached[2]


def q_bounds_over(
    algo, victim, x: torch.Tensor, eps: float, units: str, nominal_value: bool = False, head: str = "folded"
):
    """IBP bounds (lower, upper) ``[N, A]`` of the online Q over the ball around policy inputs `x`.
    With `nominal_value`, a dueling network's V is taken at s, unbounded, plus
    bounds of A − mean(A): not bounds of Q, but exact in every difference of two actions' bounds
    (V cancels), as RADIAL-DQN's code; otherwise a dueling head is bounded whole (V and A folded):
    `head` ``folded`` through its equivalent MLP (block-diagonal hidden layers), ``streams`` each
    stream apart into the folded last layer (`bounds.dueling_q_bounds`: the same bounds up to
    float32 rounding, about half the multiply-adds)."""

    q_net = algo.policy.q_net
    dtype = next(q_net.parameters()).dtype
    lo, hi = victim.network_box(x, victim.threat(eps, units), dtype)
    streams = bounds.dueling_streams(q_net)
    if streams is not None and not nominal_value and head == "streams":
        return bounds.dueling_q_bounds(*streams, lo, hi)
    if streams is None or not nominal_value:
        return bounds.q_bounds(q_net, lo, hi, method="ibp")
    trunk, value, advantage = streams
    l_a, u_a = bounds.dueling_advantage_bounds(trunk, advantage, lo, hi)
    with torch.no_grad():
        feats = q_net.extract_features(victim._sb3_obs(x.to(dtype)), q_net.features_extractor)
        v = value(feats)
    return v + l_a, v + u_a


class RadialOverlap(_Scheduled):
    """κ·L_std + (1 − κ)·L_adv on every replay batch (see the module docstring)."""

    seed_offset = 6_204_713

    def base_weight(self, algo) -> float:
        return self.hp.kappa

    def loss(self, algo, data, out) -> dict:
        h = self.hp
        eps = self.eps(algo)
        self.record(algo, "eps", eps)
        q = out["q"]
        if h.kappa >= 1:  # the natural variant alone
            return {}
        if eps <= 0:  # the bounds are Q itself: L_adv is the (constant) 1e-4
            self.record(algo, "overlap_rate", 0.0)
            return {"overlap": (1 - h.kappa, torch.full((), 1e-4, dtype=q.dtype, device=q.device))}
        victim = collection_victim(self, algo)
        x = _policy_input(victim, data.observations)
        lower, upper = q_bounds_over(algo, victim, x, eps, h.radial_eps_units, nominal_value=True)
        a = data.actions.long().view(-1, 1)
        q_diff = torch.clamp(q.gather(1, a) - q, min=0).detach()
        overlap = torch.clamp(upper - lower.gather(1, a) + q_diff / 2, min=0)
        l_adv = (q_diff * overlap).sum(1).mean() + 1e-4
        self.record(algo, "overlap_rate", float(((overlap > 0) & (q_diff > 0)).float().mean().detach()))
        return {"overlap": (1 - h.kappa, l_adv)}


@method(
    "radial-dqn",
    base="dqn",
    label="RADIAL-DQN",
    summary="κ·double-DQN loss + (1 − κ)·IBP overlap loss of the actions' Q bounds (RADIAL)",
    parts=lambda hp: (RadialOverlap,),
    preset="radial-dqn",
    cost=3.3,
    log_prefix="radial",
)
@dataclass
class RadialDQNParams(NaturalDQNParams):
    """DQN settings with RADIAL-DQN's natural variant (dueling, double-DQN, min(δ², |δ|)) and its
    robust loss (ε in `radial_eps_units`, policy-input by default: Atari's 1/255)."""

    kappa: float = field(default=0.8, metadata={"help": "κ: weight of the natural loss (1 − κ: the overlap loss)"})
    radial_eps: float = field(default=1 / 255, metadata={"help": "radius ε of the ball at the end of the ramp"})
    radial_eps_units: str = field(default="policy", metadata={"help": "units of radial_eps: policy | raw"})
    radial_eps_start: float = field(
        default=0.0,
        metadata={"help": "ε at the start of the ramp (0; a curriculum phase starts from the previous phase's ε)"},
    )
    radial_start: float = field(
        default=50_000 / 4_500_000,
        metadata={"help": "fraction of the run at which ε starts ramping (RADIAL: 50k of 4.5M frames)"},
    )
    radial_length: float = field(
        default=3_950_000 / 4_500_000,
        metadata={"help": "fraction of the run over which ε ramps (RADIAL: 50k → 4M of 4.5M frames)"},
    )
    radial_schedule: str = field(default="smoothed", metadata={"help": "ε ramp: smoothed | expo | linear"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        check_ramp(self, "radial")
        if not 0 <= self.radial_eps_start <= self.radial_eps:
            raise AcoeError(f"radial_eps_start must be in [0, radial_eps], got {self.radial_eps_start}")
        if not 0 <= self.kappa <= 1:
            raise AcoeError(f"kappa must be in [0, 1], got {self.kappa}")
