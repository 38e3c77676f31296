"""Beliefs over the true state given an observed (possibly attacked) policy input.

Shapes: observed inputs ``x_obs [B, *obs]``; neighbourhoods ``[B, n, *obs]``; weights ``[B, n]``
(float64, finite, non-negative, each row sums to 1). ε is in policy-input units.

* `neighbourhood` — N(s_o): n points uniform in the L∞ ball of radius ε (the paper's
  "continuous state sampling"), or the official code's ``reference`` scheme
  ŝ = s + ε·softmax(u) ⊙ s, u ~ U(−1, 1)^d; optionally the observed point itself first.
* `a2b` — b(s) ∝ exp(KL(π(s) ‖ π(s_o)) / T); the paper's T = 1.
* `a3b` — z(s) = KL(π(s_o) ‖ π(s)) / KL(π(ν(s)) ‖ π(s)), b = softmax(z / T), where ν(s) is a
  surrogate attack on s: `surrogate` runs PGD (50 steps by default) maximizing
  KL(π(ν) ‖ π(s)) from a random point of the ball around s (the gradient vanishes at ν = s).
  The denominator is clamped at `min_denominator`, z is clipped to [0, `max_score`], the
  softmax goes through log-sum-exp. T = 0.01 by default (the official code's softmax(100·z));
  T = 1 is the paper's literal formula and gives nearly uniform weights.
* `uniform` — the ablation: 1/n.

KLs for the weights are computed in float64: freshly initialized policies have KLs near 1e-7,
below float32 resolution. Everything is batched over B·n rows; the only Python loop is PGD's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from .errors import AcoeError
from .threat import ThreatModel
from .victim import ActionDist, kl

SCHEMES = ("uniform", "reference")


@dataclass
class Belief:
    """Weights ``[B, n]`` over a neighbourhood, with the scores behind them and diagnostics."""

    weights: torch.Tensor
    scores: torch.Tensor
    clamped: torch.Tensor | None = None  # [B, n] bool: A3B denominators that hit the clamp

    @property
    def ess(self) -> torch.Tensor:
        """Effective sample size over n, ``[B]`` in (0, 1]: 1 for uniform, 1/n for one-hot."""
        n = self.weights.shape[-1]
        return 1.0 / (self.weights ** 2).sum(-1) / n

    @property
    def entropy(self) -> torch.Tensor:
        """Entropy of each belief ``[B]`` (nats)."""
        w = self.weights
        return -(w * torch.log(w.clamp_min(1e-300))).sum(-1)

    def stats(self) -> dict[str, float]:
        """Means over the batch: ESS/n, entropy, largest weight × n, fraction of clamped denominators."""
        n = self.weights.shape[-1]
        out = {"ess": float(self.ess.mean()), "entropy": float(self.entropy.mean()),
               "max_weight_x_n": float(self.weights.max(-1).values.mean() * n)}
        if self.clamped is not None:
            out["clamped"] = float(self.clamped.double().mean())
        return out


def neighbourhood(x: torch.Tensor, threat: ThreatModel, n: int, scheme: str = "uniform",
                  include_observed: bool = False, generator: torch.Generator | None = None) -> torch.Tensor:
    """N(s_o) for each observed input: ``[B, n, *obs]`` (the observed point first if included)."""
    if n < 1:
        raise AcoeError(f"the neighbourhood needs n ≥ 1 samples, got {n}")
    if scheme not in SCHEMES:
        raise AcoeError(f"unknown neighbourhood scheme '{scheme}' (use {', '.join(SCHEMES)})")
    m = n - 1 if include_observed else n
    if scheme == "uniform":
        pts = threat.sample(x, generator, n=m)
    else:
        u = torch.rand((x.shape[0], m, *x.shape[1:]), generator=generator, dtype=x.dtype).to(x.device) * 2 - 1
        w = torch.softmax(u.flatten(2), -1).view_as(u)
        xs = x.unsqueeze(1)
        pts = xs + threat.eps * w * xs
        lo, hi = threat.box(x)
        pts = torch.minimum(torch.maximum(pts, lo.unsqueeze(1)), hi.unsqueeze(1))
    if include_observed:
        pts = torch.cat([x.unsqueeze(1), pts], 1)
    return pts


def _dists(victim, points: torch.Tensor) -> ActionDist:
    """Action distributions (float64) of ``[B, n, *obs]`` points, flattened to ``[B·n, ...]``."""
    with torch.no_grad():
        return victim.dist(points.flatten(0, 1)).to(torch.float64)


def _repeat(d: ActionDist, n: int) -> ActionDist:
    rep = lambda t: None if t is None else t.repeat_interleave(n, 0)  # noqa: E731
    return ActionDist(rep(d.mean), rep(d.log_std), rep(d.logits))


def _softmax(scores: torch.Tensor, temperature: float) -> torch.Tensor:
    if not temperature > 0:
        raise AcoeError(f"belief temperature must be positive, got {temperature}")
    return torch.softmax(scores / temperature, -1)


def a2b(victim, x_obs: torch.Tensor, points: torch.Tensor, temperature: float = 1.0,
        max_score: float = 1e6) -> Belief:
    """A2B: b(s) ∝ exp(KL(π(s) ‖ π(s_o)) / T) over the neighbourhood `points` ``[B, n, *obs]``."""
    B, n = points.shape[:2]
    obs = _repeat(_dists(victim, x_obs.unsqueeze(1)), n)
    z = kl(_dists(victim, points), obs).view(B, n)
    z = torch.nan_to_num(z, nan=0.0, posinf=max_score).clamp(0.0, max_score)
    return Belief(_softmax(z, temperature), z)


def surrogate(victim, points: torch.Tensor, threat: ThreatModel, steps: int = 50, step: float = 0.05,
              generator: torch.Generator | None = None) -> torch.Tensor:
    """ν(s): PGD maximizing KL(π(ν) ‖ π(s)) in the ball around each point ``[B, n, *obs]`` → same shape."""
    from .attacks.gradient import signed_ascent

    flat = points.flatten(0, 1)
    with torch.no_grad():
        clean = victim.dist(flat).detach()
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    if getattr(victim, "stateful", False):  # rows matched to LSTM states by position: whole batch
        nu = signed_ascent(lambda v: kl(victim.dist(v), clean), flat, threat, steps, step * threat.eps, g)
    else:  # rows that reach a fixed point of the PGD step drop out
        nu = signed_ascent(lambda v, rows: kl(victim.dist(v), clean.rows(rows)), flat, threat, steps,
                           step * threat.eps, g, rowwise=True)
    return nu.view_as(points)


def a3b_scores(victim, x_obs: torch.Tensor, points: torch.Tensor, nu: torch.Tensor,
               temperature: float = 0.01, min_denominator: float = 1e-8, max_score: float = 1e6) -> Belief:
    """A3B weights from given surrogate attacks `nu` ``[B, n, *obs]`` on the neighbourhood `points`."""
    B, n = points.shape[:2]
    at_s = _dists(victim, points)
    num = kl(_repeat(_dists(victim, x_obs.unsqueeze(1)), n), at_s).view(B, n)
    den = kl(_dists(victim, nu), at_s).view(B, n)
    clamped = ~(den > min_denominator)
    z = num / torch.where(clamped, torch.full_like(den, min_denominator), den)
    z = torch.nan_to_num(z, nan=0.0, posinf=max_score).clamp(0.0, max_score)
    return Belief(_softmax(z, temperature), z, clamped)


def a3b(victim, x_obs: torch.Tensor, points: torch.Tensor, threat: ThreatModel, steps: int = 50,
        step: float = 0.05, temperature: float = 0.01, generator: torch.Generator | None = None,
        min_denominator: float = 1e-8, max_score: float = 1e6) -> Belief:
    """A3B belief over `points` ``[B, n, *obs]``: surrogate PGD (`steps`, step `step`·ε) then scores."""
    nu = surrogate(victim, points, threat, steps, step, generator)
    return a3b_scores(victim, x_obs, points, nu, temperature, min_denominator, max_score)


def uniform(points: torch.Tensor) -> Belief:
    """The ablation: equal weights ``[B, n]``."""
    B, n = points.shape[:2]
    w = torch.full((B, n), 1.0 / n, dtype=torch.float64, device=points.device)
    return Belief(w, torch.zeros_like(w))


def belief(method: str, victim, x_obs: torch.Tensor, points: torch.Tensor, threat: ThreatModel,
           temperature: float, pgd_steps: int = 50, pgd_step: float = 0.05,
           generator: torch.Generator | None = None) -> Belief:
    """`method` (a2b, a3b or uniform) over given `points` ``[B, n, *obs]``."""
    if method == "a2b":
        return a2b(victim, x_obs, points, temperature)
    if method == "a3b":
        return a3b(victim, x_obs, points, threat, pgd_steps, pgd_step, temperature, generator)
    return uniform(points)


def history(method: str, step_view: Callable, x_obs: torch.Tensor, points: torch.Tensor, threat: ThreatModel,
            prev_index: torch.Tensor, has_prev: torch.Tensor, topk: int, temperature: float,
            pgd_steps: int = 50, pgd_step: float = 0.05, generator: torch.Generator | None = None) -> Belief:
    """Two-step (state-history) beliefs over each row's neighbourhood ``points`` ``[N, n, d]``.

    `step_view(rows, pair)` returns the policy view (a `recurrent.BoundPolicy`) of those rows:
    single-step at the actual history (pair False), or over pairs (s_0, s_1) read from the state
    before the previous observation (pair True). Step 1: single-step beliefs b(s_1) for every row.
    Step 2, for rows with a previous observation in the same episode (`has_prev` ``[N]`` bool, row
    `prev_index`): pairs (s_1, s_0) ∈ N(s_o,1) × the previous row's k most believed neighbours,
    b(s_1, s_0) ∝ exp(score(s_1, s_0)/T) over all k·n pairs (A2B: KL(π(s_1,s_0) ‖ π(s_o,1,s_o,0));
    A3B: the ratio z with a joint surrogate attack ν on both steps), and b(s_1) = Σ_{s_0} b(s_1, s_0).
    Rows without a previous observation keep the single-step belief.
    """
    N, n, d = points.shape
    all_rows = torch.arange(N, device=points.device)
    first = belief(method, step_view(all_rows, False), x_obs, points, threat, temperature, pgd_steps, pgd_step,
                   generator)
    rows = torch.nonzero(has_prev, as_tuple=False).squeeze(-1)
    if method == "uniform" or len(rows) == 0:
        return first
    k = min(topk, n)
    prev = prev_index[rows]
    top = first.weights[prev].topk(k, -1).indices                                   # [R, k]
    s0 = points[prev].gather(1, top.unsqueeze(-1).expand(-1, -1, d))               # [R, k, d]
    s1 = points[rows]                                                               # [R, n, d]
    R = len(rows)
    pair_pts = torch.cat([s0.unsqueeze(2).expand(R, k, n, d), s1.unsqueeze(1).expand(R, k, n, d)], -1)
    pair_obs = torch.cat([x_obs[prev], x_obs[rows]], -1)                            # [R, 2d]
    view = step_view(rows, True)
    pair_threat = ThreatModel(threat.eps, low=view.low, high=view.high)
    second = belief(method, view, pair_obs, pair_pts.reshape(R, k * n, 2 * d), pair_threat, temperature,
                    pgd_steps, pgd_step, generator)
    weights, scores = first.weights.clone(), first.scores.clone()
    weights[rows] = second.weights.view(R, k, n).sum(1)
    scores[rows] = second.scores.view(R, k, n).max(1).values
    clamped = None
    if first.clamped is not None:
        clamped = first.clamped.clone()
        clamped[rows] = second.clamped.view(R, k, n).any(1)
    return Belief(weights, scores, clamped)
