"""δ-DQN (`alg:a3b-dqn`): DQN that acts on argmax_a Q(s, a) − λ·δ(s, a).

Networks: SB3's Q_θ and target; δ_w(s, ·) (an MLP head on the Q-network's features, detached,
so it never trains the CNN) and its target; the reward model r_φ on the same features. After
each SB3 Q update, a fraction `belief_fraction` of the gradient steps also updates r_φ and δ_w
on a replay minibatch:

  beliefs over N(s_o) with π = softmax(Q) (A2B or A3B), δ_R = r_φ(s_o, a) − Σ_k b_k r_φ(s_k, a),
  δ target  δ_R + γ·(1 − done)·min_a' δ⁻(s', a')            (``delta_target=min``, `prop:bellman`)
        or  δ_R + γ·(1 − done)·δ⁻(s', argmax(Q − λδ)(s'))    (``delta_target=policy``),
  Huber loss on δ_w(s_o, a).

The Q target is SB3's r + γ·max_a' Q⁻(s', a') (the paper's min there is a typo). The δ step
samples with its own generator and its networks are initialized under a forked RNG, so with
λ = 0 the Q-network equals plain DQN's bit for bit. Cost knobs for pixel inputs:
`neighbours`, `pgd_steps`, `belief_fraction`.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.torch_layers import NatureCNN
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.dqn.policies import DQNPolicy

from ...core.errors import AcoeError
from ..base import Part, TransitionExtras
from ..dqn import DQNParams
from ..registry import method
from .blocks import BeliefParams, OnFeatures, RewardModel, belief_over_neighbourhood, delta_r, mlp, training_victim


@dataclass
class DeltaDQNParams(BeliefParams, DQNParams):
    """DQN hyperparameters plus the C-ACoE ones (`BeliefParams`; ε in policy-input units)."""

    belief_fraction: float = field(
        default=1.0, metadata={"help": "fraction of gradient steps that update δ (cost knob)"}
    )
    delta_target: str = field(default="min", metadata={"help": "min (paper) | policy (δ⁻ at argmax(Q − λδ))"})
    delta_r_at: str = field(
        default="acting",
        metadata={
            "help": "acting (paper: δ_R stored with each transition, from the Q and r_φ it was collected under) | "
            "replay (recomputed with today's Q and r_φ on every replayed minibatch)"
        },
    )

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)
        self.validate_belief()
        if self.dueling:
            raise AcoeError("δ-DQN's Q − λδ networks are not dueling: leave dueling off")
        if self.delta_target not in ("min", "policy"):
            raise AcoeError(f"unknown delta_target '{self.delta_target}' (use min or policy)")
        if self.delta_r_at not in ("acting", "replay"):
            raise AcoeError(f"unknown delta_r_at '{self.delta_r_at}' (use acting or replay)")
        if not 0 < self.belief_fraction <= 1:
            raise AcoeError(f"belief_fraction must be in (0, 1], got {self.belief_fraction}")


class DeltaDQNPolicy(DQNPolicy):
    """DQN policy with a δ head; acts (and is attacked) on Q − λδ."""

    #: how `acoe certify` bounds this acting rule (`evaluation.certify.declared_rule`)
    certification_rule = "q-lambda-delta"

    def __init__(self, *args, robust_lambda: float = 0.2, delta_layers: Sequence[int] = (64, 64), **kwargs):
        self.robust_lambda = robust_lambda
        self.delta_layers = list(delta_layers)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        with torch.random.fork_rng():
            torch.manual_seed(7919)
            self.delta_net = mlp(
                self.q_net.features_dim, int(cast(spaces.Discrete, self.action_space).n), self.delta_layers
            ).to(self.device)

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


class DeltaDQNPart(Part):
    """δ-DQN's part on `RobustDQN`: r_φ, δ_R per transition, the δ-network's TD update."""

    prefix = "cacoe"

    def setup(self, algo) -> None:
        d, pol = self.hp, algo.policy
        n_actions = int(algo.action_space.n)
        with algo.part_rng(104729):
            self.reward_model = RewardModel(pol.q_net.features_dim, n_actions, n_actions, d.reward_layers).to(
                algo.device
            )
        self.delta_target = copy.deepcopy(pol.delta_net)
        self.delta_optimizer = torch.optim.Adam(pol.delta_net.parameters(), lr=d.delta_lr)
        self.reward_optimizer = torch.optim.Adam(self.reward_model.parameters(), lr=d.reward_lr)
        self.np_rng = np.random.default_rng(int(algo.seed or 0) + 15485863)
        self.gen = torch.Generator().manual_seed(int(algo.seed or 0) + 32452843)
        self.credit = 0.0
        acting = getattr(d, "delta_r_at", "replay") == "acting"  # models saved before the option: replay
        self.extras = TransitionExtras.like(algo.replay_buffer, {"delta_r": ()}) if acting else None
        self.pending_stats: list[dict[str, float]] = []

    def modules(self) -> dict:
        return {
            "reward_model": self.reward_model,
            "delta_target": self.delta_target,
            "delta_optimizer": self.delta_optimizer,
            "reward_optimizer": self.reward_optimizer,
        }

    def on_step(self, algo) -> None:
        if algo._n_calls % max(algo.target_update_interval // algo.n_envs, 1) == 0:
            polyak_update(algo.policy.delta_net.parameters(), self.delta_target.parameters(), algo.tau)

    # -- δ_R --------------------------------------------------------------------------------
    def delta_r(self, algo, obs: torch.Tensor, acts: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """δ_R ``[N]`` of SB3-form observations `obs` and actions `acts` ``[N]`` under the current
        Q (beliefs with π = softmax Q) and r_φ; with the beliefs' statistics."""
        pol = algo.policy
        victim = training_victim(algo, decision=False)
        x = victim.to_input(obs)
        pts, belief = belief_over_neighbourhood(victim, x, self.hp, self.gen)
        feats = lambda p: pol.features(victim._sb3_obs(p))  # noqa: E731
        dr = delta_r(OnFeatures(self.reward_model, feats), x, acts, pts, belief.weights).float()
        return dr, {f"belief_{k}": v for k, v in belief.stats().items()}

    def after_collect(self, algo) -> None:
        """Acting-time δ_R (the paper's Algorithm 3): Q and r_φ are unchanged since the last
        training call, so the δ_R of every transition stored since then is computed here in one
        batch — the numbers acting would have produced, without a belief per env step."""
        if self.extras is None:
            return
        rb = algo.replay_buffer
        pos = self.extras.pending(rb)
        if len(pos) == 0:
            return
        obs = rb._normalize_obs(rb.observations[pos].reshape(-1, *rb.obs_shape), algo._vec_normalize_env)
        acts = torch.as_tensor(rb.actions[pos].reshape(-1), device=algo.device).long()
        dr, stats = self.delta_r(algo, rb.to_torch(obs), acts)
        self.extras.arrays["delta_r"][pos] = dr.detach().cpu().numpy().reshape(len(pos), rb.n_envs)
        self.extras.mark_done(rb)
        self.pending_stats.append(stats)

    # -- the δ update -------------------------------------------------------------------------
    def after_update(self, algo) -> None:
        self.credit += self.hp.belief_fraction * algo.last_gradient_steps
        n = int(self.credit)
        self.credit -= n
        stats = [self.update(algo, algo.batch_size) for _ in range(n)]
        algo.policy.set_training_mode(False)
        stats += self.pending_stats
        self.pending_stats = []
        keys = sorted({k for s in stats for k in s})
        for key in keys:
            self.record(algo, key, float(np.mean([s[key] for s in stats if key in s])))

    def sample(self, algo, batch_size: int):
        """A replay minibatch drawn with δ-DQN's own generator (SB3's sampler uses the global one):
        (samples, buffer positions ``[B]``, env indices ``[B]``)."""
        from stable_baselines3.common.type_aliases import ReplayBufferSamples

        rb, env = algo.replay_buffer, algo._vec_normalize_env
        upper = rb.buffer_size if rb.full else rb.pos
        i = self.np_rng.integers(0, upper, size=batch_size)
        e = self.np_rng.integers(0, rb.n_envs, size=batch_size)
        nxt = rb.observations[(i + 1) % rb.buffer_size, e] if rb.optimize_memory_usage else rb.next_observations[i, e]
        dones = rb.dones[i, e] * (1 - rb.timeouts[i, e])
        parts = (
            rb._normalize_obs(rb.observations[i, e], env),
            rb.actions[i, e],
            rb._normalize_obs(nxt, env),
            dones.reshape(-1, 1),
            rb._normalize_reward(rb.rewards[i, e].reshape(-1, 1), env),
        )
        return ReplayBufferSamples(*(rb.to_torch(p) for p in parts)), i, e

    def update(self, algo, batch_size: int) -> dict[str, float]:
        d, pol = self.hp, algo.policy
        data, i, e = self.sample(algo, batch_size)
        acts = data.actions.long().flatten()
        # reward model on this minibatch (online regression)
        r_loss = F.mse_loss(self.reward_model(pol.features(data.observations), acts), data.rewards.flatten())
        self.reward_optimizer.zero_grad()
        r_loss.backward()
        self.reward_optimizer.step()
        stats: dict[str, float] = {}
        if self.extras is not None:
            dr = torch.as_tensor(self.extras.arrays["delta_r"][i, e], device=algo.device)
        else:  # replay-time δ_R: recomputed with today's Q and r_φ on every minibatch
            dr, stats = self.delta_r(algo, data.observations, acts)
        with torch.no_grad():
            next_delta = self.delta_target(pol.features(data.next_observations))
            if d.delta_target == "min":
                nd = next_delta.min(-1).values
            else:
                best = (
                    pol.q_net(data.next_observations) - pol.robust_lambda * pol.delta(data.next_observations)
                ).argmax(-1)
                nd = next_delta.gather(1, best.view(-1, 1)).squeeze(1)
            target = dr + (1 - data.dones.flatten()) * algo.gamma * nd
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
        return {
            **stats,
            "delta_r_mean": float(dr.mean()),
            "delta_r_abs": float(dr.abs().mean()),
            "decision_changed": float(changed.float().mean()),
            "delta_loss": float(loss.detach()),
            "reward_loss": float(r_loss.detach()),
        }


