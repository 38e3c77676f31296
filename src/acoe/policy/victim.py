"""A differentiable view of any trained policy, in policy-input space: what attacks talk to.

The policy input ``x`` is a float tensor ``[B, *obs_shape]``: the (normalized) observation for
vector envs, pixels scaled to [0, 1] for Atari. `Victim` exposes the action distribution
`dist(x)`, the critic `value(x)` (PPO) or Q-values `q(x)` (DQN), and the deterministic
action `act(x)` — the same action `model.predict` takes on the unperturbed observation.

Policies that need another view register an adapter class (`register_adapter`): SB3's SAC, TD3
and DDPG here (`ActorQVictim`), LSTM policies in `acoe.policy.recurrent` (`RecurrentVictim`, which
builds on this module; this module never imports it).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ..core.errors import AcoeError
from .distributions import ActionDist, kl  # noqa: F401  (kl: re-exported from its home, acoe.policy.distributions)
from .inputs import PolicyInput
from .mlp_backprop import MLPHead
from .threat import ThreatModel


class Victim:
    """Adapter over an SB3 PPO (Gaussian or categorical) or DQN policy.

    `kind` is ``gaussian``, ``categorical`` or ``q``. For a Q-policy, `dist` is softmax(Q).
    `input` (a `PolicyInput`) describes what the policy reads: pixels or a vector, its bounds and
    the raw-unit scale; without one it is built from `pixels`, `low` and `high` (no raw scale).
    """

    recurrent = False

    def __init__(
        self,
        model,
        input: PolicyInput | None = None,
        decision: bool = True,
        *,
        pixels: bool = False,
        low=None,
        high=None,
    ):
        self.model = model
        self.decision = decision  # Q-policies: use the acting scores (δ-DQN's Q − λδ) where present
        if input is None:
            input = PolicyInput(tuple(model.observation_space.shape), pixels=bool(pixels), low=low, high=high)
        self.input = input
        self.uid: str | None = None  # the run this policy comes from (learned adversaries check it)
        self.policy = model.policy
        self.policy.set_training_mode(False)
        self.device = model.device
        space = model.action_space
        self.action_space = space
        if hasattr(self.policy, "q_net"):
            self.kind = "q"
        elif isinstance(space, gym.spaces.Box):
            if getattr(self.policy, "use_sde", False):
                raise AcoeError("policies trained with gSDE are not supported as victims")
            self.kind = "gaussian"
        elif isinstance(space, gym.spaces.Discrete):
            self.kind = "categorical"
        else:
            raise AcoeError(f"unsupported action space {space}")
        if isinstance(space, gym.spaces.Box):
            self._a_low = torch.as_tensor(space.low, device=self.device)
            self._a_high = torch.as_tensor(space.high, device=self.device)

    # -- the policy input (see `PolicyInput`) --------------------------------------------
    @property
    def pixels(self) -> bool:
        return self.input.pixels

    @property
    def low(self) -> Any:
        return self.input.low

    @property
    def high(self) -> Any:
        return self.input.high

    @property
    def raw_scale(self) -> Any:
        """Policy-input units per raw observation unit (`PolicyInput.raw_scale`; None: the same)."""
        return self.input.raw_scale

    @raw_scale.setter
    def raw_scale(self, value: Any) -> None:
        self.input = replace(self.input, raw_scale=value)

    def threat(self, eps: float, units: str = "policy", dims: Any = None, eps_dim: Any = None) -> ThreatModel:
        """The `ThreatModel` at radius `eps` in `units` (``policy`` | ``raw``, see `threat.make_threat`)
        inside this victim's input bounds (`PolicyInput.threat`; `dims`/`eps_dim`: a partial threat)."""
        return self.input.threat(eps, units, dims, eps_dim)

    # -- conversions --------------------------------------------------------------------
    def to_input(self, obs: np.ndarray) -> torch.Tensor:
        """Env observations ``[B, *obs]`` → policy input (float32; Atari pixels / 255)."""
        x = torch.as_tensor(np.asarray(obs), device=self.device).float()
        return x / 255.0 if self.pixels else x

    def _sb3_obs(self, x: torch.Tensor) -> torch.Tensor:
        """Policy input → what the SB3 network expects (it divides images by 255 itself)."""
        return x * 255.0 if self.pixels else x

    def network_box(self, x: torch.Tensor, threat: ThreatModel, dtype: torch.dtype | None = None):
        """The threat's box around policy inputs `x` ``[B, *obs]`` as SB3 network inputs (pixels
        × 255) in `dtype` (the network's precision: Hopper's observations are float64); bounds
        over it cover an L∞ ball only, so another norm is refused."""
        threat.linf_only("a network's interval bounds")
        lo, hi = threat.box(x)
        if dtype is not None:
            lo, hi = lo.to(dtype), hi.to(dtype)
        return self._sb3_obs(lo), self._sb3_obs(hi)

    # -- differentiable views -----------------------------------------------------------
    @property
    def has_value(self) -> bool:
        return self.kind != "q"

    @property
    def has_q(self) -> bool:
        return self.kind == "q"

    def dist(self, x: torch.Tensor) -> ActionDist:
        """Action distribution at policy inputs `x` ``[B, *obs]``."""
        obs = self._sb3_obs(x.to(self.device))
        if self.decision and self.kind != "gaussian" and hasattr(self.policy, "action_scores"):
            return ActionDist(logits=self.policy.action_scores(obs))  # the policy's own acting rule
        if self.kind == "q":
            return ActionDist(logits=self.policy.q_net(obs))
        # the actor's head directly (SB3's get_distribution also builds a validated torch
        # Distribution on every call, which dominates the cost of batched PGD)
        pol = self.policy
        latent = pol.mlp_extractor.forward_actor(pol.extract_features(obs, pol.pi_features_extractor))
        out = pol.action_net(latent)
        if self.kind == "gaussian":
            return ActionDist(mean=out, log_std=pol.log_std.expand_as(out))
        return ActionDist(logits=out)

    def mlp_head(self):
        """The actor's head as a hand-differentiable `MLPHead` (vector inputs, plain MLP actor), or
        None; its input is the policy input itself."""

        if self.pixels or self.kind == "q" or type(self) is not Victim:  # adapters (LSTM …) have their own
            return None
        return MLPHead.of(self.policy)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """State value ``[B]``: the critic V(x) for PPO, max_a Q(x, a) for DQN."""
        if self.kind == "q":
            return self.q(x).max(-1).values
        return self.policy.predict_values(self._sb3_obs(x.to(self.device))).squeeze(-1)

    def q(self, x: torch.Tensor) -> torch.Tensor:
        """Q-values ``[B, A]`` (DQN victims only)."""
        if self.kind != "q":
            raise AcoeError("this victim has no Q-function (it is an actor-critic policy)")
        return self.policy.q_net(self._sb3_obs(x.to(self.device)))

    def act_from(self, d: ActionDist) -> torch.Tensor:
        """Deterministic action of a distribution: clipped mean, or argmax."""
        if d.is_gaussian:
            assert d.mean is not None
            return torch.maximum(torch.minimum(d.mean, self._a_high), self._a_low)
        assert d.logits is not None
        return d.logits.argmax(-1)

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic actions ``[B]`` or ``[B, A]`` at policy inputs `x`, as `model.predict` would."""
        return self.act_from(self.dist(x))

    def env_actions(self, actions: torch.Tensor) -> np.ndarray:
        return actions.detach().cpu().numpy()


#: Victim classes for the policies the base class does not handle, tried in order by `adapter_for`.
_ADAPTERS: list[type[Victim]] = []


def register_adapter(cls: type[Victim]) -> type[Victim]:
    """Class decorator: `adapter_for` (and so `Agent.victim`) uses `cls` for every policy ``cls.handles(policy)``
    accepts (adapters are tried in registration order)."""
    if not callable(getattr(cls, "handles", None)):
        raise TypeError(f"{cls.__name__} needs a handles(policy) -> bool static method to be an adapter")
    _ADAPTERS.append(cls)
    return cls


def adapter_for(policy, default: type[Victim] = Victim) -> type[Victim]:
    """The registered `Victim` class for `policy`, or `default` where none handles it."""
    # register_adapter admits only classes with a handles(policy) static method
    return next((cls for cls in _ADAPTERS if cls.handles(policy)), default)  # type: ignore[attr-defined]


#: σ of the Gaussian a deterministic (TD3/DDPG) actor is exposed as, in the actor's [−1, 1] units.
DETERMINISTIC_SIGMA = 0.1


@register_adapter
class ActorQVictim(Victim):
    """An off-policy continuous-action policy (SB3 SAC, TD3, DDPG): an actor and Q-critics.

    The action distribution lives in the actor's [−1, 1] output units (what SB3's critics read):

    * SAC: the pre-squash Gaussian (mean, log σ) of its tanh-squashed actor. KL is invariant
      under the bijection tanh, so the KL of these Gaussians is the KL of the squashed policy.
    * TD3 / DDPG: a Gaussian with the deterministic actor's output as mean and a fixed
      σ = `DETERMINISTIC_SIGMA`, so KL(π(x) ‖ π(x̃)) = ‖μ(x) − μ(x̃)‖² / (2σ²) and the MAD and
      action objectives are scaled squared distances of the actor's output.

    The deterministic action is tanh(mean) (SAC) or the mean (TD3), mapped linearly onto the
    action space's [low, high] — what ``model.predict(obs, deterministic=True)`` returns. The
    state value for gradient attacks is V(x) = min_i Q_i(x, a(x)) over the critics, at the
    actor's own deterministic action a(x) in [−1, 1] units.
    """

    @staticmethod
    def handles(policy) -> bool:
        from stable_baselines3.sac.policies import SACPolicy
        from stable_baselines3.td3.policies import TD3Policy

        return isinstance(policy, (SACPolicy, TD3Policy))

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.kind != "gaussian":
            raise AcoeError(f"an actor-critic-Q policy needs Box actions, not {self.action_space}")
        from stable_baselines3.sac.policies import SACPolicy

        self.squashed = isinstance(self.policy, SACPolicy)

    def dist(self, x: torch.Tensor) -> ActionDist:
        obs = self._sb3_obs(x.to(self.device))
        actor = self.policy.actor
        if self.squashed:
            mean, log_std, _ = actor.get_action_dist_params(obs)
            return ActionDist(mean=mean, log_std=log_std)
        mean = actor(obs)
        return ActionDist(mean=mean, log_std=torch.full_like(mean, float(np.log(DETERMINISTIC_SIGMA))))

    def _unit_action(self, d: ActionDist) -> torch.Tensor:
        """The deterministic action in the actor's [−1, 1] units ``[B, A]``."""
        assert d.mean is not None
        return torch.tanh(d.mean) if self.squashed else d.mean.clamp(-1.0, 1.0)

    def act_from(self, d: ActionDist) -> torch.Tensor:
        """Deterministic env action: the [−1, 1] action mapped onto [low, high]."""
        return self._a_low + 0.5 * (self._unit_action(d) + 1.0) * (self._a_high - self._a_low)

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """V(x) = min over critics of Q(x, a(x)) ``[B]`` (differentiable in x through both)."""
        obs = self._sb3_obs(x.to(self.device))
        action = self._unit_action(self.dist(x))
        critic = self.policy.critic
        # the critic's own forward cuts the gradient of shared features; attacks need it
        inp = torch.cat([critic.extract_features(obs, critic.features_extractor), action], dim=1)
        return torch.cat([q(inp) for q in critic.q_networks], dim=1).min(dim=1).values
