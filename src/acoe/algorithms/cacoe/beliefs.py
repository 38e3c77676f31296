"""Beliefs over the true state given an observed (possibly attacked) policy input.

Shapes: observed inputs ``x_obs [B, *obs]``; neighbourhoods ``[B, n, *obs]``; weights ``[B, n]``
(float64, finite, non-negative, each row sums to 1). The ball is the threat model's: radius ε in
policy-input units, or per dimension (`ThreatModel.radius_like`) where ε is in raw units.

* `neighbourhood` — N(s_o): n points uniform in the L∞ ball of radius ε (the paper's
  "continuous state sampling"), or the official code's ``reference`` scheme
  ŝ = s + ε·softmax(u) ⊙ s, u ~ U(−1, 1)^d; optionally the observed point itself first.
* `a2b` — b(s) ∝ exp(KL(π(s) ‖ π(s_o)) / T); the paper's T = 1.
* `a3b` — z(s) = KL(π(s_o) ‖ π(s)) / KL(π(ν(s)) ‖ π(s)), b = softmax(z / T), where ν(s) is a
  surrogate attack on s: `surrogate` runs PGD (50 steps by default) maximizing
  KL(π(ν) ‖ π(s)) from a random point of the ball around s (the gradient vanishes at ν = s).
  The denominator is floored relative to its row, at `min_denominator` × the row's largest
  denominator (an absolute `min_denominator` only where a whole row is zero), so z keeps the
  formula's invariance to scaling every KL by a constant. T = 0.01 by default (the official
  code's softmax(100·z)); T = 1 is the paper's literal formula and gives nearly uniform weights.
* `a3b_worst_action` — A3B with the official code's denominator: one per observed input, the
  largest KL between π at a neighbour and the action an attacker there could force, floored at
  an absolute `min_denominator` (as the code).
* `uniform` — the ablation: 1/n.

Both softmaxes subtract each row's largest score, exact for any finite scores (no clipping).
Non-finite scores are counted in `Belief.nonfinite`: a NaN (or −∞) counts as 0, the lowest score
a KL can have; the +∞ entries of a row share its weight equally (the formula's limit). Weights
are always finite, non-negative and sum to 1.

KLs for the weights are computed in float64: freshly initialized policies have KLs near 1e-7,
below float32 resolution. Everything is batched over B·n rows; the only Python loop is PGD's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ...core.errors import AcoeError
from ...policy.ascent import signed_ascent
from ...policy.distributions import ActionDist, kl
from ...policy.inputs import PolicyInput
from ...policy.threat import ThreatModel

SCHEMES = ("uniform", "reference")


@dataclass
class Belief:
    """Weights ``[B, n]`` over a neighbourhood, with the scores behind them and diagnostics."""

    weights: torch.Tensor
    scores: torch.Tensor
    clamped: torch.Tensor | None = None  # [B, n] bool: A3B denominators that hit the floor
    nonfinite: torch.Tensor | None = None  # [B, n] bool: NaN/inf scores replaced by the fallback

    @property
    def ess(self) -> torch.Tensor:
        """Effective sample size over n, ``[B]`` in (0, 1]: 1 for uniform, 1/n for one-hot."""
        n = self.weights.shape[-1]
        return 1.0 / (self.weights**2).sum(-1) / n

    @property
    def entropy(self) -> torch.Tensor:
        """Entropy of each belief ``[B]`` (nats)."""
        w = self.weights
        return -(w * torch.log(w.clamp_min(1e-300))).sum(-1)

    def stats(self) -> dict[str, float]:
        """Means over the batch: ESS/n, entropy, largest weight × n, fractions of floored A3B
        denominators (`clamped`) and of non-finite scores (`nonfinite`)."""
        n = self.weights.shape[-1]
        out = {
            "ess": float(self.ess.mean()),
            "entropy": float(self.entropy.mean()),
            "max_weight_x_n": float(self.weights.max(-1).values.mean() * n),
        }
        if self.clamped is not None:
            out["clamped"] = float(self.clamped.double().mean())
        if self.nonfinite is not None:
            out["nonfinite"] = float(self.nonfinite.double().mean())
        return out


def neighbourhood(
    x: torch.Tensor,
    threat: ThreatModel,
    n: int,
    scheme: str = "uniform",
    include_observed: bool = False,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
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
        r = threat.radius(x)  # ε, or the per-dimension radius [1, *obs] where ε is in raw units
        pts = xs + (r if isinstance(r, float) else r.unsqueeze(1)) * w * xs
        lo, hi = threat.box(x)
        pts = torch.minimum(torch.maximum(pts, lo.unsqueeze(1)), hi.unsqueeze(1))
    if include_observed:
        pts = torch.cat([x.unsqueeze(1), pts], 1)
    return pts


def _dists(victim, points: torch.Tensor) -> ActionDist:
    """Action distributions (float64) of ``[B, n, *obs]`` points, flattened to ``[B·n, ...]``."""
    with torch.no_grad():
        return victim.dist(points.flatten(0, 1)).to(torch.float64)


def _softmax(scores: torch.Tensor, temperature: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(weights, cleaned scores, nonfinite) for scores ``[B, n]``: softmax(z / T) per row with the
    row's maximum subtracted. NaN and −∞ become 0 (a KL's lowest value; negative round-off too);
    where a row holds +∞, its +∞ entries share the weight equally. `nonfinite` ``[B, n]`` bool."""
    if not temperature > 0:
        raise AcoeError(f"belief temperature must be positive, got {temperature}")
    nonfinite = ~torch.isfinite(scores)
    inf = scores == float("inf")
    z = torch.where(nonfinite, torch.zeros_like(scores), scores).clamp_min(0.0)
    top = z.max(-1, keepdim=True).values
    w = torch.softmax((z - top) / temperature, -1)
    has_inf = inf.any(-1, keepdim=True)
    w = torch.where(has_inf, inf.to(w.dtype) / inf.sum(-1, keepdim=True).clamp_min(1), w)
    return w, torch.where(inf, scores, z), nonfinite


