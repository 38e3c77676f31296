"""δ-PPO (the paper's Algorithm 1): PPO on the C-ACoE-corrected advantage A_c = Â − λ·δ̂.

After each rollout, before the PPO update:
 1. the reward model r_φ is regressed on the transitions collected so far (a bounded buffer);
 2. each rollout input s_o gets a neighbourhood N(s_o) (n points, radius `belief_eps`) and a
    belief over it (A2B, A3B or uniform — batched over all T·E inputs at once);
 3. δ_R(s_o, a) = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a), and the C-ACoE-to-go δ̂ within each
    episode, bootstrapped from δ_ψ at truncations and at the rollout's end;
 4. the rollout's advantages become Â − λ·δ̂ (or norm(Â) − λ·norm(δ̂) with `normalize_terms`,
    λ ramped linearly from 0 over the first `lambda_warmup` fraction of training);
then the standard PPO update runs, and δ_ψ is fitted to δ̂ by MSE. Steps 1–4 and the δ_ψ fit
are the `CACoE` part (an after-collect hook, an advantage transform and an after-update hook on
`RobustPPO`). With `smoothness_coef` > 0 the method adds a second part, `sa_ppo.Smoothness`:
the official code's SA-PPO-style term κ·KL(π(s) ‖ π(ŝ)), ŝ from an SGLD maximization in a ball
whose radius ramps from 0 over `smoothness_warmup` of training.

Everything beyond PPO draws from its own random generators and initializes its networks
under a forked RNG, so with λ = 0 the policy's parameters equal plain PPO's bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..cacoe import (BeliefParams, DeltaNet, OnFeatures, RewardModel, belief_over_neighbourhood, delta_r,
                     delta_to_go, regress, td_targets, training_victim)
from ..errors import AcoeError
from ..inputs import PolicyInput
from .base import Part
from .ppo import PPOParams
from .registry import method

#: What the official implementation does beyond the paper and without its WocaR base:
#: relative neighbourhood, separately normalized Â and δ̂, λ ramped from 0 over the run, and the
#: SA-PPO-style KL smoothness term (weight 0.1, ε 0.075 as in its Hopper config). Its softmax(100·z)
#: is A3B's own T 0.01 (`BELIEF_TEMPERATURE`), so the profile leaves T alone: A2B keeps its T 1.
REFERENCE_PROFILE = {"neighbourhood": "reference", "normalize_terms": True,
                     "lambda_warmup": 1.0, "smoothness_coef": 0.1, "smoothness_eps": 0.075}
PROFILES: dict[str, dict] = {"paper": {}, "reference": REFERENCE_PROFILE}
ESTIMATORS = ("model", "q_proxy")


@dataclass
class DeltaPPOParams(BeliefParams, PPOParams):
    """PPO hyperparameters plus the C-ACoE ones (`BeliefParams`; ε in policy-input units)."""

    reward_estimator: str = field(default="model", metadata={
        "help": "model (r_φ regressed on rewards) | q_proxy (Q^π by expected-SARSA TD, the official code's proxy)"})
    reward_epochs: int = field(default=5, metadata={"help": "r_φ updates per rollout, in passes of the rollout's size"})
    reward_buffer: int = field(default=100_000, metadata={"help": "transitions kept for r_φ"})
    normalize_terms: bool = field(default=False, metadata={"help": "use norm(Â) − λ·norm(δ̂) (official code)"})
    lambda_warmup: float = field(default=0.0, metadata={"help": "fraction of training over which λ ramps from 0"})
    smoothness_coef: float = field(default=0.0, metadata={"help": "weight of the SA-PPO-style KL smoothness term (0: off)"})
    smoothness_eps: float = field(default=0.1, metadata={"help": "radius of the smoothness term's inner maximization"})
    smoothness_steps: int = field(default=10, metadata={"help": "SGLD steps of the inner maximization"})
    smoothness_warmup: float = field(default=0.75, metadata={"help": "fraction of training over which its ε ramps from 0"})
    profile: str = field(default="paper", metadata={"help": "paper | reference (the official code's recipe, see REFERENCE_PROFILE)"})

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


def cacoe_parts(hp) -> tuple:
    """δ-PPO's parts: the C-ACoE correction, and the KL smoothness term where its weight is > 0."""
    from .sa_ppo import Smoothness

    return (CACoE,) + ((Smoothness,) if hp.smoothness_coef > 0 else ())


@method("a2b-ppo", base="ppo", label="A2B-PPO", summary="δ-PPO with A2B beliefs (C-ACoE)", parts=cacoe_parts,
        cost=1.3, log_prefix="cacoe")
@dataclass
class A2BPPOParams(DeltaPPOParams):
    belief: str = "a2b"
    temperature: float = 1.0


@method("a3b-ppo", base="ppo", label="A3B-PPO", summary="δ-PPO with A3B beliefs (C-ACoE)", parts=cacoe_parts,
        cost=1.4, log_prefix="cacoe")
@dataclass
class A3BPPOParams(DeltaPPOParams):
    belief: str = "a3b"


class StepRecorder(VecEnvWrapper):
    """Records what PPO's rollout buffer does not keep: raw step rewards, episode ends,
    truncations and the (normalized) terminal observations of truncated episodes."""

    def __init__(self, venv):
        super().__init__(venv)
        self.clear()

    def clear(self) -> None:
        self.rewards: list[np.ndarray] = []
        self.dones: list[np.ndarray] = []
        self.truncated: list[np.ndarray] = []
        self.terminal: dict[tuple[int, int], np.ndarray] = {}

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        t = len(self.rewards)
        trunc = np.array([bool(d and info.get("TimeLimit.truncated", False)) for d, info in zip(dones, infos)])
        for i in np.flatnonzero(trunc):
            self.terminal[(t, int(i))] = infos[i]["terminal_observation"]
        self.rewards.append(np.asarray(rewards, dtype=np.float64).copy())
        self.dones.append(np.asarray(dones, dtype=bool).copy())
        self.truncated.append(trunc)
        return obs, rewards, dones, infos


