"""δ-PPO (the paper's Algorithm 1): PPO on the C-ACoE-corrected advantage A_c = Â − λ·δ̂.

After each rollout, before the PPO update:
 1. the reward model r_φ is regressed on the transitions collected so far (a bounded buffer);
 2. each rollout input s_o gets a neighbourhood N(s_o) (n points, radius `belief_eps`) and a
    belief over it (A2B, A3B or uniform — batched over all T·E inputs at once);
 3. δ_R(s_o, a) = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a), and the C-ACoE-to-go δ̂ within each
    episode, bootstrapped from δ_ψ at truncations and at the rollout's end;
 4. the rollout's advantages become Â − λ·δ̂ (or norm(Â) − λ·norm(δ̂) with `normalize_terms`,
    λ ramped linearly from 0 over the first `lambda_warmup` fraction of training);
then the standard PPO update runs, and δ_ψ is fitted to δ̂ by MSE. With `smoothness_coef` > 0
the update adds the official code's SA-PPO-style term κ·KL(π(s) ‖ π(ŝ)), ŝ from an SGLD
maximization in a ball whose radius ramps from 0 over `smoothness_warmup` of training.

Everything beyond PPO draws from its own random generators and initializes its networks
under a forked RNG, so with λ = 0 the policy's parameters equal plain PPO's bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import PPO
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnvWrapper

from ..cacoe import (BeliefParams, DeltaNet, OnFeatures, RewardModel, belief_over_neighbourhood, delta_r,
                     delta_to_go, regress, td_targets, training_victim)
from ..errors import AcoeError
from ..threat import ThreatModel
from .ppo import PPOParams, build_ppo_kwargs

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


@dataclass
class A2BPPOParams(DeltaPPOParams):
    belief: str = "a2b"
    temperature: float = 1.0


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


class CACoEMixin:
    """The C-ACoE advantage correction over an SB3 on-policy algorithm (PPO, RecurrentPPO);
    `delta` holds the C-ACoE settings."""

    def __init__(self, *args, delta: DeltaPPOParams | None = None, **kwargs):
        self.delta = delta
        super().__init__(*args, **kwargs)

    # -- setup, saving ------------------------------------------------------------------
    def _setup_model(self) -> None:
        super()._setup_model()
        if self.delta is None:
            raise AcoeError("DeltaPPO needs its C-ACoE settings (delta=...)")
        obs_space, act_space = self.observation_space, self.action_space
        self._pixels = len(obs_space.shape) == 3
        in_dim = self.policy.features_dim if self._pixels else int(np.prod(obs_space.shape))
        self._n_actions = int(act_space.n) if isinstance(act_space, gym.spaces.Discrete) else None
        act_dim = self._n_actions or int(np.prod(act_space.shape))
        with torch.random.fork_rng():
            torch.manual_seed(int(self.seed or 0) + 7919)
            self.reward_model = RewardModel(in_dim, act_dim, self._n_actions, self.delta.reward_layers).to(self.device)
            self.delta_net = DeltaNet(in_dim, self.delta.delta_layers).to(self.device)
        self.reward_optimizer = torch.optim.Adam(self.reward_model.parameters(), lr=self.delta.reward_lr)
        self.delta_optimizer = torch.optim.Adam(self.delta_net.parameters(), lr=self.delta.delta_lr)
        self._aux_generator = torch.Generator().manual_seed(int(self.seed or 0) + 104729)
        self._reward_data: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        if self.env is not None and not isinstance(self.env, StepRecorder):
            self.env = StepRecorder(self.env)

    def _encode(self, obs: torch.Tensor) -> torch.Tensor:
        """Stored inputs → what r_φ and δ_ψ take: vectors as they are; pixels (uint8, SB3 layout)
        → the policy's detached CNN features ``[N, F]``."""
        if not self._pixels:
            return obs
        pol = self.policy
        with torch.no_grad():
            return pol.extract_features(obs.to(self.device).float(), pol.pi_features_extractor)

    def _stored(self, victim, x: torch.Tensor) -> torch.Tensor:
        """Policy inputs → the form kept for r_φ's buffer (pixels as uint8: 4× less memory)."""
        return (victim._sb3_obs(x)).round().to(torch.uint8) if self._pixels else x

    def _on_inputs(self, victim, net) -> torch.nn.Module:
        """`net` (over r_φ/δ_ψ inputs) as a function of policy inputs."""
        return OnFeatures(net, lambda x: self._encode(victim._sb3_obs(x)))

    def set_env(self, env, force_reset: bool = True) -> None:
        super().set_env(env if isinstance(env, StepRecorder) else StepRecorder(env), force_reset)

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["reward_model", "delta_net", "reward_optimizer",
                                                  "delta_optimizer", "_aux_generator", "_reward_data"]

    def _get_torch_save_params(self):
        state_dicts, other = super()._get_torch_save_params()
        return state_dicts + ["reward_model", "delta_net", "reward_optimizer", "delta_optimizer"], other

    # -- the C-ACoE step ------------------------------------------------------------------
    def collect_rollouts(self, env, callback, rollout_buffer, n_rollout_steps: int) -> bool:
        self.env.clear()
        return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)

    def current_lambda(self) -> float:
        d = self.delta
        if d.lambda_warmup <= 0:
            return d.robust_lambda
        done = 1.0 - self._current_progress_remaining
        return d.robust_lambda * min(1.0, done / d.lambda_warmup)

    def _fit_reward_model(self, x: torch.Tensor, a: torch.Tensor, r: torch.Tensor) -> float:
        """Regress r_φ on the rewards of a bounded buffer of past transitions (`x` stored form)."""
        self._reward_data.append((x, a, r))
        total = sum(len(t[0]) for t in self._reward_data)
        while total - len(self._reward_data[0][0]) >= self.delta.reward_buffer and len(self._reward_data) > 1:
            total -= len(self._reward_data.pop(0)[0])
        X, A, R = (torch.cat([t[i] for t in self._reward_data]) for i in range(3))
        batch = max(self.batch_size, 256)
        updates = self.delta.reward_epochs * max(len(x) // batch, 1)
        return regress(OnFeatures(self.reward_model, self._encode), self.reward_optimizer, (X, A),
                       R.float().to(self.device), updates, batch, self._aux_generator)

    def _fit_q_proxy(self, victim, x: torch.Tensor, a: torch.Tensor, r: torch.Tensor,
                     x_next: torch.Tensor, not_terminal: torch.Tensor) -> float:
        """Q^π on this rollout (on-policy): `reward_epochs` sweeps of expected-SARSA targets, each
        followed by one regression pass. Inputs in stored form, ``[N, ...]``."""
        q = OnFeatures(self.reward_model, self._encode)
        with torch.no_grad():
            nd = victim.dist(x_next.float() / 255.0 if self._pixels else x_next)
        probs = None if nd.is_gaussian else torch.softmax(nd.logits, -1)
        batch = max(self.batch_size, 256)
        loss = 0.0
        for _ in range(self.delta.reward_epochs):
            target = td_targets(q, r.to(self.device), x_next, nd.mean if nd.is_gaussian else None, probs,
                                not_terminal.to(self.device), self.gamma)
            loss = regress(q, self.reward_optimizer, (x, a), target, max(len(x) // batch, 1), batch,
                           self._aux_generator)
        return loss

    def _next_inputs(self, rec) -> np.ndarray:
        """The observation after each rollout step ``[T, E, *obs]``: the next one in the buffer,
        the truncated episode's own last one, or (at the rollout's end) PPO's `_last_obs`."""
        obs = self.rollout_buffer.observations
        nxt = np.concatenate([obs[1:], np.asarray(self._last_obs, dtype=obs.dtype)[None]], 0)
        for (t, i), o in rec.terminal.items():
            nxt[t, i] = o
        return nxt

    def _cacoe_advantages(self) -> None:
        t0 = time.perf_counter()
        d, buf, rec = self.delta, self.rollout_buffer, self.env
        T, E = buf.buffer_size, buf.n_envs
        shape = self.observation_space.shape
        victim = training_victim(self)
        x = victim.to_input(buf.observations.reshape(T * E, *shape))
        acts = torch.as_tensor(buf.actions.reshape(T * E, -1), device=self.device)
        if self._n_actions is not None:
            acts = acts.view(-1).long()
        rewards = torch.as_tensor(np.stack(rec.rewards)).view(T * E)
        done_np = np.stack(rec.dones)
        dones = torch.as_tensor(done_np, dtype=torch.float64)
        stored = self._stored(victim, x)
        if d.reward_estimator == "q_proxy":
            x_next = self._stored(victim, victim.to_input(self._next_inputs(rec).reshape(T * E, *shape)))
            not_terminal = torch.as_tensor(~(done_np & ~np.stack(rec.truncated))).view(T * E)
            reward_loss = self._fit_q_proxy(victim, stored, acts, rewards, x_next, not_terminal)
        else:
            reward_loss = self._fit_reward_model(stored, acts, rewards)

        pts, belief = self._beliefs(victim, x)
        dr = delta_r(self._on_inputs(victim, self.reward_model), x, acts, pts, belief.weights).view(T, E).cpu()

        delta_of = self._on_inputs(victim, self.delta_net)
        boot = torch.zeros(T, E, dtype=torch.float64)
        with torch.no_grad():
            if rec.terminal:
                keys = list(rec.terminal)
                term = victim.to_input(np.stack([rec.terminal[k] for k in keys]))
                vals = delta_of(term).double().cpu()
                for (t, i), v in zip(keys, vals):
                    boot[t, i] = v
            last = delta_of(victim.to_input(self._last_obs)).double().cpu()
            boot[T - 1] += (1.0 - dones[T - 1]) * last
        dhat = delta_to_go(dr, dones, boot, self.gamma)

        lam = self.current_lambda()
        adv = torch.as_tensor(buf.advantages, dtype=torch.float64)
        if d.normalize_terms:
            norm = lambda t: (t - t.mean()) / (t.std() + 1e-8)  # noqa: E731
            base, correction = norm(adv), lam * norm(dhat)
        else:
            base, correction = adv, lam * dhat
        buf.advantages = (base - correction).numpy().astype(np.float32)
        self._delta_targets = (stored, dhat.view(T * E).float().to(self.device))
        for key, value in {**{f"belief_{k}": v for k, v in belief.stats().items()},
                           "delta_r_mean": float(dr.mean()), "delta_r_abs": float(dr.abs().mean()),
                           "delta_hat_mean": float(dhat.mean()), "delta_hat_std": float(dhat.std()),
                           "advantage_std": float(adv.std()), "lambda": lam,
                           # how far the correction moves the advantages, in units of their spread
                           "correction_scale": float(correction.std() / (base.std() + 1e-12)),
                           "reward_loss": reward_loss}.items():
            self.logger.record(f"cacoe/{key}", value)
        self._cacoe_seconds = time.perf_counter() - t0

    def _beliefs(self, victim, x: torch.Tensor):
        """(neighbourhood ``[N, n, *obs]``, Belief) for the rollout's inputs `x` ``[N, *obs]``."""
        return belief_over_neighbourhood(victim, x, self.delta, self._aux_generator)

    def _ramp(self, warmup: float) -> float:
        if warmup <= 0:
            return 1.0
        return min(1.0, (1.0 - self._current_progress_remaining) / warmup)

    def smoothness_loss(self, victim, obs: torch.Tensor) -> torch.Tensor:
        """κ-free SA-PPO-style term: KL(π(s) ‖ π(ŝ)), ŝ from an SGLD maximization in the ball."""
        from ..attacks.gradient import signed_ascent
        from ..victim import kl

        d = self.delta
        eps = d.smoothness_eps * self._ramp(d.smoothness_warmup)
        x = victim.to_input(obs) if obs.dtype == torch.uint8 else obs
        if eps <= 0:
            return torch.zeros((), device=x.device)
        threat = ThreatModel(eps, low=victim.low, high=victim.high)
        with torch.no_grad():
            clean = victim.dist(x)
        x_hat = signed_ascent(lambda v: kl(clean, victim.dist(v)), x, threat, d.smoothness_steps,
                              eps / max(d.smoothness_steps, 1), self._aux_generator, noise=1.0)
        return kl(victim.dist(x), victim.dist(x_hat.detach())).mean()

    def _train_with_smoothness(self) -> None:
        """The PPO-clip update with the smoothness term added to each minibatch's loss."""
        victim = training_victim(self)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip = self.clip_range(self._current_progress_remaining)
        discrete = isinstance(self.action_space, gym.spaces.Discrete)
        logs: dict[str, list[float]] = {"pg": [], "vf": [], "ent": [], "smooth": [], "clipfrac": []}
        for _ in range(self.n_epochs):
            for batch in self.rollout_buffer.get(self.batch_size):
                actions = batch.actions.long().flatten() if discrete else batch.actions
                values, log_prob, entropy = self.policy.evaluate_actions(batch.observations, actions)
                adv = batch.advantages
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = torch.exp(log_prob - batch.old_log_prob)
                pg = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
                vf = F.mse_loss(batch.returns, values.flatten())
                ent = -torch.mean(entropy) if entropy is not None else torch.mean(log_prob)
                smooth = self.smoothness_loss(victim, batch.observations)
                loss = pg + self.ent_coef * ent + self.vf_coef * vf + self.delta.smoothness_coef * smooth
                self.policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                for k, v in (("pg", pg), ("vf", vf), ("ent", ent), ("smooth", smooth)):
                    logs[k].append(float(v.detach()))
                logs["clipfrac"].append(float((torch.abs(ratio - 1) > clip).float().mean()))
            self._n_updates += 1
        self.logger.record("train/policy_gradient_loss", np.mean(logs["pg"]))
        self.logger.record("train/value_loss", np.mean(logs["vf"]))
        self.logger.record("train/entropy_loss", np.mean(logs["ent"]))
        self.logger.record("train/clip_fraction", np.mean(logs["clipfrac"]))
        self.logger.record("train/explained_variance", explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()))
        self.logger.record("cacoe/smoothness_loss", np.mean(logs["smooth"]))

    def train(self) -> None:
        self._cacoe_advantages()
        if self.delta.smoothness_coef > 0:
            self._train_with_smoothness()
        else:
            super().train()  # exactly SB3's PPO update
        t0 = time.perf_counter()
        x, target = self._delta_targets
        batch = max(self.batch_size, 256)  # small MLP regression: larger minibatches, fewer steps
        loss = regress(OnFeatures(self.delta_net, self._encode), self.delta_optimizer, (x,), target,
                       self.n_epochs * max(len(target) // batch, 1), batch, self._aux_generator)
        self.logger.record("cacoe/delta_loss", loss)
        # wall time of what δ-PPO adds to the iteration (not the smoothness term's share of the update)
        self.logger.record("cacoe/seconds", self._cacoe_seconds + time.perf_counter() - t0)


class DeltaPPO(CACoEMixin, PPO):
    """SB3 PPO with the C-ACoE advantage correction; `delta` holds the C-ACoE settings."""


def build_delta_ppo(cfg, venv, device: str, tensorboard_log: str | None):
    """A fresh DeltaPPO for the resolved TrainConfig `cfg` on `venv`."""
    hp: DeltaPPOParams = cfg.hp
    kwargs = build_ppo_kwargs(cfg, tensorboard_log, device)
    return DeltaPPO(kwargs.pop("policy"), venv, delta=hp, **kwargs)
