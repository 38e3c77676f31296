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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from ..errors import AcoeError
from ..victim import kl
from .base import Attack, register

OBJECTIVES = ("ce", "critic", "action", "kl", "mad")


def objective(victim, name: str, x: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
    """f(x̃) ``[B]`` for the named objective, anchored at the clean inputs `x`."""
    with torch.no_grad():
        clean = victim.dist(x).detach()
    if name == "action" and not clean.is_gaussian:
        name = "ce"
    if name == "mad" and not clean.is_gaussian:
        name = "kl"
    if name == "ce":
        if clean.is_gaussian:
            raise AcoeError("the 'ce' objective needs discrete actions; use critic, action or kl")
        target = clean.logits.argmax(-1)
        return lambda xa: F.cross_entropy(victim.dist(xa).logits, target, reduction="none")
    if name == "critic":
        if not victim.has_value:
            raise AcoeError("the 'critic' objective needs a value head")
        return lambda xa: -victim.value(xa)
    if name == "action":
        sigma = clean.log_std.exp()
        return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma) ** 2).sum(-1)
    if name == "kl":
        return lambda xa: kl(clean, victim.dist(xa))
    if name == "mad":
        sigma = clean.log_std.exp()
        sigma_hat = sigma / sigma.mean(-1, keepdim=True)
        return lambda xa: (((victim.dist(xa).mean - clean.mean) / sigma_hat) ** 2).sum(-1)
    raise AcoeError(f"unknown objective '{name}' (use {', '.join(OBJECTIVES)})")


STARTS = ("ball", "one-step", "step-uniform", "clean")


def start_point(threat, x: torch.Tensor, start: str, step_size, generator: torch.Generator) -> torch.Tensor:
    """The first iterate ``[B, *obs]`` (before projection) of an ascent from `x`.

    ``ball``: uniform in the feasible set; ``one-step``: x ± one step per coordinate, the sign
    drawn at random (SA-PPO's MAD); ``step-uniform``: x + U(−step, step) (SA-PPO's critic
    attack); ``clean``: x itself. `step_size` is a float or a tensor broadcastable to `x`.
    """
    if start == "ball":
        return threat.sample(x, generator)
    if start == "clean":
        return x.clone()
    u = torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device)
    alpha = torch.as_tensor(step_size, dtype=x.dtype, device=x.device)
    if start == "one-step":
        return x + torch.where(u < 0.5, -alpha, alpha)
    if start == "step-uniform":
        return x + (2 * u - 1) * alpha
    raise AcoeError(f"unknown start '{start}' (use {', '.join(STARTS)})")


def signed_ascent(f, x: torch.Tensor, threat, steps: int, step_size, generator: torch.Generator,
                  random_start: bool = True, noise: float = 0.0, rowwise: bool = False,
                  start: str | None = None, keep_best: bool = True) -> torch.Tensor:
    """Maximize f over the feasible set around `x` ``[B, *obs]``.

    Step i: x̃ ← Π(x̃ + α·sign(∇f + noise·√(2α)/(i+2)·ξ)), ξ ~ N(0, I) — stochastic-gradient
    Langevin noise with a decaying scale when noise > 0 (the peers' MAD uses noise = 1). The
    step α (policy-input units) is a float or a per-coordinate tensor broadcastable to `x`
    (a per-dimension ball). `start` names the first iterate (see `start_point`; default
    ``ball``, or ``clean`` when `random_start` is false). With `keep_best` (default) the result
    is, per row, the best iterate seen — so more steps never give a weaker objective value;
    without it, the last iterate (the peers' recipes).

    With `rowwise`, f is called as f(x̃_rows, rows) on the rows `rows` (a LongTensor) only, and
    without noise a row whose step left it where it was (a fixed point of the update: every
    coordinate at a face of the box it is pushed against, or with zero gradient) is dropped,
    since every later step would repeat it — the same result for fewer evaluations, as long as a
    row's value does not depend on the batch it is in (exact on CPU; GPU kernels chosen by batch
    size may change the last bits).
    """
    start = start or ("ball" if random_start else "clean")
    alpha = torch.as_tensor(step_size, dtype=x.dtype, device=x.device)
    per_row = alpha.dim() == x.dim() and alpha.dim() > 0 and alpha.shape[0] == len(x) and len(x) > 1
    lo, hi = threat.box(x)
    xa = torch.minimum(torch.maximum(start_point(threat, x, start, alpha, generator), lo), hi)
    best, best_val = xa.clone(), torch.full(x.shape[:1], -math.inf, dtype=torch.float64, device=x.device)
    objective = f if rowwise else (lambda v, rows: f(v))  # without rowwise every row stays in
    drop = rowwise and noise == 0
    active = torch.arange(len(x), device=x.device)
    with torch.enable_grad():  # an attack called inside no_grad still needs its gradients
        for i in range(steps + 1):
            xs = xa[active].requires_grad_(True)
            if i == steps and not keep_best:
                best[active] = xs.detach()
                break
            val = objective(xs, active)
            if keep_best:
                v = val.detach().double()
                better = v > best_val[active]
                best[active[better]] = xs.detach()[better]
                best_val[active] = torch.where(better, v, best_val[active])
            if i == steps:
                break
            (grad,) = torch.autograd.grad(val.sum(), xs)
            a = alpha[active] if per_row else alpha
            new = torch.minimum(torch.maximum(xs.detach() + a * _noisy(grad, noise, a, i, generator),
                                              lo[active]), hi[active])
            xa[active] = new
            if drop:
                moved = (new != xs.detach()).flatten(1).any(1)
                if not keep_best:  # a dropped row's last iterate is where it stopped
                    best[active[~moved]] = new[~moved]
                active = active[moved]
                if len(active) == 0:
                    break
    return best