def next_observations(algo, recorder: StepRecorder) -> np.ndarray:
    """The observation after each rollout step ``[T, E, *obs]``: the next one in the buffer, the
    truncated episode's own last one (from `recorder`), or (at the rollout's end) PPO's `_last_obs`."""
    obs = algo.rollout_buffer.observations
    nxt = np.concatenate([obs[1:], np.asarray(algo._last_obs, dtype=obs.dtype)[None]], 0)
    for (t, i), o in recorder.terminal.items():
        nxt[t, i] = o
    return nxt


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
        with algo.part_rng(7919):
            self.reward_model = RewardModel(in_dim, act_dim, self.n_actions, d.reward_layers).to(algo.device)
            self.delta_net = DeltaNet(in_dim, d.delta_layers).to(algo.device)
        self.reward_optimizer = torch.optim.Adam(self.reward_model.parameters(), lr=d.reward_lr)
        self.delta_optimizer = torch.optim.Adam(self.delta_net.parameters(), lr=d.delta_lr)
        self.gen = torch.Generator().manual_seed(int(algo.seed or 0) + 104729)
        self.reward_data: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        self.recorder: StepRecorder | None = None

    def modules(self) -> dict:
        return {"reward_model": self.reward_model, "delta_net": self.delta_net,
                "reward_optimizer": self.reward_optimizer, "delta_optimizer": self.delta_optimizer}

    def wrap_env(self, env):
        self.recorder = env if isinstance(env, StepRecorder) else StepRecorder(env)
        return self.recorder

    def rollout_start(self, algo) -> None:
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
        return regress(OnFeatures(self.reward_model, lambda o: self.encode(algo, o)), self.reward_optimizer,
                       (X, A), R.float().to(algo.device), updates, batch, self.gen)

    def fit_q_proxy(self, algo, victim, x: torch.Tensor, a: torch.Tensor, r: torch.Tensor,
                    x_next: torch.Tensor, not_terminal: torch.Tensor) -> float:
        """Q^π on this rollout (on-policy): `reward_epochs` sweeps of expected-SARSA targets, each
        followed by one regression pass. Inputs in stored form, ``[N, ...]``."""
        q = OnFeatures(self.reward_model, lambda o: self.encode(algo, o))
        with torch.no_grad():
            nd = victim.dist(x_next.float() / 255.0 if self.pixels else x_next)
        probs = None if nd.is_gaussian else torch.softmax(nd.logits, -1)
        batch = max(algo.batch_size, 256)
        loss = 0.0
        for _ in range(self.hp.reward_epochs):
            target = td_targets(q, r.to(algo.device), x_next, nd.mean if nd.is_gaussian else None, probs,
                                not_terminal.to(algo.device), algo.gamma)
            loss = regress(q, self.reward_optimizer, (x, a), target, max(len(x) // batch, 1), batch, self.gen)
        return loss

    def next_inputs(self, algo) -> np.ndarray:
        """The observation after each rollout step ``[T, E, *obs]`` (`next_observations`)."""
        return next_observations(algo, self.recorder)

    # -- hooks ------------------------------------------------------------------------------
    def after_collect(self, algo) -> None:
        """r_φ (or Q^π) on the rollout, beliefs over every input's neighbourhood, δ_R and δ̂."""
        d, buf, rec = self.hp, algo.rollout_buffer, self.recorder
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
        if d.reward_estimator == "q_proxy":
            x_next = self.stored(victim, victim.to_input(self.next_inputs(algo).reshape(T * E, *shape)))
            not_terminal = torch.as_tensor(~(done_np & ~np.stack(rec.truncated))).view(T * E)
            reward_loss = self.fit_q_proxy(algo, victim, stored, acts, rewards, x_next, not_terminal)
        else:
            reward_loss = self.fit_reward_model(algo, stored, acts, rewards)

        t0 = time.perf_counter()
        pts, belief = self.beliefs(algo, victim, x)
        self.record(algo, "belief_seconds", time.perf_counter() - t0)
        dr = delta_r(self.on_inputs(algo, victim, self.reward_model), x, acts, pts, belief.weights).view(T, E).cpu()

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
        self.dhat = delta_to_go(dr, dones, boot, algo.gamma)
        self.delta_targets = (stored, self.dhat.view(T * E).float().to(algo.device))
        for key, value in {**{f"belief_{k}": v for k, v in belief.stats().items()},
                           "delta_r_mean": float(dr.mean()), "delta_r_abs": float(dr.abs().mean()),
                           "delta_hat_mean": float(self.dhat.mean()), "delta_hat_std": float(self.dhat.std()),
                           "reward_loss": reward_loss}.items():
            self.record(algo, key, value)

    def beliefs(self, algo, victim, x: torch.Tensor):
        """(neighbourhood ``[N, n, *obs]``, Belief) for the rollout's inputs `x` ``[N, *obs]``."""
        return belief_over_neighbourhood(victim, x, self.hp, self.gen)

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
        x, target = self.delta_targets
        batch = max(algo.batch_size, 256)  # small MLP regression: larger minibatches, fewer steps
        loss = regress(OnFeatures(self.delta_net, lambda o: self.encode(algo, o)), self.delta_optimizer, (x,),
                       target, algo.n_epochs * max(len(target) // batch, 1), batch, self.gen)
        self.record(algo, "delta_loss", loss)