def delta_dqn_parts(hp) -> tuple:
    return (DeltaDQNPart,)


def delta_dqn_policy(cfg, kwargs: dict) -> None:
    """δ-DQN acts on Q − λδ: its own policy classes, with λ and the δ head's sizes."""
    hp = cfg.hp
    kwargs["policy"] = DeltaCnnPolicy if kwargs["policy"] == "CnnPolicy" else DeltaDQNPolicy
    kwargs["policy_kwargs"].update(robust_lambda=hp.robust_lambda, delta_layers=list(hp.delta_layers))


@method(
    "a2b-dqn",
    base="dqn",
    label="A2B-DQN",
    summary="δ-DQN with A2B beliefs (C-ACoE)",
    parts=delta_dqn_parts,
    preset="delta-dqn",
    cost=2.0,
    log_prefix="cacoe",
    customize=delta_dqn_policy,
)
@dataclass
class A2BDQNParams(DeltaDQNParams):
    belief: str = "a2b"
    temperature: float = 1.0


@method(
    "a3b-dqn",
    base="dqn",
    label="A3B-DQN",
    summary="δ-DQN with A3B beliefs (C-ACoE)",
    parts=delta_dqn_parts,
    preset="delta-dqn",
    cost=3.6,
    log_prefix="cacoe",
    customize=delta_dqn_policy,
)
@dataclass
class A3BDQNParams(DeltaDQNParams):
    belief: str = "a3b"