def _noisy(grad: torch.Tensor, noise: float, alpha: torch.Tensor, i: int, generator: torch.Generator) -> torch.Tensor:
    """sign(∇f + Langevin noise of step i); `alpha` the step size (scalar or per coordinate)."""
    if noise > 0:
        xi = torch.randn(grad.shape, generator=generator, dtype=grad.dtype).to(grad.device)
        scale = math.sqrt(2 * float(alpha)) if alpha.dim() == 0 else torch.sqrt(2 * alpha)
        grad = grad + noise * scale / (i + 2) * xi
    return grad.sign()


#: Total path length of the default ascent, in units of ε: from a uniform start a coordinate is
#: at most 2ε from the face its gradient points at, so 2.5ε lets every coordinate reach it.
DEFAULT_TRAVEL = 2.5


@dataclass
class PGDParams:
    steps: int = 10
    travel: float = DEFAULT_TRAVEL  # total path length in units of ε: step size = travel·ε / steps
    objective: str = "auto"         # auto: ce for discrete/Q victims, critic for actor-critic
    start: str = "ball"             # ball | one-step | step-uniform | clean (see start_point)
    noise: float = 0.0              # SGLD noise scale (0: plain PGD)
    keep_best: bool = True          # return the best iterate seen (false: the last one)

    def validate(self) -> None:
        if self.steps < 0:
            raise AcoeError(f"steps must be non-negative, got {self.steps}")
        if not math.isfinite(self.travel) or self.travel <= 0:
            raise AcoeError(f"travel must be positive, got {self.travel}")
        if not math.isfinite(self.noise) or self.noise < 0:
            raise AcoeError(f"noise must be non-negative, got {self.noise}")
        if self.objective not in OBJECTIVES + ("auto",):
            raise AcoeError(f"unknown objective '{self.objective}' (use auto, {', '.join(OBJECTIVES)})")
        if self.start not in STARTS:
            raise AcoeError(f"unknown start '{self.start}' (use {', '.join(STARTS)})")


class GradientAttack(Attack):
    """Shared machinery: pick the objective, run signed ascent with step travel·ε/steps (per
    dimension where the threat model's radius is)."""

    supports_recurrent = True

    Params = PGDParams
    default_objective: str = "auto"
    #: which victims the attack is meant for (None: any); peers' recipes name theirs
    victim_kinds: tuple[str, ...] | None = None

    def objective_name(self, victim) -> str:
        name = self.params.objective
        if name == "auto":
            name = self.default_objective
        if name == "auto":
            name = "ce" if victim.kind in ("q", "categorical") else "critic"
        return name

    def check(self, victim) -> None:
        super().check(victim)
        if self.victim_kinds is not None and victim.kind not in self.victim_kinds:
            raise AcoeError(f"attack '{self.name}' is defined for {' or '.join(self.victim_kinds)} victims, "
                            f"not this {victim.kind} one")
        name = self.objective_name(victim)
        if name == "critic" and not victim.has_value:
            raise AcoeError(f"attack '{self.name}' with objective critic needs a value head, "
                            f"which this {victim.kind} victim lacks")
        if name == "ce" and victim.kind == "gaussian":
            raise AcoeError(f"attack '{self.name}' with objective ce needs discrete actions")

    def step_size(self, x: torch.Tensor):
        """α = travel·radius / steps: a float, or a tensor for a per-dimension radius."""
        p = self.params
        return self.threat.radius_like(x) * (p.travel / max(p.steps, 1))

    def run(self, victim, x):
        p = self.params
        f = objective(victim, self.objective_name(victim), x)
        return signed_ascent(f, x, self.threat, p.steps, self.step_size(x), self.generator,
                             start=p.start, noise=p.noise, keep_best=p.keep_best)


@register
class PGD(GradientAttack):
    name = "pgd"
    version = 2
    summary = ("PGD: cross-entropy of the clean action (discrete/DQN), critic value (actor-critic); "
               "uniform start, 10 steps of 0.25ε, best iterate")


@dataclass
class PGDActionParams(PGDParams):
    objective: str = "action"


@register
class PGDAction(GradientAttack):
    name = "pgd-action"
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
    Params = FGSMParams
    summary = "FGSM: one signed-gradient step of size ε on the pgd objective"


@dataclass
class MADParams(PGDParams):
    objective: str = "mad"
    noise: float = 1.0


@register
class MAD(GradientAttack):
    name = "mad"
    version = 2
    Params = MADParams
    summary = ("MAD: maximize the policy divergence KL(π(s) ‖ π(s̃)) by signed ascent with SGLD noise; "
               "uniform start, 10 steps of 0.25ε, best iterate")


# -- the peers' exact recipes (BASELINES.md §0), for tables set beside the papers' ------------
@dataclass
class SAPPOMADParams(PGDParams):
    objective: str = "mad"
    travel: float = 1.0         # step ε / steps
    start: str = "one-step"     # x ± one step, random sign per coordinate
    noise: float = 1.0
    keep_best: bool = False     # the last iterate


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
    start: str = "ball"          # x + U(−ε, ε)
    keep_best: bool = False


@register
class SADQNPGD(GradientAttack):
    name = "pgd-sadqn"
    Params = SADQNPGDParams
    victim_kinds = ("q", "categorical")
    summary = "SA-DQN's PGD as coded: start x + U(±ε), 10 sign steps of ε/10 on the clean action's CE, last iterate"


@register
class Random(Attack):
    supports_recurrent = True

    name = "random"
    summary = "uniform noise in the ε-ball"

    def run(self, victim, x):
        return self.threat.sample(x, self.generator)
