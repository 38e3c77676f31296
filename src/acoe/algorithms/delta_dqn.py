"""δ-DQN (the paper's appendix algorithm): DQN that acts on argmax_a Q(s, a) − λ·δ(s, a).

Networks: SB3's Q_θ and target; δ_w(s, ·) (an MLP head on the Q-network's features, detached,
so it never trains the CNN) and its target; the reward model r_φ on the same features. After
each SB3 Q update, a fraction `belief_fraction` of the gradient steps also updates r_φ and δ_w
on a replay minibatch:

  beliefs over N(s_o) with π = softmax(Q) (A2B or A3B), δ_R = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a),
  δ target  δ_R + γ·(1 − done)·min_a' δ⁻(s', a')            (``delta_target=min``, the paper)
        or  δ_R + γ·(1 − done)·δ⁻(s', argmax(Q − λδ)(s'))    (``delta_target=policy``),
  Huber loss on δ_w(s_o, a).

The Q target is SB3's r + γ·max_a' Q⁻(s', a') (the paper's min there is a typo). The δ step
samples with its own generator and its networks are initialized under a forked RNG, so with
λ = 0 the Q-network equals plain DQN's bit for bit. Cost knobs for pixel inputs:
`neighbours`, `pgd_steps`, `belief_fraction`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.torch_layers import NatureCNN
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.dqn.policies import DQNPolicy

from ..cacoe import BeliefParams, OnFeatures, RewardModel, belief_over_neighbourhood, delta_r, mlp, training_victim
from ..errors import AcoeError
from .dqn import DQNParams, dqn_kwargs


@dataclass
class DeltaDQNParams(BeliefParams, DQNParams):
    """DQN hyperparameters plus the C-ACoE ones (`BeliefParams`; ε in policy-input units)."""

    belief_fraction: float = field(default=1.0, metadata={"help": "fraction of gradient steps that update δ (cost knob)"})
    delta_target: str = field(default="min", metadata={"help": "min (paper) | policy (δ⁻ at argmax(Q − λδ))"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        self.validate_belief()
        if self.delta_target not in ("min", "policy"):
            raise AcoeError(f"unknown delta_target '{self.delta_target}' (use min or policy)")
        if not 0 < self.belief_fraction <= 1:
            raise AcoeError(f"belief_fraction must be in (0, 1], got {self.belief_fraction}")


@dataclass
class A2BDQNParams(DeltaDQNParams):
    belief: str = "a2b"
    temperature: float = 1.0


@dataclass
class A3BDQNParams(DeltaDQNParams):
    belief: str = "a3b"


class DeltaDQNPolicy(DQNPolicy):
    """DQN policy with a δ head; acts (and is attacked) on Q − λδ."""

    def __init__(self, *args, robust_lambda: float = 0.2, delta_layers: list[int] = (64, 64), **kwargs):
        self.robust_lambda = robust_lambda
        self.delta_layers = list(delta_layers)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        with torch.random.fork_rng():
            torch.manual_seed(7919)
            self.delta_net = mlp(self.q_net.features_dim, int(self.action_space.n), self.delta_layers).to(self.device)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """The Q-network's features of (SB3-scaled) observations, detached ``[N, F]``."""
        return self.q_net.extract_features(obs, self.q_net.features_extractor).detach()

    def delta(self, obs: torch.Tensor) -> torch.Tensor:
        return self.delta_net(self.features(obs))

    def action_scores(self, obs: torch.Tensor) -> torch.Tensor:
        """Q(s, ·) − λ·δ(s, ·) ``[N, A]``: what the agent maximizes."""
        return self.q_net(obs) - self.robust_lambda * self.delta(obs)

    def _predict(self, obs, deterministic: bool = True) -> torch.Tensor:
        return self.action_scores(obs).argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self):
        data = super()._get_constructor_parameters()
        data.update(robust_lambda=self.robust_lambda, delta_layers=self.delta_layers)
        return data


