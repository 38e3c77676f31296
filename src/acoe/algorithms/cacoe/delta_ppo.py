"""δ-PPO (`alg:a3b-ppo`): PPO on the C-ACoE-corrected advantage A_c = Â − λ·δ̂ (line 7).

After each rollout, before the PPO update:
 1. the reward model r_φ is regressed on the transitions collected so far (a bounded buffer);
 2. each rollout input s_o gets a neighbourhood N(s_o) (n points, radius `belief_eps`) and a
    belief over it (A2B, A3B or uniform — batched over all T·E inputs at once);
 3. δ_R(s_o, a) = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a), and the C-ACoE-to-go δ̂ within each
    episode, bootstrapped from δ_ψ at truncations and at the rollout's end;
 4. the rollout's advantages become Â − λ·δ̂ (or norm(Â) − λ·norm(δ̂) with `normalize_terms`,
    λ ramped linearly from 0 over the first `lambda_warmup` fraction of training);
then the standard PPO update runs, and δ_ψ is fitted to δ̂ by MSE. With `profile=official`
(`OFFICIAL_PROFILE`) steps 1 and 3 use WocaR's worst-attack critic Q̲ instead of r_φ, A3B's
denominator comes from Q̲'s worst actions, and δ(s, a) is learned by TD before the update (see
`CACoE.worst_q_delta_r`, `beliefs`, `fit_delta_td`). Steps 1–4 and the δ_ψ fit
are the `CACoE` part (an after-collect hook, an advantage transform and an after-update hook on
`RobustPPO`). With `smoothness_coef` > 0 the method adds a second part, `sa_ppo.Smoothness`:
the official code's SA-PPO-style term κ·KL(π(s) ‖ π(ŝ)), ŝ from an SGLD maximization in a ball
whose radius ramps from 0 over `smoothness_warmup` of training.

Everything beyond PPO draws from its own random generators and initializes its networks
under a forked RNG, so with λ = 0 (and `normalize_terms` off, no smoothness term) the policy's
parameters equal plain PPO's bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from ...core.errors import AcoeError
from ...policy.inputs import PolicyInput
from ..base import Part
from ..ppo import PPOParams
from ..recording import StepRecorder, next_observations  # noqa: F401 (also imported from here)
from ..registry import method
from ..sa_ppo import Smoothness
from ..worst_q import WorstAttackCritic, WorstQParams
from . import beliefs as B
from .blocks import (
    BeliefParams,
    DeltaNet,
    OnFeatures,
    RewardModel,
    belief_over_neighbourhood,
    delta_r,
    delta_to_go,
    expected_q,
    minibatches,
    regress,
    soft_td_step,
    td_targets,
    training_victim,
    with_target,
)

#: What the official implementation does beyond the paper and without its WocaR base:
#: relative neighbourhood, separately normalized Â and δ̂, λ ramped from 0 over the run, and the
#: SA-PPO-style KL smoothness term (weight 0.1, ε 0.075 as in its Hopper config). Its softmax(100·z)
#: is A3B's own T 0.01 (`BELIEF_TEMPERATURE`), so the profile leaves T alone: A2B keeps its T 1.
REFERENCE_PROFILE = {
    "neighbourhood": "reference",
    "normalize_terms": True,
    "lambda_warmup": 1.0,
    "smoothness_coef": 0.1,
    "smoothness_eps": 0.075,
}
#: The official code's whole recipe: the reference profile on its WocaR base. WocaR's worst-attack
#: critic Q̲ (its code's IBP radius 0.01, 50 search steps) gives the reward proxy
#: δ_R = r − Σ_k b_k (Q̲(ŝ_k, a) − Q̲(s', μ(s'))) and the A3B denominator (the worst action in the
#: IBP box of each neighbour); δ(s, a) is learned by TD with a soft target (τ 0.001), and the policy
#: uses norm(Â) − λ·norm(δ(s, a)). Learning rates, epochs and minibatches are its Hopper config's
#: (q_lr 4e-5 for both critics, 10 epochs × 32 minibatches).
OFFICIAL_PROFILE = {
    **REFERENCE_PROFILE,
    "reward_estimator": "worst_q",
    "delta_estimator": "td",
    "denominator": "worst_action",
    "worst_eps": 0.01,
    "worst_steps": 50,
    "q_lr": 4e-5,
    "q_epochs": 10,
    "q_minibatches": 32,
    "q_tau": 0.001,
    "delta_lr": 4e-5,
    "delta_tau": 0.001,
    "delta_epochs": 10,
    "delta_minibatches": 32,
}
PROFILES: dict[str, dict] = {"paper": {}, "reference": REFERENCE_PROFILE, "official": OFFICIAL_PROFILE}
ESTIMATORS = ("model", "q_proxy", "worst_q")
DELTA_ESTIMATORS = ("to_go", "td")
DENOMINATORS = ("surrogate", "worst_action")


@dataclass
class DeltaPPOParams(WorstQParams, BeliefParams, PPOParams):
    """PPO hyperparameters plus the C-ACoE ones (`BeliefParams`; ε in policy-input units), and the
    worst-attack critic's (`WorstQParams`, used only by reward_estimator=worst_q or
    denominator=worst_action: profile=official)."""

    reward_estimator: str = field(
        default="model",
        metadata={
            "help": "model (r_φ regressed on rewards) | q_proxy (Q^π by expected-SARSA TD as the official proxy) | "
            "worst_q (the official code's: r − Σ_k b_k (Q̲(ŝ_k, a) − Q̲(s', μ(s'))) with WocaR's Q̲)"
        },
    )
    delta_estimator: str = field(
        default="to_go",
        metadata={
            "help": "to_go (paper: δ̂ summed within episodes, δ_ψ(s) bootstraps) | td (official: δ(s, a) by TD, "
            "soft target; the policy reads the target network's δ(s, a))"
        },
    )
    delta_tau: float = field(default=0.001, metadata={"help": "delta_estimator=td: soft update rate of δ's target"})
    delta_epochs: int = field(default=10, metadata={"help": "delta_estimator=td: TD epochs per rollout"})
    delta_minibatches: int = field(default=32, metadata={"help": "delta_estimator=td: minibatches per epoch"})
    denominator: str = field(
        default="surrogate",
        metadata={
            "help": "A3B's denominator: surrogate (paper: KL(π(ν(s)) ‖ π(s)), ν a state-space PGD) | worst_action "
            "(official: per input, max_k KL(N(a⁻_k, σ) ‖ π(s_k)), a⁻_k the least-Q̲ action in the IBP box "
            "of μ over the ball around s_k; Box actions)"
        },
    )
    reward_epochs: int = field(default=5, metadata={"help": "r_φ updates per rollout, in passes of the rollout's size"})
    reward_buffer: int = field(default=100_000, metadata={"help": "transitions kept for r_φ"})
    normalize_terms: bool = field(default=False, metadata={"help": "use norm(Â) − λ·norm(δ̂) (official code)"})
    lambda_warmup: float = field(default=0.0, metadata={"help": "fraction of training over which λ ramps from 0"})
    smoothness_coef: float = field(
        default=0.0, metadata={"help": "weight of the SA-PPO-style KL smoothness term (0: off)"}
    )
    smoothness_eps: float = field(default=0.1, metadata={"help": "radius of the smoothness term's inner maximization"})
    smoothness_steps: int = field(default=10, metadata={"help": "SGLD steps of the inner maximization"})
    smoothness_warmup: float = field(
        default=0.75, metadata={"help": "fraction of training over which its ε ramps from 0"}
    )
    profile: str = field(
        default="paper",
        metadata={
            "help": "paper | reference (the official code's recipe without its WocaR base, REFERENCE_PROFILE) | "
            "official (the whole recipe, WocaR's critic included, OFFICIAL_PROFILE)"
        },
    )

    def apply_profile(self, explicit: set[str]) -> None:
        """Fill in the profile's values for every key the user did not set explicitly, then the
        belief's own temperature (`BeliefParams.apply_profile`)."""
        if self.profile not in PROFILES:
            raise AcoeError(f"unknown profile '{self.profile}' (use {', '.join(PROFILES)})")
        for key, value in PROFILES[self.profile].items():
            if key not in explicit:
                setattr(self, key, value)
        super().apply_profile(explicit)

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        self.validate_belief()
        if self.reward_estimator not in ESTIMATORS:
            raise AcoeError(f"unknown reward_estimator '{self.reward_estimator}' (use {', '.join(ESTIMATORS)})")
        for key in ("lambda_warmup", "smoothness_warmup"):
            if not 0 <= getattr(self, key) <= 1:
                raise AcoeError(f"{key} must be in [0, 1], got {getattr(self, key)}")
        if self.smoothness_coef < 0 or self.smoothness_eps < 0 or self.smoothness_steps < 0:
            raise AcoeError("smoothness_coef, smoothness_eps and smoothness_steps must be non-negative")
        for key, allowed in (("delta_estimator", DELTA_ESTIMATORS), ("denominator", DENOMINATORS)):
            if getattr(self, key) not in allowed:
                raise AcoeError(f"unknown {key} '{getattr(self, key)}' (use {', '.join(allowed)})")
        if not 0 < self.delta_tau <= 1:
            raise AcoeError(f"delta_tau must be in (0, 1], got {self.delta_tau}")
        if self.delta_epochs < 0 or self.delta_minibatches < 1:
            raise AcoeError("delta_epochs must be ≥ 0 and delta_minibatches ≥ 1")
        official = self.uses_worst_q() or self.delta_estimator == "td"
        if official and hasattr(self, "history_topk"):
            raise AcoeError(
                "the official recipe (worst_q, td, worst_action) is for the MLP policy, not the LSTM variants"
            )
        if self.uses_worst_q():
            self.validate_worst_q()

    def uses_worst_q(self) -> bool:
        """Whether a setting reads WocaR's worst-attack critic Q̲ (then it is trained)."""
        return self.reward_estimator == "worst_q" or (self.belief == "a3b" and self.denominator == "worst_action")

    def worst_q_units(self) -> str:
        return self.belief_eps_units


