"""Certified robustness of a trained policy: what interval bounds guarantee over the ε-ball at
every state of its clean evaluation episodes (`acoe certify RUN --eps E`).

States. The episodes `acoe evaluate` plays clean — episode k reset with
`envs.episode_seed(seed, k)`, the agent acting deterministically, unattacked — so a
certification and an evaluation with the same seed and episodes speak of the same states. Each
env step's policy inputs come from `Agent.evaluate`'s ``observe`` hook; they are bounded in
batches of up to `chunk` states (`Certifier`, no loop over states). The threat model is the
agent's, `Agent.threat(eps, units)` (``policy`` or ``raw`` units, clipped to the input bounds);
boxes reach `acoe.bounds` as SB3 network inputs (pixels ×255, as `Victim._sb3_obs` converts).

What is certified at a state x with ball B(x) (`method` ``ibp`` or ``crown-ibp``):

* discrete actions — DQN Q-values, categorical PPO logits, δ-DQN's acting scores Q − λ·δ: the
  greedy action a* at x is *certified* when a lower bound of the margin s(a*) − s(y) over B(x)
  is > 0 for every y ≠ a*. The margin is folded into the last Linear layer (`W[a*] − W[y]`),
  which is at least as tight as lower(s(a*)) − upper(s(y)). The certified fraction of the
  states is RADIAL's ACR (average certified rate). A tie at x (two maximal scores) is never
  certified.
* continuous actions — Gaussian PPO: a box [l, u] ``[A]`` holding the mean action μ(x̂) for every
  x̂ ∈ B(x) (action units, before clipping to the action space). Reported: its width u − l (per
  state the mean over action dims; `width_max` the largest single dim over all states) and an
  upper bound on KL(π(x) ‖ π(x̂)) over the ball. SB3's PPO has a state-independent σ, so that KL
  is Σ_i (μ_i(x) − μ_i(x̂))² / (2σ_i²) ≤ Σ_i max(|l_i − μ_i(x)|, |u_i − μ_i(x)|)² / (2σ_i²), nats —
  the true KL with its ½ (SA-PPO's regulariser is written without the ½: twice this).

δ-DQN (`DeltaDQNPolicy`, acting on argmax Q − λ·δ, δ an MLP on the Q-network's detached
features): certified soundly. IBP takes the box to the features (with ``crown-ibp`` too); over
that feature box the margins of the two heads are bounded apart (each folded into its own last
layer; with ``crown-ibp`` a backward pass over each head) and combined as
lower(Q-margin) − λ·upper(δ-margin) (λ ≥ 0). How tight: for MLP policies the features are the
input itself (SB3's FlattenExtractor), so the feature box is exact. When both heads have hidden
layers (the defaults), the IBP result equals the IBP bound of Q − λ·δ written as one network
(the heads share the features but no hidden unit, so interval arithmetic through them is the two
boxes side by side, and the folded last layer [W_Q, −λ·W_δ] splits into the two sums). A head
that is a single Linear layer loses more: for two linear heads the radius term is
ε·(‖ΔW_Q‖₁ + λ‖ΔW_δ‖₁) instead of the exact ε·‖ΔW_Q − λ·ΔW_δ‖₁. With ``crown-ibp`` the two
backward passes cannot cancel against each other over the feature box, so the result is looser
than one joint backward pass would be (never looser than IBP).

Refused with a one-line AcoeError before any episode: LSTM policies, SAC/TD3/DDPG actors, gSDE,
Q-policies with another acting rule, networks with layers `acoe.bounds` does not support.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
import torch

from ..bounds import (
    METHODS,
    actor_layers,
    bound,
    ibp_layers,
    layers_of,
    margin_spec,
    policy_output_bounds,
    q_layers,
    q_margin_lower,
    split_last_linear,
)
from ..bounds.ibp import preprocess_layers
from ..core.errors import AcoeError, suggest
from ..policy.threat import ThreatModel, check_eps, check_units
from ..policy.victim import ActorQVictim

#: states bounded per batch: vector inputs, pixel inputs
CHUNK = 1024
PIXEL_CHUNK = 128


def check_method(method: Any) -> str:
    """`method` if it is a bound method (``ibp`` | ``crown-ibp``), else a one-line AcoeError."""
    if method not in METHODS:
        raise AcoeError(
            f"unknown bound method {method!r}{suggest(str(method), METHODS)} (choose from: {', '.join(METHODS)})"
        )
    return method


@dataclass
class StateBounds:
    """Per-state results of one batch of B states. Discrete: `actions` a* ``[B]``, `certified`
    ``[B]`` (bool), `margin` ``[B]`` (min over y ≠ a* of the margin's lower bound, score units;
    +inf with one action). Continuous: `width` u − l ``[B, A]`` (action units), `kl` ``[B]``
    (upper bound on KL(π(x) ‖ π(x̂)) over the ball, nats)."""

    actions: torch.Tensor | None = None
    certified: torch.Tensor | None = None
    margin: torch.Tensor | None = None
    width: torch.Tensor | None = None
    kl: torch.Tensor | None = None


def declared_rule(policy: Any) -> str | None:
    """The certification rule `policy`'s class declares (its ``certification_rule``: ``carrl``,
    ``q-lambda-delta``), or None. A rule covers the acting rule (``action_scores``) of the class
    that declared it: a subclass that acts otherwise has none until it declares its own."""
    for klass in type(policy).__mro__:
        if "certification_rule" in vars(klass):
            if getattr(type(policy), "action_scores", None) is not getattr(klass, "action_scores", None):
                return None
            return vars(klass)["certification_rule"]
    return None


class Certifier:
    """Certified bounds for batches of policy inputs of one policy (a `Victim`).

    `kind` is ``discrete`` or ``continuous``; `rule` names what is bounded: ``q`` (Q-values),
    ``q-lambda-delta`` (δ-DQN's Q − λ·δ), ``logits`` (categorical PPO), ``gaussian-mean``, ``carrl``
    (CARRL's argmax of certified lower bounds over its own ε_rob ball, of Q or of the logits).
    Construction checks the policy (one-line AcoeError where it is not supported).
    """

    def __init__(self, victim, method: str = "ibp"):

        self.victim, self.method = victim, check_method(method)
        policy = self.policy = victim.policy
        if getattr(victim, "recurrent", False):
            raise AcoeError(
                "certification does not support recurrent (LSTM) policies: bounds cannot pass through an LSTM state"
            )
        if isinstance(victim, ActorQVictim):
            raise AcoeError(
                f"certification does not support {type(policy).__name__} (SAC/TD3/DDPG actors); "
                "it covers PPO/A2C/TRPO (Gaussian or categorical) and DQN policies"
            )
        declared = declared_rule(policy) if victim.decision else None
        if victim.kind != "gaussian" and declared == "carrl":
            self.rule = "carrl"
            self.rob_eps = float(policy.carrl_eps)
            split_last_linear(q_layers(policy) if victim.kind == "q" else actor_layers(policy))
            self.n_actions = int(victim.action_space.n)
        elif victim.kind == "q":
            if declared == "q-lambda-delta":
                self.rule = "q-lambda-delta"
                self.lam = float(policy.robust_lambda)
                self.feature_layers = preprocess_layers(policy.q_net) + layers_of(policy.q_net.features_extractor)
                split_last_linear(policy.q_net.q_net)  # both heads end in a Linear (else: one line)
                split_last_linear(policy.delta_net)
            elif hasattr(policy, "action_scores") and victim.decision:
                raise AcoeError(
                    f"certification does not know the acting rule of {type(policy).__name__} "
                    "(action_scores other than δ-DQN's Q − λ·δ)"
                )
            else:
                self.rule = "q"
                split_last_linear(q_layers(policy))
            self.n_actions = int(victim.action_space.n)
        elif victim.kind == "categorical":
            self.rule = "logits"
            split_last_linear(actor_layers(policy))
            self.n_actions = int(victim.action_space.n)
        else:
            self.rule = "gaussian-mean"
            actor_layers(policy)  # checks every layer
            if not isinstance(getattr(policy, "log_std", None), torch.Tensor):
                raise AcoeError(
                    f"certification needs a state-independent Gaussian σ (log_std), which {type(policy).__name__} lacks"
                )
        self.kind = "continuous" if self.rule == "gaussian-mean" else "discrete"

    def sb3_box(self, x: torch.Tensor, threat: ThreatModel) -> tuple[torch.Tensor, torch.Tensor]:
        """The threat model's box around policy inputs `x` ``[B, *obs]``, in SB3 network inputs."""
        threat.linf_only("certification")
        lo, hi = threat.box(x)
        return (lo * 255.0, hi * 255.0) if self.victim.pixels else (lo, hi)

    def _scores_bounds(self, lo: torch.Tensor, hi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        layers = q_layers(self.policy) if self.victim.kind == "q" else actor_layers(self.policy)
        return bound(layers, lo, hi, self.method)

    def carrl_margin_lower(self, lo: torch.Tensor, hi: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """CARRL's rule argmax_a L_a(ŝ), L_a(ŝ) its certified lower bound of score a over B(ŝ, ε_rob):
        for every ŝ in the box, L_{a*}(ŝ) ≥ the IBP lower bound of score a* over the box widened
        by ε_rob (IBP is monotone in the box, and CARRL's bound is never looser than IBP), and
        L_y(ŝ) ≤ score_y(ŝ) ≤ the upper bound over the box; their difference bounds the margin."""
        wide = self.victim.threat(self.rob_eps, "policy")
        scale = 255.0 if self.victim.pixels else 1.0
        wlo = wide.box(lo / scale)[0] * scale
        whi = wide.box(hi / scale)[1] * scale
        low_a = ibp_layers(q_layers(self.policy) if self.victim.kind == "q" else actor_layers(self.policy), wlo, whi)[
            0
        ].gather(1, actions.view(-1, 1))
        _, up = self._scores_bounds(lo, hi)
        margin = low_a - up
        return margin.masked_fill(torch.nn.functional.one_hot(actions, self.n_actions).bool(), 0.0)

    def margin_lower(self, lo: torch.Tensor, hi: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Lower bounds ``[B, n_actions]`` of s(a*) − s(y) over the SB3-input box, 0 at y = a*."""
        if self.rule == "carrl":
            return self.carrl_margin_lower(lo, hi, actions)
        if self.rule == "q":
            return q_margin_lower(self.policy, lo, hi, actions, self.method)
        spec = margin_spec(actions, self.n_actions, lo.dtype)
        if self.rule == "logits":
            return bound(actor_layers(self.policy), lo, hi, self.method, spec)[0]
        fl, fu = ibp_layers(self.feature_layers, lo, hi)
        q_low, _ = bound(self.policy.q_net.q_net, fl, fu, self.method, spec)
        d_low, d_up = bound(self.policy.delta_net, fl, fu, self.method, spec)
        return q_low - self.lam * (d_up if self.lam >= 0 else d_low)

    @torch.no_grad()
    def __call__(self, x: torch.Tensor, threat: ThreatModel) -> StateBounds:
        """Bounds at policy inputs `x` ``[B, *obs]`` over `threat`'s ball (see `StateBounds`)."""
        x = x.to(self.victim.device)
        lo, hi = self.sb3_box(x, threat)
        if self.kind == "discrete":
            a = self.victim.act(x).long().reshape(-1)
            margin = self.margin_lower(lo, hi, a)
            own = torch.nn.functional.one_hot(a, self.n_actions).bool()
            others = margin.masked_fill(own, float("inf"))
            low = others.min(-1).values
            return StateBounds(actions=a, certified=low > 0, margin=low)
        mu = self.victim.dist(x).mean
        l, u = policy_output_bounds(self.policy, lo, hi, self.method)
        l, u = torch.minimum(l, mu), torch.maximum(u, mu)  # μ(x) is in the box; rounding aside
        dev = torch.maximum(mu - l, u - mu)
        var = torch.exp(2 * self.policy.log_std).expand_as(mu)
        return StateBounds(width=u - l, kl=(dev**2 / (2 * var)).sum(-1))


@dataclass
class Certification:
    """The certification of one run at one ε over its evaluation states: `states` states of
    `episodes` episodes (seed `seed`), ε in `eps_units`, bound `bound`. Discrete: `acr` (fraction of
    states whose greedy action is certified). Continuous: `width_mean` (mean over states of the
    mean over action dims of u − l), `width_max` (largest u_i − l_i), `kl_mean`/`kl_max` (the KL
    bound's mean and max over states, nats). `wall_time`: seconds of playing the episodes plus
    this ε's bounds."""

    eps: float
    eps_units: str
    bound: str
    kind: str
    states: int
    episodes: int
    seed: int
    wall_time: float
    acr: float | None = None
    width_mean: float | None = None
    width_max: float | None = None
    kl_mean: float | None = None
    kl_max: float | None = None
    extras: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, Any]:
        """Keyword arguments of `ResultsDB.add_certification` (run_uid aside)."""
        return {
            "eps": self.eps,
            "eps_units": self.eps_units,
            "bound": self.bound,
            "episodes": self.episodes,
            "seed": self.seed,
            "kind": self.kind,
            "states": self.states,
            "acr": self.acr,
            "width_mean": self.width_mean,
            "width_max": self.width_max,
            "kl_mean": self.kl_mean,
            "kl_max": self.kl_max,
            "wall_time": self.wall_time,
            "extras": self.extras,
        }


class _Tally:
    """Running sums over batches of `StateBounds` (float64)."""

    def __init__(self) -> None:
        self.n = 0
        self.certified = 0
        self.margin_sum = 0.0
        self.width_sum = self.width_max = self.kl_sum = self.kl_max = 0.0
        self.seconds = 0.0

    def add(self, sb: StateBounds) -> None:
        if sb.certified is not None:
            assert sb.margin is not None  # discrete bounds have both
            self.n += int(sb.certified.numel())
            self.certified += int(sb.certified.sum())
            finite = sb.margin[torch.isfinite(sb.margin)]
            self.margin_sum += float(finite.double().sum())
        else:
            assert sb.kl is not None and sb.width is not None  # continuous bounds have both
            self.n += int(sb.kl.numel())
            self.width_sum += float(sb.width.double().mean(-1).sum())
            self.width_max = max(self.width_max, float(sb.width.max()))
            self.kl_sum += float(sb.kl.double().sum())
            self.kl_max = max(self.kl_max, float(sb.kl.max()))


def certify_inputs(
    victim, x: torch.Tensor, eps: float | Sequence[float], method: str = "ibp", eps_units: str = "policy"
) -> list[StateBounds]:
    """`StateBounds` of policy inputs `x` ``[B, *obs]`` at each ε (in `eps_units`) of `eps`, under
    the victim's threat model (`Victim.threat`)."""
    cert = Certifier(victim, method)
    values = [eps] if np.ndim(eps) == 0 else list(cast(Sequence[float], eps))  # np.ndim does not narrow
    return [cert(x, victim.threat(check_eps(e), eps_units)) for e in values]


def check_eps_list(eps: float | Sequence[float]) -> list[float]:
    """ε values as a non-empty list of distinct finite non-negative floats (order kept)."""
    values = [eps] if np.ndim(eps) == 0 else list(cast(Sequence[float], eps))  # np.ndim does not narrow
    if not values:
        raise AcoeError("certification needs at least one ε")
    out = list(dict.fromkeys(check_eps(e) for e in values))
    return out


def certifier_for(agent, method: str = "ibp") -> Certifier:
    """The `Certifier` of a trained agent's policy (a one-line AcoeError where unsupported)."""
    if agent.recurrent:
        raise AcoeError(
            "certification does not support recurrent (LSTM) policies: bounds cannot pass through an LSTM state"
        )
    return Certifier(agent.victim(), method)


def certify(
    agent,
    eps: float | Sequence[float],
    episodes: int = 50,
    seed: int = 0,
    method: str = "ibp",
    eps_units: str = "policy",
    n_envs: int = 1,
    chunk: int | None = None,
    progress: bool = False,
    dims: Any = None,
    eps_dim: Any = None,
) -> list[Certification]:
    """Certify `agent` (an `agent.Agent`) at every ε of `eps` (in `eps_units`) over the states of
    its clean evaluation episodes (`episodes`, seeded `seed`; the same as `acoe evaluate`'s).

    The episodes are played once; every `chunk` states (default 1024, 128 for pixels) are bounded
    at every ε in one batch. Returns one `Certification` per ε, in the order given. Everything is
    checked (ε, units, method, the policy, a partial threat) before any episode. `dims` /
    `eps_dim` certify a partial threat (`Agent.threat`): its box is the masked box, so its bounds
    are never looser than the full threat's; they are named in each result's extras.
    """
    values = check_eps_list(eps)
    check_units(eps_units)
    check_method(method)
    if episodes < 1:
        raise AcoeError(f"episodes must be positive, got {episodes}")
    cert = certifier_for(agent, method)
    victim = cert.victim
    threats = [agent.threat(e, eps_units).restrict(dims, eps_dim) for e in values]
    for threat in threats:
        threat.linf_only("certification")
    chunk = int(chunk or (PIXEL_CHUNK if victim.pixels else CHUNK))
    tallies = [_Tally() for _ in values]
    pending: list[np.ndarray] = []
    held = 0

    def flush() -> None:
        nonlocal pending, held
        if not pending:
            return
        x = victim.to_input(np.concatenate(pending))
        pending, held = [], 0
        for threat, tally in zip(threats, tallies):
            t0 = time.perf_counter()
            tally.add(cert(x, threat))
            tally.seconds += time.perf_counter() - t0

    def observe(obs: np.ndarray, active: np.ndarray) -> None:
        nonlocal held
        rows = np.asarray(obs)[active]
        if len(rows):
            pending.append(rows.copy())
            held += len(rows)
        if held >= chunk:
            flush()

    t0 = time.perf_counter()
    agent.evaluate(episodes, seed, n_envs, progress=progress, observe=observe)
    flush()
    play = time.perf_counter() - t0 - sum(t.seconds for t in tallies)
    extras: dict[str, Any] = {"rule": cert.rule, **threats[0].describe()}
    if cert.rule == "q-lambda-delta":
        extras["lambda"] = cert.lam
    out = []
    for e, t in zip(values, tallies):
        n = max(t.n, 1)
        common: dict[str, Any] = dict(
            eps=e,
            eps_units=eps_units,
            bound=method,
            kind=cert.kind,
            states=t.n,
            episodes=episodes,
            seed=seed,
            wall_time=play + t.seconds,
        )
        if cert.kind == "discrete":
            out.append(
                Certification(
                    **common,
                    acr=t.certified / n,
                    extras={**extras, "actions": cert.n_actions, "margin_mean": t.margin_sum / n},
                )
            )
        else:
            out.append(
                Certification(
                    **common,
                    width_mean=t.width_sum / n,
                    width_max=t.width_max,
                    kl_mean=t.kl_sum / n,
                    kl_max=t.kl_max,
                    extras={**extras, "action_dims": int(np.prod(victim.action_space.shape))},
                )
            )
    return out


def record(db, agent, results: Sequence[Certification], cell_key: str | None = None) -> list[int]:
    """Store `results` for `agent`'s run in the results database `db` (a `ResultsDB`), the run
    row first; returns the certification ids."""
    db.upsert_run(agent.run.meta, agent.run.path, agent.config.to_dict())
    return db.add_certifications(agent.run.uid, [r.row() for r in results], cell_key=cell_key)
