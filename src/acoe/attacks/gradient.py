"""Gradient attacks on one objective: `fgsm`, `pgd`, `pgd-action`, `mad`, and the peers' recipes
`mad-sappo`, `critic-sappo`, `pgd-sadqn`.

Each maximizes an objective f(x̃) ``[B]`` over the ε-ball with signed-gradient steps,
optionally with stochastic-gradient Langevin noise. The defaults (version 2) start from a
uniform point of the ball (the KL and action-distance objectives have zero gradient at x̃ = x)
and take `steps` steps of travel·ε/steps with travel 2.5, so every coordinate can reach either
face of the ball from any start, and keep per row the best iterate seen — so more steps never
give a weaker objective value. (Version 1 moved 10 × 0.1ε from a uniform start: a coordinate
starting on the wrong side could not reach the face it was pushed to.) The peers' recipes keep
their own start, step ε/steps and last iterate, so tables set beside their papers can show both.

Objectives (policy input x, perturbed x̃, clean greedy action a*):
  ``ce``     cross-entropy −log softmax(logits(x̃))[a*] (Q-values as logits for DQN)
  ``critic`` −V(x̃), the critic attack of SA-PPO
  ``action`` Σ ((μ(x̃) − μ(x)) / σ(x))² for Gaussian policies; ``ce`` for discrete ones
  ``kl``     KL(π(x) ‖ π(x̃))
  ``mad``    the peers' MAD scale of the KL: Σ ((μ(x̃) − μ(x)) / σ̂)², σ̂ = σ(x) / mean(σ(x)) for
             Gaussian policies (= 2·mean(σ)²·KL with state-independent σ); the KL for discrete ones

They are registered functions (`register_objective` files one in `OBJECTIVES` by name); an
attack's `GradientAttack.objective` builds the one its ``objective`` parameter names, and a
subclass may override that method with an objective of its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..core.errors import AcoeError
from ..policy.ascent import STARTS, _noisy, signed_ascent, start_point  # noqa: F401  (re-exported; home: acoe.policy.ascent)
from ..policy.distributions import kl
from ..policy.threat import NORMS
from .base import Attack, register

#: f(x̃) [B] from (victim, its clean distribution at x, the clean inputs x [B, *obs]).
Objective = Callable[[object, object, torch.Tensor], Callable[[torch.Tensor], torch.Tensor]]
#: The objectives by name, in registration order (`register_objective`).
OBJECTIVES: dict[str, Objective] = {}


def register_objective(name: str) -> Callable[[Objective], Objective]:
    """File an objective builder under `name` (decorator): ``fn(victim, clean, x)`` returns f(x̃)
    ``[B]``, anchored at the clean inputs `x` whose distribution is `clean`; registering a taken
    name replaces it."""

    def put(fn: Objective) -> Objective:
        OBJECTIVES[name] = fn
        return fn

    return put


@register_objective("ce")
def ce_objective(victim, clean, x):
    if clean.is_gaussian:
        raise AcoeError("the 'ce' objective needs discrete actions; use critic, action or kl")
    target = clean.logits.argmax(-1)
    return lambda xa: F.cross_entropy(victim.dist(xa).logits, target, reduction="none")


@register_objective("critic")
def critic_objective(victim, clean, x):
    if not victim.has_value:
        raise AcoeError("the 'critic' objective needs a value head")
    return lambda xa: -victim.value(xa)


@register_objective("action")
def action_objective(victim, clean, x):
    if not clean.is_gaussian:
        return OBJECTIVES["ce"](victim, clean, x)
    sigma = clean.log_std.exp()
    return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma) ** 2).sum(-1)


@register_objective("kl")
def kl_objective(victim, clean, x):
    return lambda xa: kl(clean, victim.dist(xa))


@register_objective("mad")
def mad_objective(victim, clean, x):
    if not clean.is_gaussian:
        return OBJECTIVES["kl"](victim, clean, x)
    sigma = clean.log_std.exp()
    sigma_hat = sigma / sigma.mean(-1, keepdim=True)
    return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma_hat) ** 2).sum(-1)


def check_objective(name: str) -> str:
    """`name` if it is a registered objective, else a one-line AcoeError naming them."""
    if name not in OBJECTIVES:
        raise AcoeError(f"unknown objective '{name}' (use {', '.join(OBJECTIVES)})")
    return name


def objective(victim, name: str, x: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """f(x̃) ``[B]`` for the registered objective `name`, anchored at the clean inputs `x`."""
    fn = OBJECTIVES[check_objective(name)]
    with torch.no_grad():
        clean = victim.dist(x).detach()
    return fn(victim, clean, x)


#: Total path length of the default ascent, in units of ε: from a uniform start a coordinate is
#: at most 2ε from the face its gradient points at, so 2.5ε lets every coordinate reach it.
DEFAULT_TRAVEL = 2.5


@dataclass
class PGDParams:
    steps: int = 10
    travel: float = DEFAULT_TRAVEL  # total path length in units of ε: step size = travel·ε / steps
    objective: str = "auto"  # auto: ce for discrete/Q victims, critic for actor-critic
    start: str = "ball"  # ball | one-step | step-uniform | clean (see start_point)
    noise: float = 0.0  # SGLD noise scale (0: plain PGD)
    keep_best: bool = True  # return the best iterate seen (false: the last one)

    def validate(self) -> None:
        if self.steps < 0:
            raise AcoeError(f"steps must be non-negative, got {self.steps}")
        if not math.isfinite(self.travel) or self.travel <= 0:
            raise AcoeError(f"travel must be positive, got {self.travel}")
        if not math.isfinite(self.noise) or self.noise < 0:
            raise AcoeError(f"noise must be non-negative, got {self.noise}")
        if self.objective != "auto" and self.objective not in OBJECTIVES:
            raise AcoeError(f"unknown objective '{self.objective}' (use auto, {', '.join(OBJECTIVES)})")
        if self.start not in STARTS:
            raise AcoeError(f"unknown start '{self.start}' (use {', '.join(STARTS)})")


class GradientAttack(Attack):
    """Shared machinery: pick the objective, run signed ascent with step travel·ε/steps (per
    dimension where the threat model's radius is)."""

    kind = "gradient"
    supports_recurrent = True

    Params = PGDParams
    default_objective: str = "auto"

    def objective_name(self, victim) -> str:
        name = self.params.objective
        if name == "auto":
            name = self.default_objective
        if name == "auto":
            name = "ce" if victim.kind in ("q", "categorical") else "critic"
        return name

    def check(self, victim) -> None:
        super().check(victim)  # (the peers' recipes name their victim_kinds)
        name = self.objective_name(victim)
        if name == "critic" and not victim.has_value:
            raise AcoeError(
                f"attack '{self.name}' with objective critic needs a value head, which this {victim.kind} victim lacks"
            )
        if name == "ce" and victim.kind == "gaussian":
            raise AcoeError(f"attack '{self.name}' with objective ce needs discrete actions")

    def step_size(self, x: torch.Tensor):
        """α = travel·radius / steps: a float, or a tensor for a per-dimension radius."""
        p = self.params
        return self.threat.radius_like(x) * (p.travel / max(p.steps, 1))

    def objective(self, victim, x: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        """f(x̃) ``[B]`` the attack maximizes, anchored at the clean inputs `x`: the registered
        objective `objective_name` names; a subclass may override it with its own."""
        return objective(victim, self.objective_name(victim), x)

    def run(self, victim, x):
        p = self.params
        f = self.objective(victim, x)
        return signed_ascent(
            f,
            x,
            self.threat,
            p.steps,
            self.step_size(x),
            self.generator,
            start=p.start,
            noise=p.noise,
            keep_best=p.keep_best,
        )


@register
class PGD(GradientAttack):
    name = "pgd"
    norms = NORMS
    label = "PGD"
    standard = 2
    version = 2
    summary = (
        "PGD: cross-entropy of the clean action (discrete/DQN), critic value (actor-critic); "
        "uniform start, 10 steps of 0.25ε, best iterate"
    )


@dataclass
class PGDActionParams(PGDParams):
    objective: str = "action"


@register
class PGDAction(GradientAttack):
    name = "pgd-action"
    norms = NORMS
    label = "PGD-action"
    standard = 3
    version = 2
    Params = PGDActionParams
    summary = "PGD on the action: σ-scaled distance of the mean (continuous), clean action's CE (discrete)"


@dataclass
class FGSMParams(PGDParams):
    steps: int = 1
    travel: float = 1.0
    start: str = "clean"


@register
class FGSM(GradientAttack):
    name = "fgsm"
    norms = NORMS
    label = "FGSM"
    standard = 1
    Params = FGSMParams
    summary = "FGSM: one signed-gradient step of size ε on the pgd objective"


@dataclass
class MADParams(PGDParams):
    objective: str = "mad"
    noise: float = 1.0


@register
class MAD(GradientAttack):
    name = "mad"
    norms = NORMS
    label = "MAD"
    eps_group = "mad"
    standard = 4
    version = 2
    Params = MADParams
    summary = (
        "MAD: maximize the policy divergence KL(π(s) ‖ π(s̃)) by signed ascent with SGLD noise; "
        "uniform start, 10 steps of 0.25ε, best iterate"
    )


# -- the peers' exact recipes (BASELINES.md §0), for tables set beside the papers' ------------
@dataclass
class SAPPOMADParams(PGDParams):
    objective: str = "mad"
    travel: float = 1.0  # step ε / steps
    start: str = "one-step"  # x ± one step, random sign per coordinate
    noise: float = 1.0
    keep_best: bool = False  # the last iterate


@register
class SAPPOMAD(GradientAttack):
    name = "mad-sappo"
    Params = SAPPOMADParams
    victim_kinds = ("gaussian", "categorical")
    summary = "SA-PPO's MAD as coded: start x ± ε/10, 10 SGLD sign steps of ε/10, last iterate"


@dataclass
class SAPPOCriticParams(PGDParams):
    objective: str = "critic"
    travel: float = 1.0
    start: str = "step-uniform"  # x + U(−step, step)
    keep_best: bool = False


@register
class SAPPOCritic(GradientAttack):
    name = "critic-sappo"
    Params = SAPPOCriticParams
    victim_kinds = ("gaussian", "categorical")
    summary = "SA-PPO's critic attack as coded: start x + U(±ε/10), 10 sign steps of ε/10 down V, last iterate"


@dataclass
class SADQNPGDParams(PGDParams):
    objective: str = "ce"
    travel: float = 1.0
    start: str = "ball"  # x + U(−ε, ε)
    keep_best: bool = False


@register
class SADQNPGD(GradientAttack):
    name = "pgd-sadqn"
    Params = SADQNPGDParams
    victim_kinds = ("q", "categorical")
    summary = "SA-DQN's PGD as coded: start x + U(±ε), 10 sign steps of ε/10 on the clean action's CE, last iterate"


@register
class Random(Attack):
    name = "random"
    label = "Random"
    kind = "random"
    eps_group = "mad"
    standard = 0
    supports_recurrent = True
    summary = "uniform noise in the ε-ball"
    norms = NORMS

    def run(self, victim, x):
        return self.threat.sample(x, self.generator)
