"""CARRL (Everett, Lütjens & How, IEEE TNNLS 2022): act on certified lower bounds, at decision time.

A trained network is left unchanged; the robust action at an observation s is
argmax_a Q_L(s, a), Q_L a certified lower bound of Q(ŝ, a) over ŝ ∈ B∞(s, ε_rob) (`carrl_eps`,
policy-input units). CARRL bounds Q with a linear (CROWN/Fast-Lin-style) relaxation: here
CROWN-IBP (`carrl_bound`, the default; never looser than IBP) or IBP. At ε_rob 0 the rule is the
network's own argmax.

* ``carrl`` (DQN): Q_L of the Q-network. Training is the plain DQN of the run's settings: the
  certified rule is the *deterministic* action (evaluation, attacks, `acoe certify`), while SB3's
  rollout collection (``deterministic=False``) keeps acting ε-greedily on Q. `acoe train --algo
  carrl --from RUN` wraps an already trained DQN run instead of training one.
* ``carrl-ppo`` (ours): CARRL's use on PPO-based tables is not stated by any source; here the
  deterministic action is the argmax of the lower bounds of the categorical policy's logits over
  the ball (at ε_rob 0 exactly PPO's greedy action); training is plain PPO.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import NatureCNN
from stable_baselines3.dqn.policies import DQNPolicy

from .. import bounds
from ..core.errors import AcoeError
from .dqn import DQNParams
from .ppo import PPOParams
from .registry import method

if TYPE_CHECKING:
    from stable_baselines3.common.policies import BasePolicy

    # the rule is mixed into SB3 policies only: the type check sees their attributes
    _PolicyBase = BasePolicy
else:
    _PolicyBase = object

BOUNDS = ("crown-ibp", "ibp")


class _CertifiedRule(_PolicyBase):
    """Mixin for SB3 policies: `action_scores(obs)` ``[N, A]`` are certified lower bounds of the
    network's action scores over the ε_rob ball around SB3 network inputs `obs`; the
    deterministic action is their argmax (a sampled one, as in rollouts, is the network's own)."""

    #: how `acoe certify` bounds this acting rule (`evaluation.certify.declared_rule`)
    certification_rule = "carrl"

    def __init__(self, *args, carrl_eps: float = 0.0, carrl_bound: str = "crown-ibp", **kwargs):
        self.carrl_eps, self.carrl_bound = float(carrl_eps), carrl_bound
        super().__init__(*args, **kwargs)

    def _plain_scores(self, obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _lower(self, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _ball(self, obs: torch.Tensor):
        obs = obs.float() if not obs.is_floating_point() else obs
        if is_image_space(self.observation_space) and self.normalize_images:  # [0, 1] policy units
            r = self.carrl_eps * 255.0
            return (obs - r).clamp(0.0, 255.0), (obs + r).clamp(0.0, 255.0)
        return obs - self.carrl_eps, obs + self.carrl_eps

    def action_scores(self, obs: torch.Tensor) -> torch.Tensor:
        if self.carrl_eps <= 0:
            return self._plain_scores(obs)
        return self._lower(*self._ball(obs))

    def _predict(self, obs, deterministic: bool = True) -> torch.Tensor:
        if not deterministic:  # SB3's rollout collection: the trained network's own rule
            # the SB3 policy this is mixed into has a _predict of its own (BasePolicy's is abstract)
            return super()._predict(obs, deterministic)  # type: ignore[safe-super]
        return self.action_scores(obs).argmax(dim=1).reshape(-1)

    def _get_constructor_parameters(self):
        data = super()._get_constructor_parameters()
        data.update(carrl_eps=self.carrl_eps, carrl_bound=self.carrl_bound)
        return data


class CertifiedDQNPolicy(_CertifiedRule, DQNPolicy):
    """DQN policy whose deterministic action is argmax of Q's certified lower bounds (CARRL)."""

    def _plain_scores(self, obs):
        return self.q_net(obs)

    def _lower(self, lo, hi):

        return bounds.q_bounds(self.q_net, lo, hi, method=self.carrl_bound)[0]


class CertifiedCnnDQNPolicy(CertifiedDQNPolicy):
    """`CertifiedDQNPolicy` on the Nature CNN (pixels)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("features_extractor_class", NatureCNN)
        super().__init__(*args, **kwargs)


class CertifiedActorCriticPolicy(_CertifiedRule, ActorCriticPolicy):
    """Categorical actor-critic policy whose deterministic action is argmax of the logits'
    certified lower bounds (CARRL on PPO, ours)."""

    def _plain_scores(self, obs):
        latent = self.mlp_extractor.forward_actor(self.extract_features(obs, self.pi_features_extractor))
        return self.action_net(latent)

    def _lower(self, lo, hi):

        return bounds.policy_output_bounds(self, lo, hi, method=self.carrl_bound)[0]


class CertifiedActorCriticCnnPolicy(CertifiedActorCriticPolicy):
    """`CertifiedActorCriticPolicy` on the Nature CNN (pixels)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("features_extractor_class", NatureCNN)
        super().__init__(*args, **kwargs)


@dataclass
class CARRLSettings:
    """CARRL's defender radius (policy-input units) and bound, mixed into a base's settings."""

    carrl_eps: float = field(
        default=0.05, metadata={"help": "ε_rob: the defender's assumed radius (policy-input units)"}
    )
    carrl_bound: str = field(default="crown-ibp", metadata={"help": "certified lower bounds: crown-ibp | ibp"})

    def validate(self, n_envs: int) -> None:
        super().validate(n_envs)  # type: ignore[misc]  # a mixin: chains to the params class it precedes
        if not self.carrl_eps >= 0:
            raise AcoeError(f"carrl_eps must be non-negative, got {self.carrl_eps}")
        if self.carrl_bound not in BOUNDS:
            raise AcoeError(f"unknown carrl_bound '{self.carrl_bound}' (use {', '.join(BOUNDS)})")


def carrl_dqn_policy(cfg, kwargs: dict) -> None:
    hp = cfg.hp
    if hp.dueling:
        raise AcoeError("carrl wraps a plain (non-dueling) DQN: leave dueling off")
    kwargs["policy"] = CertifiedCnnDQNPolicy if kwargs["policy"] == "CnnPolicy" else CertifiedDQNPolicy
    kwargs["policy_kwargs"].update(carrl_eps=hp.carrl_eps, carrl_bound=hp.carrl_bound)


def carrl_ppo_policy(cfg, kwargs: dict) -> None:
    hp = cfg.hp
    kwargs["policy"] = CertifiedActorCriticCnnPolicy if kwargs["policy"] == "CnnPolicy" else CertifiedActorCriticPolicy
    kwargs["policy_kwargs"].update(carrl_eps=hp.carrl_eps, carrl_bound=hp.carrl_bound)


@method(
    "carrl",
    base="dqn",
    label="CARRL",
    summary="DQN acting on certified lower bounds of Q over the ε_rob ball "
    "(decision time; --from RUN wraps a trained DQN)",
    parts=lambda hp: (),
    preset="carrl",
    cost=1.0,
    customize=carrl_dqn_policy,
    wraps=("dqn",),
)
@dataclass
class CARRLParams(CARRLSettings, DQNParams):
    """DQN settings plus CARRL's defender radius and bound."""


@method(
    "carrl-ppo",
    base="ppo",
    label="CARRL (PPO, ours)",
    summary="PPO acting on certified lower bounds of its "
    "logits over the ε_rob ball (ours: no source defines CARRL on PPO)",
    parts=lambda hp: (),
    preset="carrl-ppo",
    cost=1.0,
    action_spaces=("Discrete",),
    customize=carrl_ppo_policy,
    wraps=("ppo",),
)
@dataclass
class CARRLPPOParams(CARRLSettings, PPOParams):
    """PPO settings plus CARRL's defender radius and bound."""
