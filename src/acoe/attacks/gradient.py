"""Gradient attacks on one objective: `fgsm`, `pgd`, `pgd-action`, `mad`.

Each maximizes an objective f(x̃) ``[B]`` over the ε-ball with signed-gradient steps from a
random point of the ball (the KL and action-distance objectives have zero gradient at x̃ = x),
optionally with stochastic-gradient Langevin noise, and keeps per row the best iterate seen —
so more steps never give a weaker objective value.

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


def signed_ascent(f, x: torch.Tensor, threat, steps: int, step_size: float, generator: torch.Generator,
                  random_start: bool = True, noise: float = 0.0, rowwise: bool = False) -> torch.Tensor:
    """Maximize f over the feasible set around `x` ``[B, *obs]``; returns the best iterate per row.

    Step i: x̃ ← Π(x̃ + α·sign(∇f + noise·√(2α)/(i+2)·ξ)), ξ ~ N(0, I) — stochastic-gradient
    Langevin noise with a decaying scale when noise > 0 (the peers' MAD uses noise = 1).

    With `rowwise`, f is called as f(x̃_rows, rows) on the rows `rows` (a LongTensor) only, and
    without noise a row whose step left it where it was (a fixed point of the update: every
    coordinate at a face of the box it is pushed against, or with zero gradient) is dropped,
    since every later step would repeat it — the same result for fewer evaluations, as long as a
    row's value does not depend on the batch it is in (exact on CPU; GPU kernels chosen by batch
    size may change the last bits).
    """
    xa = threat.sample(x, generator) if random_start else x.clone()
    best, best_val = xa.clone(), torch.full(x.shape[:1], -math.inf, dtype=torch.float64, device=x.device)
    objective = f if rowwise else (lambda v, rows: f(v))  # without rowwise every row stays in
    drop = rowwise and noise == 0
    lo, hi = threat.box(x)
    active = torch.arange(len(x), device=x.device)
    for i in range(steps + 1):
        xs = xa[active].requires_grad_(True)
        val = objective(xs, active)
        v = val.detach().double()
        better = v > best_val[active]
        best[active[better]] = xs.detach()[better]
        best_val[active] = torch.where(better, v, best_val[active])
        if i == steps:
            break
        (grad,) = torch.autograd.grad(val.sum(), xs)
        new = torch.minimum(torch.maximum(xs.detach() + step_size * _noisy(grad, noise, step_size, i, generator),
                                          lo[active]), hi[active])
        xa[active] = new
        if drop:
            active = active[(new != xs.detach()).flatten(1).any(1)]
            if len(active) == 0:
                break
    return best


def _noisy(grad: torch.Tensor, noise: float, step_size: float, i: int, generator: torch.Generator) -> torch.Tensor:
    """sign(∇f + Langevin noise of step i)."""
    if noise > 0:
        xi = torch.randn(grad.shape, generator=generator, dtype=grad.dtype).to(grad.device)
        grad = grad + noise * math.sqrt(2 * step_size) / (i + 2) * xi
    return grad.sign()


@dataclass
class PGDParams:
    steps: int = 10
    step: float = 0.1           # step size as a fraction of ε
    objective: str = "auto"     # auto: ce for discrete/Q victims, critic for actor-critic
    random_start: bool = True
    noise: float = 0.0          # SGLD noise scale (0: plain PGD)

    def validate(self) -> None:
        if self.steps < 0:
            raise AcoeError(f"steps must be non-negative, got {self.steps}")
        if self.step <= 0:
            raise AcoeError(f"step must be positive, got {self.step}")
        if self.objective not in OBJECTIVES + ("auto",):
            raise AcoeError(f"unknown objective '{self.objective}' (use auto, {', '.join(OBJECTIVES)})")


class GradientAttack(Attack):
    """Shared machinery: pick the objective, run signed ascent."""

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
        super().check(victim)
        name = self.objective_name(victim)
        if name == "critic" and not victim.has_value:
            raise AcoeError(f"attack '{self.name}' with objective critic needs a value head, "
                            f"which this {victim.kind} victim lacks")
        if name == "ce" and victim.kind == "gaussian":
            raise AcoeError(f"attack '{self.name}' with objective ce needs discrete actions")

    def run(self, victim, x):
        p = self.params
        f = objective(victim, self.objective_name(victim), x)
        return signed_ascent(f, x, self.threat, p.steps, p.step * self.threat.eps, self.generator,
                             random_start=p.random_start, noise=p.noise)


@register
class PGD(GradientAttack):
    name = "pgd"
    summary = "PGD: cross-entropy of the clean action (discrete/DQN), critic value (actor-critic)"


@dataclass
class PGDActionParams(PGDParams):
    objective: str = "action"


@register
class PGDAction(GradientAttack):
    name = "pgd-action"
    Params = PGDActionParams
    summary = "PGD on the action: σ-scaled distance of the mean (continuous), clean action's CE (discrete)"


@dataclass
class FGSMParams(PGDParams):
    steps: int = 1
    step: float = 1.0
    random_start: bool = False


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
    Params = MADParams
    summary = "MAD: maximize the policy divergence KL(π(s) ‖ π(s̃)) by signed ascent with SGLD noise"


@register
class Random(Attack):
    supports_recurrent = True

    name = "random"
    summary = "uniform noise in the ε-ball"

    def run(self, victim, x):
        return self.threat.sample(x, self.generator)