def cacoe_parts(hp) -> tuple:
    """δ-PPO's parts: WocaR's worst-attack critic where a setting reads it (it trains first), the
    C-ACoE correction, and the KL smoothness term where its weight is > 0."""

    critic = (WorstAttackCritic,) if getattr(hp, "uses_worst_q", lambda: False)() else ()
    return critic + (CACoE,) + ((Smoothness,) if hp.smoothness_coef > 0 else ())


@method(
    "a2b-ppo",
    base="ppo",
    label="A2B-PPO",
    summary="δ-PPO with A2B beliefs (C-ACoE)",
    parts=cacoe_parts,
    cost=1.3,
    log_prefix="cacoe",
)
@dataclass
class A2BPPOParams(DeltaPPOParams):
    belief: str = "a2b"
    temperature: float = 1.0


def a3b_cost(hp) -> float:
    """Wall time per step relative to PPO's (scheduling only), from benchmarks/method_cost.py
    (Hopper-v5, one thread, at full strength): paper 1.5, reference 2.7, official 3.5. (The grid's
    1M-step runs, two at a time: reference 3,585–3,640 s against PPO's 1,100–1,450 s.)"""
    return {"reference": 2.7, "official": 3.5}.get(getattr(hp, "profile", "paper"), 1.5)


@method(
    "a3b-ppo",
    base="ppo",
    label="A3B-PPO",
    summary="δ-PPO with A3B beliefs (C-ACoE)",
    parts=cacoe_parts,
    cost=a3b_cost,
    log_prefix="cacoe",
)
@dataclass
class A3BPPOParams(DeltaPPOParams):
    belief: str = "a3b"


