"""A differentiable view of any trained policy, in policy-input space: what attacks talk to.

The policy input ``x`` is a float tensor ``[B, *obs_shape]``: the (normalized) observation for
vector envs, pixels scaled to [0, 1] for Atari. `Victim` exposes the action distribution
`dist(x)`, the critic `value(x)` (PPO) or Q-values `q(x)` (DQN), and the deterministic
action `act(x)` — the same action `model.predict` takes on the unperturbed observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from .errors import AcoeError


@dataclass
class ActionDist:
    """A batch of action distributions: diagonal Gaussian (`mean`, `log_std` ``[B, A]``) or
    categorical (`logits` ``[B, A]``)."""

    mean: torch.Tensor | None = None
    log_std: torch.Tensor | None = None
    logits: torch.Tensor | None = None

    @property
    def is_gaussian(self) -> bool:
        return self.mean is not None

    def to(self, dtype: torch.dtype) -> ActionDist:
        cast = lambda t: None if t is None else t.to(dtype)  # noqa: E731
        return ActionDist(cast(self.mean), cast(self.log_std), cast(self.logits))

    def detach(self) -> ActionDist:
        det = lambda t: None if t is None else t.detach()  # noqa: E731
        return ActionDist(det(self.mean), det(self.log_std), det(self.logits))

    def rows(self, index: torch.Tensor) -> ActionDist:
        """The distributions of the batch rows `index` (a LongTensor)."""
        pick = lambda t: None if t is None else t[index]  # noqa: E731
        return ActionDist(pick(self.mean), pick(self.log_std), pick(self.logits))


def kl(p: ActionDist, q: ActionDist) -> torch.Tensor:
    """KL(p ‖ q) per batch row ``[B]`` (nats), written without cancelling O(1) terms.

    Gaussian: Σ_a [log σq − log σp + ½·expm1(2(log σp − log σq)) + (μp − μq)² / (2σq²)].
    Categorical: Σ_a p_a (log p_a − log q_a).
    """
    if p.is_gaussian:
        d = p.log_std - q.log_std
        return (-d + 0.5 * torch.expm1(2 * d) + 0.5 * ((p.mean - q.mean) / q.log_std.exp()) ** 2).sum(-1)
    lp, lq = F.log_softmax(p.logits, -1), F.log_softmax(q.logits, -1)
    return (lp.exp() * (lp - lq)).sum(-1)


class Victim:
    """Adapter over an SB3 PPO (Gaussian or categorical) or DQN policy.

    `kind` is ``gaussian``, ``categorical`` or ``q``. For a Q-policy, `dist` is softmax(Q).
    """

    def __init__(self, model, pixels: bool, low=None, high=None, decision: bool = True):
        self.model = model
        self.decision = decision  # Q-policies: use the acting scores (δ-DQN's Q − λδ) where present
        self.pixels = pixels
        self.low, self.high = low, high
        self.uid: str | None = None  # the run this policy comes from (learned adversaries check it)
        self.raw_scale = None  # policy-input units per raw observation unit [*obs] (None: the same)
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

    recurrent = False

    @classmethod
    def from_agent(cls, agent) -> Victim:
        low, high = agent.input_bounds()
        if hasattr(agent.model.policy, "lstm_actor"):
            cls = _recurrent_victim_class()
        elif ActorQVictim.handles(agent.model.policy):
            cls = ActorQVictim
        victim = cls(agent.model, pixels=agent.config.hp.policy == "cnn" or agent.model.observation_space.dtype == np.uint8,
                     low=low, high=high)
        victim.uid = agent.run.uid if agent.run is not None else None
        victim.raw_scale = agent.raw_scale()
        return victim

    def threat(self, eps: float, units: str = "policy"):
        """The `ThreatModel` at radius `eps` in `units` (``policy`` | ``raw``, see `threat.make_threat`)
        inside this victim's input bounds."""
        from .threat import make_threat

        return make_threat(eps, units, low=self.low, high=self.high, scale=self.raw_scale)

    # -- conversions --------------------------------------------------------------------
    def to_input(self, obs: np.ndarray) -> torch.Tensor:
        """Env observations ``[B, *obs]`` → policy input (float32; Atari pixels / 255)."""
        x = torch.as_tensor(np.asarray(obs), device=self.device).float()
        return x / 255.0 if self.pixels else x

    def _sb3_obs(self, x: torch.Tensor) -> torch.Tensor:
        """Policy input → what the SB3 network expects (it divides images by 255 itself)."""
        return x * 255.0 if self.pixels else x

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
        if self.kind == "q":
            if self.decision and hasattr(self.policy, "action_scores"):
                return ActionDist(logits=self.policy.action_scores(obs))
            return ActionDist(logits=self.policy.q_net(obs))
        # the actor's head directly (SB3's get_distribution also builds a validated torch
        # Distribution on every call, which dominates the cost of batched PGD)
        pol = self.policy
        latent = pol.mlp_extractor.forward_actor(pol.extract_features(obs, pol.pi_features_extractor))
        out = pol.action_net(latent)
        if self.kind == "gaussian":
            return ActionDist(mean=out, log_std=pol.log_std.expand_as(out))
        return ActionDist(logits=out)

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
            return torch.maximum(torch.minimum(d.mean, self._a_high), self._a_low)
        return d.logits.argmax(-1)

    @torch.no_grad()
    def act(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic actions ``[B]`` or ``[B, A]`` at policy inputs `x`, as `model.predict` would."""
        return self.act_from(self.dist(x))

    def env_actions(self, actions: torch.Tensor) -> np.ndarray:
        return actions.detach().cpu().numpy()


def _recurrent_victim_class():
    """`Victim` with the LSTM-state handling of `recurrent.RecurrentVictim`."""
    from .recurrent import RecurrentVictim

    class LSTMVictim(RecurrentVictim, Victim):
        def __init__(self, *args, **kwargs):
            Victim.__init__(self, *args, **kwargs)
            self._init_recurrent()

    return LSTMVictim


#: σ of the Gaussian a deterministic (TD3/DDPG) actor is exposed as, in the actor's [−1, 1] units.
DETERMINISTIC_SIGMA = 0.1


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