def a2b(victim, x_obs: torch.Tensor, points: torch.Tensor, temperature: float = 1.0) -> Belief:
    """A2B: b(s) ∝ exp(KL(π(s) ‖ π(s_o)) / T) over the neighbourhood `points` ``[B, n, *obs]``."""
    B, n = points.shape[:2]
    obs = _dists(victim, x_obs.unsqueeze(1)).repeat_rows(n)
    w, z, bad = _softmax(kl(_dists(victim, points), obs).view(B, n), temperature)
    return Belief(w, z, nonfinite=bad)


def surrogate(
    victim,
    points: torch.Tensor,
    threat: ThreatModel,
    steps: int = 50,
    step: float = 0.05,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """ν(s): PGD maximizing KL(π(ν) ‖ π(s)) in the ball around each point ``[B, n, *obs]`` → same shape."""
    flat = points.flatten(0, 1)
    with torch.no_grad():
        clean = victim.dist(flat).detach()
    g = generator if generator is not None else torch.Generator().manual_seed(0)
    if getattr(victim, "stateful", False):  # rows matched to LSTM states by position: whole batch
        nu = signed_ascent(lambda v: kl(victim.dist(v), clean), flat, threat, steps, step * threat.radius(flat), g)
    else:  # rows that reach a fixed point of the PGD step drop out
        objective = _RowsKL(victim, clean)
        nu = signed_ascent(
            objective,
            flat,
            threat,
            steps,
            step * threat.radius(flat),
            g,
            rowwise=True,
            value_and_grad=objective.value_and_grad(),
        )
    return nu.view_as(points)


class _RowsKL:
    """The surrogate's row-wise objective: KL(π(ν) ‖ π(s)) ``[R]`` for the rows `rows` of `clean`,
    gathered once per row set (`signed_ascent` passes the same `rows` until rows drop out)."""

    def __init__(self, victim, clean: ActionDist):
        self.victim, self.clean, self.picked = victim, clean, clean
        self.rows: torch.Tensor | None = None

    def pick(self, rows: torch.Tensor) -> ActionDist:
        if rows is not self.rows:
            self.rows, self.picked = rows, self.clean.rows(rows)
        return self.picked

    def __call__(self, v: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        return kl(self.victim.dist(v), self.pick(rows))

    def value_and_grad(self):
        """``(v, rows) → (KL [R], ∇_v KL)`` without a graph for a Gaussian policy whose actor is an
        `MLPHead` (σ state-independent: the gradient reaches v through μ(v) only), with the ops
        autograd runs on `kl` — ∂(½z²)/∂z = ½·(2z), then ÷σ_s, then the head's
        `autograd_input_grad` — so both are autograd's bit for bit; None otherwise."""
        head_of = getattr(self.victim, "mlp_head", None)  # a hand-written victim may have none
        head = head_of() if head_of is not None and self.clean.is_gaussian else None
        if head is None:
            return None
        log_std = self.victim.policy.log_std.detach()

        def value_and_grad(v: torch.Tensor, rows: torch.Tensor):
            q = self.pick(rows)
            assert q.mean is not None and q.log_std is not None  # a Gaussian policy (checked above)
            mean, kept = head.forward(v)
            sigma = q.log_std.exp()
            value = kl(ActionDist(mean=mean, log_std=log_std.expand_as(mean)), q)
            g = torch.full_like(mean, 0.5) * (2.0 * ((mean - q.mean) / sigma)) / sigma
            return value, head.autograd_input_grad(kept, g).view_as(v).to(v)

        return value_and_grad


def denominator_floor(den: torch.Tensor, min_denominator: float = 1e-8) -> torch.Tensor:
    """Per-row floor ``[B, 1]`` of A3B denominators ``[B, n]``: `min_denominator` × the row's
    largest finite denominator, or `min_denominator` itself where that is 0 (an all-zero row)."""
    finite = torch.where(torch.isfinite(den), den, torch.zeros_like(den))
    scale = finite.max(-1, keepdim=True).values
    return torch.where(scale > 0, min_denominator * scale, torch.full_like(scale, min_denominator))


def a3b_scores(
    victim,
    x_obs: torch.Tensor,
    points: torch.Tensor,
    nu: torch.Tensor,
    temperature: float = 0.01,
    min_denominator: float = 1e-8,
) -> Belief:
    """A3B weights from given surrogate attacks `nu` ``[B, n, *obs]`` on the neighbourhood `points`.

    Denominators at or below `denominator_floor` (relative: `min_denominator` × the row's largest)
    are raised to it and marked in `clamped`; the scores are invariant to scaling all KLs."""
    B, n = points.shape[:2]
    at_s = _dists(victim, points)
    num = kl(_dists(victim, x_obs.unsqueeze(1)).repeat_rows(n), at_s).view(B, n)
    den = kl(_dists(victim, nu), at_s).view(B, n)
    floor = denominator_floor(den, min_denominator)
    clamped = ~(den > floor)
    w, z, bad = _softmax(num / torch.where(clamped, floor.expand_as(den), den), temperature)
    return Belief(w, z, clamped, bad)


def a3b(
    victim,
    x_obs: torch.Tensor,
    points: torch.Tensor,
    threat: ThreatModel,
    steps: int = 50,
    step: float = 0.05,
    temperature: float = 0.01,
    generator: torch.Generator | None = None,
    min_denominator: float = 1e-8,
) -> Belief:
    """A3B belief over `points` ``[B, n, *obs]``: surrogate PGD (`steps`, step `step`·ε) then scores."""
    nu = surrogate(victim, points, threat, steps, step, generator)
    return a3b_scores(victim, x_obs, points, nu, temperature, min_denominator)


def a3b_worst_action(
    victim,
    x_obs: torch.Tensor,
    points: torch.Tensor,
    worst_actions: torch.Tensor,
    temperature: float = 0.01,
    min_denominator: float = 1e-8,
) -> Belief:
    """A3B with the official code's denominator, one per observed input: the largest over its
    neighbourhood of KL(N(a⁻_k, σ_k) ‖ π(s_k)), where `worst_actions` ``[B·n, A]`` (row-major over
    `points` ``[B, n, *obs]``) are the actions an attacker around each s_k could force (the
    worst-attack critic's least-Q̲ action in its IBP box) and σ_k the policy's std at s_k. So
    z(s_k) = KL(π(s_o) ‖ π(s_k)) / max_j KL(N(a⁻_j, σ_j) ‖ π(s_j)) and b = softmax(z / T). A
    denominator at or below `min_denominator` is raised to it (marked in `clamped`, its whole row).
    Gaussian policies only."""
    B, n = points.shape[:2]
    at_s = _dists(victim, points)
    if not at_s.is_gaussian:
        raise AcoeError("the worst-action A3B denominator compares a Gaussian policy with an action: Box actions only")
    assert at_s.mean is not None
    num = kl(_dists(victim, x_obs.unsqueeze(1)).repeat_rows(n), at_s).view(B, n)
    forced = ActionDist(mean=worst_actions.to(at_s.mean).view_as(at_s.mean), log_std=at_s.log_std)
    den = kl(forced, at_s).view(B, n).max(-1, keepdim=True).values
    clamped = ~(den > min_denominator)
    w, z, bad = _softmax(num / den.clamp_min(min_denominator), temperature)
    return Belief(w, z, clamped.expand(B, n), bad)


def uniform(points: torch.Tensor) -> Belief:
    """The ablation: equal weights ``[B, n]``."""
    B, n = points.shape[:2]
    w = torch.full((B, n), 1.0 / n, dtype=torch.float64, device=points.device)
    return Belief(w, torch.zeros_like(w))


def belief(
    method: str,
    victim,
    x_obs: torch.Tensor,
    points: torch.Tensor,
    threat: ThreatModel,
    temperature: float,
    pgd_steps: int = 50,
    pgd_step: float = 0.05,
    generator: torch.Generator | None = None,
) -> Belief:
    """`method` (a2b, a3b or uniform) over given `points` ``[B, n, *obs]``."""
    if method == "a2b":
        return a2b(victim, x_obs, points, temperature)
    if method == "a3b":
        return a3b(victim, x_obs, points, threat, pgd_steps, pgd_step, temperature, generator)
    return uniform(points)


def history(
    method: str,
    step_view: Callable,
    x_obs: torch.Tensor,
    points: torch.Tensor,
    threat: ThreatModel,
    prev_index: torch.Tensor,
    has_prev: torch.Tensor,
    topk: int,
    temperature: float,
    pgd_steps: int = 50,
    pgd_step: float = 0.05,
    generator: torch.Generator | None = None,
) -> Belief:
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
    first = belief(
        method, step_view(all_rows, False), x_obs, points, threat, temperature, pgd_steps, pgd_step, generator
    )
    rows = torch.nonzero(has_prev, as_tuple=False).squeeze(-1)
    if method == "uniform" or len(rows) == 0:
        return first
    k = min(topk, n)
    prev = prev_index[rows]
    top = first.weights[prev].topk(k, -1).indices  # [R, k]
    s0 = points[prev].gather(1, top.unsqueeze(-1).expand(-1, -1, d))  # [R, k, d]
    s1 = points[rows]  # [R, n, d]
    R = len(rows)
    pair_pts = torch.cat([s0.unsqueeze(2).expand(R, k, n, d), s1.unsqueeze(1).expand(R, k, n, d)], -1)
    pair_obs = torch.cat([x_obs[prev], x_obs[rows]], -1)  # [R, 2d]
    view = step_view(rows, True)
    scale = None if threat.scale is None else torch.as_tensor(threat.scale).float().expand(d).repeat(2)
    pair_input = PolicyInput((2 * d,), low=view.low, high=view.high, raw_scale=scale)  # the pair view's bounds
    pair_threat = pair_input.threat(threat.eps, threat.units)
    second = belief(
        method,
        view,
        pair_obs,
        pair_pts.reshape(R, k * n, 2 * d),
        pair_threat,
        temperature,
        pgd_steps,
        pgd_step,
        generator,
    )
    weights, scores = first.weights.clone(), first.scores.clone()
    weights[rows] = second.weights.view(R, k, n).sum(1)
    scores[rows] = second.scores.view(R, k, n).max(1).values
    flags = {}
    for name in ("clamped", "nonfinite"):
        if getattr(first, name) is not None:
            flags[name] = getattr(first, name).clone()
            flags[name][rows] = getattr(second, name).view(R, k, n).any(1)
    return Belief(weights, scores, **flags)