class DeltaCnnPolicy(DeltaDQNPolicy):
    def __init__(self, *args, features_extractor_class=NatureCNN, **kwargs):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class DeltaDQN(DQN):
    """SB3 DQN with the δ-network, reward model and beliefs of δ-DQN; `delta` holds the settings."""

    policy_aliases = {"MlpPolicy": DeltaDQNPolicy, "CnnPolicy": DeltaCnnPolicy}

    def __init__(self, *args, delta: DeltaDQNParams | None = None, **kwargs):
        self.delta = delta
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.delta is None:
            raise AcoeError("DeltaDQN needs its C-ACoE settings (delta=...)")
        n_actions = int(self.action_space.n)
        with torch.random.fork_rng():
            torch.manual_seed(int(self.seed or 0) + 104729)
            self.reward_model = RewardModel(self.policy.q_net.features_dim, n_actions, n_actions,
                                            self.delta.reward_layers).to(self.device)
        self.delta_target = copy.deepcopy(self.policy.delta_net)
        self.delta_optimizer = torch.optim.Adam(self.policy.delta_net.parameters(), lr=self.delta.delta_lr)
        self.reward_optimizer = torch.optim.Adam(self.reward_model.parameters(), lr=self.delta.reward_lr)
        self._np_rng = np.random.default_rng(int(self.seed or 0) + 15485863)
        self._aux_generator = torch.Generator().manual_seed(int(self.seed or 0) + 32452843)
        self._belief_credit = 0.0

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["reward_model", "delta_target", "delta_optimizer",
                                                  "reward_optimizer", "_np_rng", "_aux_generator"]

    def _get_torch_save_params(self):
        state_dicts, other = super()._get_torch_save_params()
        return state_dicts + ["reward_model", "delta_target", "delta_optimizer", "reward_optimizer"], other

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        super().train(gradient_steps, batch_size)
        self._belief_credit += self.delta.belief_fraction * gradient_steps
        n = int(self._belief_credit)
        self._belief_credit -= n
        stats = [self._delta_update(batch_size) for _ in range(n)]
        self.policy.set_training_mode(False)
        if stats:
            for key in stats[0]:
                self.logger.record(f"cacoe/{key}", float(np.mean([s[key] for s in stats])))

    def _sample(self, batch_size: int):
        """A replay minibatch drawn with δ-DQN's own generator (SB3's sampler uses the global one)."""
        from stable_baselines3.common.type_aliases import ReplayBufferSamples

        rb, env = self.replay_buffer, self._vec_normalize_env
        upper = rb.buffer_size if rb.full else rb.pos
        i = self._np_rng.integers(0, upper, size=batch_size)
        e = self._np_rng.integers(0, rb.n_envs, size=batch_size)
        nxt = rb.observations[(i + 1) % rb.buffer_size, e] if rb.optimize_memory_usage else rb.next_observations[i, e]
        dones = rb.dones[i, e] * (1 - rb.timeouts[i, e])
        parts = (rb._normalize_obs(rb.observations[i, e], env), rb.actions[i, e], rb._normalize_obs(nxt, env),
                 dones.reshape(-1, 1), rb._normalize_reward(rb.rewards[i, e].reshape(-1, 1), env))
        return ReplayBufferSamples(*(rb.to_torch(p) for p in parts))

    def _delta_update(self, batch_size: int) -> dict[str, float]:
        d, pol = self.delta, self.policy
        data = self._sample(batch_size)
        acts = data.actions.long().flatten()
        victim = training_victim(self, decision=False)  # π = softmax(Q) for the beliefs
        x = victim.to_input(data.observations)
        sb3 = victim._sb3_obs
        # reward model on this minibatch (online regression)
        r_loss = F.mse_loss(self.reward_model(pol.features(data.observations), acts), data.rewards.flatten())
        self.reward_optimizer.zero_grad()
        r_loss.backward()
        self.reward_optimizer.step()

        pts, belief = belief_over_neighbourhood(victim, x, d, self._aux_generator)
        feats = lambda p: pol.features(sb3(p))  # noqa: E731
        dr = delta_r(OnFeatures(self.reward_model, feats), x, acts, pts, belief.weights).float()
        with torch.no_grad():
            next_delta = self.delta_target(pol.features(data.next_observations))
            if d.delta_target == "min":
                nd = next_delta.min(-1).values
            else:
                best = (pol.q_net(data.next_observations) - pol.robust_lambda * pol.delta(data.next_observations)).argmax(-1)
                nd = next_delta.gather(1, best.view(-1, 1)).squeeze(1)
            target = dr + (1 - data.dones.flatten()) * self.gamma * nd
        pred = pol.delta_net(pol.features(data.observations)).gather(1, acts.view(-1, 1)).squeeze(1)
        loss = F.smooth_l1_loss(pred, target)
        self.delta_optimizer.zero_grad()
        loss.backward()
        self.delta_optimizer.step()
        # SB3 clips the gradient norm over all policy parameters: leave no δ gradients behind
        self.delta_optimizer.zero_grad(set_to_none=True)
        with torch.no_grad():  # does λ·δ change any decision? (argmax Q − λδ against argmax Q)
            q = pol.q_net(data.observations)
            changed = (q - pol.robust_lambda * pol.delta(data.observations)).argmax(-1) != q.argmax(-1)
        return {**{f"belief_{k}": v for k, v in belief.stats().items()}, "delta_r_mean": float(dr.mean()),
                "delta_r_abs": float(dr.abs().mean()), "decision_changed": float(changed.float().mean()),
                "delta_loss": float(loss.detach()), "reward_loss": float(r_loss.detach())}

    def _on_step(self) -> None:
        super()._on_step()
        if self._n_calls % max(self.target_update_interval // self.n_envs, 1) == 0:
            polyak_update(self.policy.delta_net.parameters(), self.delta_target.parameters(), self.tau)


def build_delta_dqn(cfg, venv, device: str, tensorboard_log: str | None):
    """A fresh DeltaDQN for the resolved TrainConfig `cfg` on `venv`."""
    hp: DeltaDQNParams = cfg.hp
    kwargs = dqn_kwargs(cfg, tensorboard_log, device)
    kwargs["policy_kwargs"].update(robust_lambda=hp.robust_lambda, delta_layers=list(hp.delta_layers))
    return DeltaDQN(kwargs.pop("policy"), venv, delta=hp, **kwargs)
