"""SA-PPO (Zhang et al., NeurIPS 2020): PPO + κ·R(θ), R = E_s max_{ŝ∈B(s,ε)} D(π(s), π(ŝ)).

`StateAdversarialKL` is the regularizer as a minibatch loss part on `RobustPPO`. D is SA-PPO's
KL as its code writes it, without the ½: for a Gaussian policy Σ_i ((μ_i(ŝ) − μ_i(s))/σ_i)²
(σ state-independent, detached; μ(s) detached), i.e. 2·KL(π(s) ‖ π(ŝ)), so κ carries over from
SA-PPO's configs unchanged (κ_SA-PPO = κ here; on the true KL it weighs 2κ). For a categorical
policy D is KL(π(s) ‖ π(ŝ)) itself (π(s) detached), as SA-PPO's discrete variant.

Two solvers for the inner maximum (``solver``):

* ``sgld`` — `sa_steps` signed-gradient steps of size ε/K from a one-step random start, with
  SGLD noise of inverse temperature `sa_beta` (1e-5), clipped to the ball and the input bounds;
  the gradient reaches θ only through the final D at ŝ.
* ``convex`` — an upper bound of the maximum from certified bounds [l, u] on μ over the ball
  (`acoe.bounds`): Σ_i max(|l_i − μ_i|, |u_i − μ_i|)² / σ_i², differentiable in θ. With
  ``bound=crown-ibp`` (SA-PPO's choice) the bounds are β·IBP + (1 − β)·CROWN-IBP with β ramped
  from 0 to 1 on the ε schedule; ``bound=ibp`` is pure IBP throughout (SA-PPO's cheaper setting).
  Gaussian policies only.

ε ramps linearly from 0 to `sa_eps` over the first `sa_warmup` fraction of the run's steps,
interpolated per minibatch (SA-PPO: 732 of 976 iterations, so 0.75); a shorter run still
reaches its ε. The same part, with the δ-PPO settings `smoothness_*`, is δ-PPO's optional
smoothness term (`Smoothness`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gymnasium as gym
import torch

from .. import bounds
from ..core.errors import AcoeError
from ..policy.ascent import signed_ascent
from ..policy.distributions import kl
from ..policy.threat import check_units
from .base import Part
from .ppo import PPOParams
from .registry import method

SOLVERS = ("sgld", "convex")
BOUNDS = ("ibp", "crown-ibp")


@dataclass
class SASettings:
    """What `StateAdversarialKL` reads (a view of a method's settings)."""

    coef: float
    eps: float
    units: str
    steps: int
    warmup: float
    solver: str = "sgld"
    beta: float = 1e-5
    bound: str = "ibp"


class StateAdversarialKL(Part):
    """κ·max_{ŝ∈B(s,ε)} D(π(s), π(ŝ)) on every PPO minibatch (see the module docstring)."""

    prefix = "sa"
    seed_offset = 2_750_159

    def settings(self) -> SASettings:
        h = self.hp
        return SASettings(h.kappa, h.sa_eps, h.sa_eps_units, h.sa_steps, h.sa_warmup, h.solver, h.sa_beta, h.bound)

    def setup(self, algo) -> None:
        self.s = self.settings()
        if self.s.solver == "convex" and not isinstance(algo.action_space, gym.spaces.Box):
            raise AcoeError("solver=convex bounds a Gaussian mean: it needs a Box action space (use solver=sgld)")
        self.gen = self.generator(algo)
        self.minibatch = 0

    def after_collect(self, algo) -> None:
        self.minibatch = 0

    def schedule(self, algo) -> float:
        """Fraction of ε reached at this minibatch: linear over `warmup` of the run's steps,
        interpolated across the update's minibatches."""
        if self.s.warmup <= 0:
            return 1.0
        rollout = algo.n_steps * algo.n_envs
        per_update = max(algo.n_epochs * (rollout // algo.batch_size), 1)
        at = algo.num_timesteps - rollout + rollout * min(self.minibatch / per_update, 1.0)
        return min(1.0, max(at, 0.0) / (self.s.warmup * max(algo._total_timesteps, 1)))

    def loss(self, algo, batch, out) -> dict:
        frac = self.schedule(algo)
        self.minibatch += 1
        victim = self.update_victim(algo)
        x = victim.to_input(batch.observations) if batch.observations.dtype == torch.uint8 else batch.observations
        self.record(algo, "eps", self.s.eps * frac)
        if self.s.eps * frac <= 0:
            return {"kl": (self.s.coef, torch.zeros((), device=x.device))}
        threat = victim.threat(self.s.eps * frac, self.s.units)
        if self.s.solver == "convex":
            value = self.convex_bound(algo, victim, x, threat, beta=frac)
        else:
            value = self.sgld(victim, x, threat)
        return {"kl": (self.s.coef, value)}

    # -- D and its two solvers ----------------------------------------------------------------
    @staticmethod
    def divergence(clean, adv) -> torch.Tensor:
        """SA-PPO's D per row ``[B]``: Σ((μ̂ − μ)/σ)² (Gaussian, σ detached) or KL (categorical)."""

        if clean.is_gaussian:
            return (((adv.mean - clean.mean.detach()) / clean.log_std.detach().exp()) ** 2).sum(-1)
        return kl(clean.detach(), adv)

    def sgld(self, victim, x: torch.Tensor, threat) -> torch.Tensor:

        with torch.no_grad():
            clean = victim.dist(x)
        steps = max(self.s.steps, 1)
        alpha = threat.radius_like(x) / steps
        head = victim.mlp_head() if clean.is_gaussian else None
        value_and_grad = None if head is None else gaussian_divergence_grad(head, clean, with_value=False)
        x_hat = signed_ascent(
            lambda v: self.divergence(clean, victim.dist(v)),
            x,
            threat,
            self.s.steps,
            alpha,
            self.gen,
            start="one-step",
            noise=math.sqrt(self.s.beta),
            keep_best=False,
            value_and_grad=value_and_grad,
        )
        # D reads π(s) detached only: the clean forward above (same inputs, same weights) serves
        return self.divergence(clean, victim.dist(x_hat.detach())).mean()

    def convex_bound(self, algo, victim, x: torch.Tensor, threat, beta: float) -> torch.Tensor:

        lo, hi = threat.box(x)
        dtype = next(
            algo.policy.parameters()
        ).dtype  # the box in the network's precision (Hopper observations are float64)
        lo, hi = victim._sb3_obs(lo.to(dtype)), victim._sb3_obs(hi.to(dtype))
        l_ibp, u_ibp = bounds.policy_output_bounds(algo.policy, lo, hi, method="ibp")
        if self.s.bound == "crown-ibp" and beta < 1:
            l_c, u_c = bounds.policy_output_bounds(algo.policy, lo, hi, method="crown-ibp")
            l, u = beta * l_ibp + (1 - beta) * l_c, beta * u_ibp + (1 - beta) * u_c
        else:
            l, u = l_ibp, u_ibp
        d = victim.dist(x)
        mu, sigma = d.mean, d.log_std.detach().exp()
        gap = torch.maximum((l - mu).abs(), (u - mu).abs())
        return ((gap / sigma) ** 2).sum(-1).mean()


def gaussian_divergence_grad(head, clean, with_value: bool = True):
    """x̃ → (D(π(x), π(x̃)) ``[B]``, ∇_x̃ D) of the Gaussian D = Σ((μ(x̃) − μ)/σ)² through the actor's
    `MLPHead`, with no graph: the ops autograd runs on `divergence` (∂(z²)/∂z = 2z, then ÷σ, then
    `MLPHead.autograd_input_grad`, cast to the inputs' dtype), so the gradient is autograd's bit for
    bit. Without `with_value` the value is None (an ascent that keeps its last iterate reads only
    the gradient)."""
    mu, sigma = clean.mean.detach(), clean.log_std.detach().exp()

    def value_and_grad(xa: torch.Tensor):
        mean, kept = head.forward(xa)
        z = (mean - mu) / sigma
        grad = head.autograd_input_grad(kept, (2.0 * z) / sigma)
        value = (z**2).sum(-1) if with_value else None
        return value, grad.view_as(xa).to(xa)  # float64 inputs: the cast autograd's backward makes

    return value_and_grad


class Smoothness(StateAdversarialKL):
    """δ-PPO's optional smoothness term (the official code's SA-PPO-style regularizer), read from
    its `smoothness_*` settings; SGLD solver."""

    prefix = "smooth"
    seed_offset = 3_331_333

    def settings(self) -> SASettings:
        h = self.hp
        return SASettings(
            h.smoothness_coef,
            h.smoothness_eps,
            getattr(h, "belief_eps_units", "policy"),
            h.smoothness_steps,
            h.smoothness_warmup,
        )


def sa_parts(hp) -> tuple:
    return (StateAdversarialKL,)


def sa_cost(hp) -> float:
    """Wall time per step relative to PPO's (scheduling only), from benchmarks/method_cost.py
    (Hopper-v5, one thread): SGLD 1.9; convex 2.3 while ε ramps (its CROWN-IBP pass) and 1.2 after
    (IBP alone), 2.0 over SA-PPO's ramp of 0.75 of the run. (The grid's 1M-step runs, two at a
    time: PPO 1,100–1,450 s, SGLD 2,630–2,710 s, convex 4,944 s.)"""
    return 2.0 if hp.solver == "convex" else 1.9


@method(
    "sa-ppo",
    base="ppo",
    label="SA-PPO",
    summary="PPO + κ·max-KL state-adversarial regularizer (SGLD or convex)",
    parts=sa_parts,
    cost=sa_cost,
    log_prefix="sa",
    preset="sa-ppo",
)
@dataclass
class SAPPOParams(PPOParams):
    """PPO settings plus SA-PPO's (ε in `sa_eps_units`, policy-input by default)."""

    solver: str = field(default="sgld", metadata={"help": "sgld (SGLD inner maximization) | convex (certified bound)"})
    kappa: float = field(
        default=1.0, metadata={"help": "κ, weight of the regularizer (SA-PPO's units: its KL without the ½)"}
    )
    sa_eps: float = field(default=0.075, metadata={"help": "radius ε of the regularizer's ball"})
    sa_eps_units: str = field(default="policy", metadata={"help": "units of sa_eps: policy | raw"})
    sa_steps: int = field(default=10, metadata={"help": "SGLD steps (step ε/K)"})
    sa_beta: float = field(default=1e-5, metadata={"help": "SGLD inverse temperature (noise √(2·step·β))"})
    sa_warmup: float = field(default=0.75, metadata={"help": "fraction of the run over which ε ramps from 0"})
    bound: str = field(
        default="crown-ibp",
        metadata={"help": "convex solver's bounds: crown-ibp (mixed into IBP on the ε schedule, SA-PPO) | ibp"},
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)

        if self.solver not in SOLVERS:
            raise AcoeError(f"unknown solver '{self.solver}' (use {', '.join(SOLVERS)})")
        if self.bound not in BOUNDS:
            raise AcoeError(f"unknown bound '{self.bound}' (use {', '.join(BOUNDS)})")
        if self.kappa < 0 or not self.sa_eps >= 0 or self.sa_steps < 0 or self.sa_beta < 0:
            raise AcoeError("kappa, sa_eps, sa_steps and sa_beta must be non-negative")
        if not 0 <= self.sa_warmup <= 1:
            raise AcoeError(f"sa_warmup must be in [0, 1], got {self.sa_warmup}")
        try:
            check_units(self.sa_eps_units)
        except AcoeError as exc:
            raise AcoeError(f"sa_eps_units: {exc}") from None