class CACoE(Part):
    """The C-ACoE advantage correction (after each rollout: r_φ, beliefs, δ_R, δ̂; then
    Â − λ·δ̂; after the update: δ_ψ fitted to δ̂). Settings: the method's `DeltaPPOParams`."""

    prefix = "cacoe"

    def setup(self, algo) -> None:
        d = self.hp
        obs_space, act_space = algo.observation_space, algo.action_space
        self.pixels = PolicyInput.from_model(algo).pixels
        in_dim = algo.policy.features_dim if self.pixels else int(np.prod(obs_space.shape))
        self.n_actions = int(act_space.n) if isinstance(act_space, gym.spaces.Discrete) else None
        act_dim = self.n_actions or int(np.prod(act_space.shape))
        if (
            d.belief == "a3b"
            and getattr(d, "denominator", "surrogate") == "worst_action"
            and not isinstance(act_space, gym.spaces.Box)
        ):
            raise AcoeError(
                "denominator=worst_action (profile=official) compares a Gaussian policy with an action: "
                "it needs a Box action space (use denominator=surrogate)"
            )
        self.td = getattr(d, "delta_estimator", "to_go") == "td"
        self.worst_q_proxy = d.reward_estimator == "worst_q"
        self._modules: dict = {}
        self.delta_net: RewardModel | DeltaNet  # δ(s, a) with td, else δ(s)
        with algo.part_rng(7919):
            if not self.worst_q_proxy:
                self.reward_model = RewardModel(in_dim, act_dim, self.n_actions, d.reward_layers).to(algo.device)
                self.reward_optimizer = torch.optim.Adam(self.reward_model.parameters(), lr=d.reward_lr)
                self._modules.update(reward_model=self.reward_model, reward_optimizer=self.reward_optimizer)
            if self.td:  # δ(s, a) and its soft-updated target
                self.delta_net, self.delta_target = with_target(
                    in_dim, act_dim, self.n_actions, d.delta_layers, algo.device
                )
                self._modules["delta_target"] = self.delta_target
            else:
                self.delta_net = DeltaNet(in_dim, d.delta_layers).to(algo.device)
        self.delta_optimizer = torch.optim.Adam(self.delta_net.parameters(), lr=d.delta_lr)
        self._modules.update(delta_net=self.delta_net, delta_optimizer=self.delta_optimizer)
        self.gen = torch.Generator().manual_seed(int(algo.seed or 0) + 104729)
        self.reward_data: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        self.recorder: StepRecorder | None = None

    def modules(self) -> dict:
        return dict(self._modules)

    def critic(self, algo) -> WorstAttackCritic:
        """The method's worst-attack critic part (present where a setting reads Q̲)."""
        return WorstAttackCritic.of(algo)

    def wrap_env(self, env):
        self.recorder = env if isinstance(env, StepRecorder) else StepRecorder(env)
        return self.recorder

    def rollout_start(self, algo) -> None:
        assert self.recorder is not None  # set by wrap_env
        self.recorder.clear()

    # -- encodings ------------------------------------------------------------------------
    def encode(self, algo, obs: torch.Tensor) -> torch.Tensor:
        """Stored inputs → what r_φ and δ_ψ take: vectors as they are; pixels (uint8, SB3 layout)
        → the policy's detached CNN features ``[N, F]``."""
        if not self.pixels:
            return obs
        pol = algo.policy
        with torch.no_grad():
            return pol.extract_features(obs.to(algo.device).float(), pol.pi_features_extractor)

    def stored(self, victim, x: torch.Tensor) -> torch.Tensor:
        """Policy inputs → the form kept for r_φ's buffer (pixels as uint8: 4× less memory)."""
        return (victim._sb3_obs(x)).round().to(torch.uint8) if self.pixels else x

    def on_inputs(self, algo, victim, net) -> torch.nn.Module:
        """`net` (over r_φ/δ_ψ inputs) as a function of policy inputs."""
        return OnFeatures(net, lambda x: self.encode(algo, victim._sb3_obs(x)))

    def current_lambda(self, algo) -> float:
        d = self.hp
        if d.lambda_warmup <= 0:
            return d.robust_lambda
        done = 1.0 - algo._current_progress_remaining
        return d.robust_lambda * min(1.0, done / d.lambda_warmup)

    # -- fitting ----------------------------------------------------------------------------
    def fit_reward_model(self, algo, x: torch.Tensor, a: torch.Tensor, r: torch.Tensor) -> float:
        """Regress r_φ on the rewards of a bounded buffer of past transitions (`x` stored form)."""
        self.reward_data.append((x, a, r))
        total = sum(len(t[0]) for t in self.reward_data)
        while total - len(self.reward_data[0][0]) >= self.hp.reward_buffer and len(self.reward_data) > 1:
            total -= len(self.reward_data.pop(0)[0])
        X, A, R = (torch.cat([t[i] for t in self.reward_data]) for i in range(3))
        batch = max(algo.batch_size, 256)
        updates = self.hp.reward_epochs * max(len(x) // batch, 1)
        return regress(
            OnFeatures(self.reward_model, lambda o: self.encode(algo, o)),
            self.reward_optimizer,
            (X, A),
            R.float().to(algo.device),
            updates,
            batch,
            self.gen,
        )

    def fit_q_proxy(
        self,
        algo,
        victim,
        x: torch.Tensor,
        a: torch.Tensor,
        r: torch.Tensor,
        x_next: torch.Tensor,
        not_terminal: torch.Tensor,
    ) -> float:
        """Q^π on this rollout (on-policy): `reward_epochs` sweeps of expected-SARSA targets, each
        followed by one regression pass. Inputs in stored form, ``[N, ...]``."""
        q = OnFeatures(self.reward_model, lambda o: self.encode(algo, o))
        mu, probs = self.next_policy(victim, x_next.float() / 255.0 if self.pixels else x_next)
        batch = max(algo.batch_size, 256)
        loss = 0.0
        for _ in range(self.hp.reward_epochs):
            target = td_targets(q, r.to(algo.device), x_next, mu, probs, not_terminal.to(algo.device), algo.gamma)
            loss = regress(q, self.reward_optimizer, (x, a), target, max(len(x) // batch, 1), batch, self.gen)
        return loss

    def next_inputs(self, algo) -> np.ndarray:
        """The observation after each rollout step ``[T, E, *obs]`` (`next_observations`)."""
        assert self.recorder is not None  # set by wrap_env
        return next_observations(algo, self.recorder)

    # -- hooks ------------------------------------------------------------------------------
    def after_collect(self, algo) -> None:
        """r_φ (or Q^π) on the rollout, beliefs over every input's neighbourhood, δ_R and δ̂."""
        d, buf, rec = self.hp, algo.rollout_buffer, self.recorder
        assert rec is not None  # set by wrap_env
        T, E = buf.buffer_size, buf.n_envs
        shape = algo.observation_space.shape
        victim = training_victim(algo)
        x = victim.to_input(buf.observations.reshape(T * E, *shape))
        acts = torch.as_tensor(buf.actions.reshape(T * E, -1), device=algo.device)
        if self.n_actions is not None:
            acts = acts.view(-1).long()
        rewards = torch.as_tensor(np.stack(rec.rewards)).view(T * E)
        done_np = np.stack(rec.dones)
        dones = torch.as_tensor(done_np, dtype=torch.float64)
        stored = self.stored(victim, x)
        not_terminal = torch.as_tensor(~(done_np & ~np.stack(rec.truncated))).view(T * E)
        x_next = None
        if d.reward_estimator != "model" or self.td:
            x_next = victim.to_input(self.next_inputs(algo).reshape(T * E, *shape))
        logs: dict[str, float] = {}
        if d.reward_estimator == "q_proxy":
            assert x_next is not None
            logs["reward_loss"] = self.fit_q_proxy(
                algo, victim, stored, acts, rewards, self.stored(victim, x_next), not_terminal
            )
        elif d.reward_estimator == "model":
            logs["reward_loss"] = self.fit_reward_model(algo, stored, acts, rewards)

        t0 = time.perf_counter()
        pts, belief = self.beliefs(algo, victim, x)
        self.record(algo, "belief_seconds", time.perf_counter() - t0)
        if self.worst_q_proxy:
            assert x_next is not None
            dr = self.worst_q_delta_r(algo, victim, x, acts, pts, belief.weights, rewards, x_next)
        else:
            dr = delta_r(self.on_inputs(algo, victim, self.reward_model), x, acts, pts, belief.weights)
        dr = dr.view(T, E).cpu()

        if self.td:
            assert x_next is not None
            logs["delta_loss"] = self.fit_delta_td(algo, victim, stored, acts, dr.view(T * E), x_next, not_terminal)
            with torch.no_grad():
                self.dhat = (
                    OnFeatures(self.delta_target, lambda o: self.encode(algo, o))(stored, acts)
                    .double()
                    .cpu()
                    .view(T, E)
                )
        else:
            self.dhat = self.delta_to_go(algo, victim, dr, dones)
            self.delta_targets = (stored, self.dhat.view(T * E).float().to(algo.device))
        for key, value in {
            **{f"belief_{k}": v for k, v in belief.stats().items()},
            "delta_r_mean": float(dr.mean()),
            "delta_r_abs": float(dr.abs().mean()),
            "delta_hat_mean": float(self.dhat.mean()),
            "delta_hat_std": float(self.dhat.std()),
            **logs,
        }.items():
            self.record(algo, key, value)

    def delta_to_go(self, algo, victim, dr: torch.Tensor, dones: torch.Tensor) -> torch.Tensor:
        """δ̂ ``[T, E]`` (float64): δ_R summed within episodes, bootstrapped from δ_ψ at truncations
        and at the rollout's end (`delta_to_go`)."""
        rec = self.recorder
        assert rec is not None  # set by wrap_env
        T, E = dr.shape
        delta_of = self.on_inputs(algo, victim, self.delta_net)
        boot = torch.zeros(T, E, dtype=torch.float64)
        with torch.no_grad():
            if rec.terminal:
                keys = list(rec.terminal)
                term = victim.to_input(np.stack([rec.terminal[k] for k in keys]))
                vals = delta_of(term).double().cpu()
                for (t, i), v in zip(keys, vals):
                    boot[t, i] = v
            last = delta_of(victim.to_input(algo._last_obs)).double().cpu()
            boot[T - 1] += (1.0 - dones[T - 1]) * last
        return delta_to_go(dr, dones, boot, algo.gamma)

    @torch.no_grad()
    def next_policy(self, victim, x_next: torch.Tensor):
        """(μ(s') ``[N, A]`` or None, π(·|s') ``[N, K]`` or None): what a TD target averages over at s'."""
        nd = victim.dist(x_next)
        if nd.is_gaussian:
            return nd.mean, None
        return None, torch.softmax(nd.logits, -1)

    @torch.no_grad()
    def worst_q_delta_r(
        self,
        algo,
        victim,
        x: torch.Tensor,
        acts: torch.Tensor,
        pts: torch.Tensor,
        weights: torch.Tensor,
        rewards: torch.Tensor,
        x_next: torch.Tensor,
    ) -> torch.Tensor:
        """The official code's δ_R ``[N]`` (float64): r − Σ_k b_k (Q̲(s_k, a) − Q̲(s', π(s'))), Q̲ the
        worst-attack critic just trained (its online network, as the code), π(s') its mean action
        (discrete: the expectation over π(·|s')), the s' term not masked at terminations (as the code)."""
        q = self.critic(algo).worst_q
        N, n = pts.shape[:2]
        q_nb = q(pts.flatten(0, 1).float(), acts.repeat_interleave(n, 0)).double().view(N, n)
        mu, probs = self.next_policy(victim, x_next.float())
        q_next = expected_q(q, x_next.float(), mu, probs).double()
        return rewards.to(q_nb.device).double() - (weights.to(q_nb.device) * (q_nb - q_next.unsqueeze(-1))).sum(-1)

    def fit_delta_td(
        self,
        algo,
        victim,
        x: torch.Tensor,
        a: torch.Tensor,
        dr: torch.Tensor,
        x_next: torch.Tensor,
        not_terminal: torch.Tensor,
    ) -> float:
        """δ(s, a) by TD on this rollout (the official code): `delta_epochs` × `delta_minibatches` MSE
        steps toward δ_R + γ·(1 − terminal)·δ⁻(s', π(s')), δ⁻ the target network, soft-updated by
        `delta_tau` after each step. Inputs `x` in stored form ``[N, ...]``; returns the mean loss."""
        d = self.hp
        on = lambda net: OnFeatures(net, lambda o: self.encode(algo, o))  # noqa: E731
        net, target_net = on(self.delta_net), on(self.delta_target)
        mu, probs = self.next_policy(victim, x_next)
        nxt = self.stored(victim, x_next)
        dr, nt = dr.float().to(algo.device), not_terminal.to(algo.device)
        losses = []
        for _ in range(d.delta_epochs):
            for idx in minibatches(len(dr), d.delta_minibatches, self.gen, algo.device):
                target = td_targets(
                    target_net,
                    dr[idx],
                    nxt[idx],
                    None if mu is None else mu[idx],
                    None if probs is None else probs[idx],
                    nt[idx],
                    algo.gamma,
                )
                losses.append(
                    soft_td_step(net, target_net, self.delta_optimizer, (x[idx], a[idx]), target, d.delta_tau)
                )
        return float(np.mean(losses)) if losses else 0.0

    def beliefs(self, algo, victim, x: torch.Tensor):
        """(neighbourhood ``[N, n, *obs]``, Belief) for the rollout's inputs `x` ``[N, *obs]``; with
        denominator=worst_action, A3B's denominator from the worst-attack critic's worst actions in
        the IBP box of μ over the ball (the belief's radius) around each neighbour."""
        d = self.hp
        if not (d.belief == "a3b" and getattr(d, "denominator", "surrogate") == "worst_action"):
            return belief_over_neighbourhood(victim, x, d, self.gen)
        threat = victim.threat(d.belief_eps, d.belief_eps_units)
        pts = B.neighbourhood(x, threat, d.neighbours, d.neighbourhood, d.include_observed, self.gen)
        critic = self.critic(algo)
        worst = critic.worst_actions(algo, victim, pts.flatten(0, 1), threat, q=critic.worst_q)
        return pts, B.a3b_worst_action(victim, x, pts, worst, d.temperature)

    def advantages(self, algo, adv: torch.Tensor) -> torch.Tensor:
        """A_c = Â − λ·δ̂ (or norm(Â) − λ·norm(δ̂) with `normalize_terms`)."""
        lam = self.current_lambda(algo)
        if self.hp.normalize_terms:
            norm = lambda t: (t - t.mean()) / (t.std() + 1e-8)  # noqa: E731
            base, correction = norm(adv), lam * norm(self.dhat)
        else:
            base, correction = adv, lam * self.dhat
        self.record(algo, "advantage_std", float(adv.std()))
        self.record(algo, "lambda", lam)
        # how far the correction moves the advantages, in units of their spread
        self.record(algo, "correction_scale", float(correction.std() / (base.std() + 1e-12)))
        return base - correction

    def after_update(self, algo) -> None:
        if self.td:  # δ(s, a) was fitted before the policy update, as the official code does
            return
        x, target = self.delta_targets
        batch = max(algo.batch_size, 256)  # small MLP regression: larger minibatches, fewer steps
        loss = regress(
            OnFeatures(self.delta_net, lambda o: self.encode(algo, o)),
            self.delta_optimizer,
            (x,),
            target,
            algo.n_epochs * max(len(target) // batch, 1),
            batch,
            self.gen,
        )
        self.record(algo, "delta_loss", loss)
