"""A `Victim` over any differentiable policy: a torch.nn.Module or callable over policy inputs.

`victim_from(policy, observation_space, action_space, kind=...)` wraps ``policy(x)`` where x is a
float tensor ``[B, *obs_shape]`` of policy inputs (the observation, normalized where a
`normalizer` is given). What the policy returns depends on `kind`:

* ``categorical``: logits ``[B, n]`` (Discrete actions);
* ``q``: Q-values ``[B, n]`` (Discrete actions; the distribution is softmax(Q));
* ``gaussian``: a pair (mean ``[B, A]``, log σ ``[B, A]`` or ``[A]``) (Box actions);
* ``deterministic``: the action mean ``[B, A]``, exposed as a Gaussian of fixed σ `sigma`
  (action units; default `DETERMINISTIC_SIGMA` of the half-range of each action dimension).

`squash=True` reads the mean as pre-tanh: the action is tanh(mean) mapped onto [low, high] (SAC
style); otherwise it is the mean clipped to [low, high]. `value(x)` ``[B]`` is the critic that
critic attacks descend. `normalizer` = (mean, var, clip[, epsilon]) maps raw observations to
policy inputs as VecNormalize does, so ε may be stated in raw units. Every input is checked on a
probe batch before any episode; a bad one is refused in one line (`AcoeError`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from ..core.errors import AcoeError
from .distributions import ActionDist
from .inputs import PolicyInput
from .threat import raw_scale
from .victim import DETERMINISTIC_SIGMA, Victim

#: What `victim_from` accepts as `kind`, by action space.
KINDS = {"categorical": "discrete", "q": "discrete", "gaussian": "box", "deterministic": "box"}


class Normalizer:
    """Frozen observation statistics: x = clip((obs − mean) / sqrt(var + epsilon), ±clip), as
    SB3's VecNormalize computes it (float64, then float32)."""

    def __init__(self, mean: Any, var: Any, clip: float = 10.0, epsilon: float = 1e-8):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.clip = float(clip)
        self.epsilon = float(epsilon)

    @classmethod
    def of(cls, spec: Any, shape: tuple[int, ...]) -> Normalizer:
        """From (mean, var, clip[, epsilon]), a dict of those keys, or an object with ``obs_rms``
        (a VecNormalize) or ``mean``/``var``; checked against the observation `shape`."""
        try:
            if isinstance(spec, Normalizer):
                norm = spec
            elif isinstance(spec, dict):
                norm = cls(**spec)
            elif hasattr(spec, "obs_rms"):
                norm = cls(spec.obs_rms.mean, spec.obs_rms.var, spec.clip_obs, getattr(spec, "epsilon", 1e-8))
            elif hasattr(spec, "mean") and hasattr(spec, "var"):
                norm = cls(spec.mean, spec.var)
            else:
                norm = cls(*spec)
        except (TypeError, ValueError) as exc:
            raise AcoeError(f"normalizer must be (mean, var, clip[, epsilon]): {exc}") from None
        for name, value in (("mean", norm.mean), ("var", norm.var)):
            if value.shape != shape:
                raise AcoeError(f"normalizer {name} has shape {value.shape}, observations have shape {shape}")
            if not np.all(np.isfinite(value)):
                raise AcoeError(f"normalizer {name} must be finite")
        if np.any(norm.var < 0) or not np.isfinite(norm.clip) or norm.clip <= 0:
            raise AcoeError("normalizer needs var >= 0 and a finite positive clip")
        return norm

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)


class ExternalVictim(Victim):
    """A `Victim` over ``policy(x)`` (see the module docstring); build it with `victim_from`."""

    def __init__(
        self,
        policy: Callable,
        observation_space: gym.spaces.Box,
        action_space: gym.Space,
        kind: str,
        squash: bool = False,
        value: Callable | None = None,
        normalizer: Normalizer | None = None,
        sigma: Any = None,
        device: torch.device | str = "cpu",
    ):
        self.model = None
        self.net = policy
        self.output = kind  # what the policy returns (`KINDS`)
        self.kind = "gaussian" if kind == "deterministic" else kind  # what attacks see
        self.squash = bool(squash)
        self._value = value
        self.normalizer = normalizer
        self.observation_space = observation_space
        self.action_space = action_space
        self.device = torch.device(device)
        self.decision = True
        self.uid = None
        shape = tuple(observation_space.shape)
        low: float | np.ndarray | None
        high: float | np.ndarray | None
        if normalizer is not None:
            low, high = -normalizer.clip, normalizer.clip
        else:
            finite = np.all(np.isfinite(observation_space.low)) and np.all(np.isfinite(observation_space.high))
            low, high = (
                (observation_space.low.astype(np.float32), observation_space.high.astype(np.float32))
                if finite
                else (None, None)
            )
        scale = raw_scale(normalizer, normalizer.epsilon) if normalizer is not None else None
        self.input = PolicyInput(shape, low=low, high=high, raw_scale=scale)
        if isinstance(action_space, gym.spaces.Box):
            self._a_low = torch.as_tensor(action_space.low, device=self.device)
            self._a_high = torch.as_tensor(action_space.high, device=self.device)
            if kind == "deterministic":
                if sigma is None:
                    half = (np.asarray(action_space.high, np.float64) - np.asarray(action_space.low, np.float64)) / 2
                    sigma = DETERMINISTIC_SIGMA * half
                s = np.broadcast_to(np.asarray(sigma, dtype=np.float64), action_space.shape)
                if not np.all(np.isfinite(s) & (s > 0)):
                    raise AcoeError(f"sigma must be finite and positive in every action dimension, got {sigma}")
                self._log_sigma = torch.as_tensor(np.log(s), dtype=torch.float32, device=self.device)
        if sigma is not None and kind != "deterministic":
            raise AcoeError(f"sigma is the fixed σ of a deterministic policy, not of a {kind} one")

    # -- conversions --------------------------------------------------------------------
    def to_input(self, obs: np.ndarray) -> torch.Tensor:
        """Env observations ``[B, *obs]`` → policy input (normalized where a normalizer is given)."""
        obs = np.asarray(obs)
        if self.normalizer is not None:
            obs = self.normalizer(obs)
        return torch.as_tensor(obs, device=self.device).float()

    def _sb3_obs(self, x: torch.Tensor) -> torch.Tensor:
        return x

    # -- differentiable views -----------------------------------------------------------
    @property
    def has_value(self) -> bool:
        """Whether a critic was given (as for SB3 victims, a Q-policy's max_a Q does not count)."""
        return self._value is not None

    def dist(self, x: torch.Tensor) -> ActionDist:
        out = self.net(x.to(self.device))
        if self.output in ("categorical", "q"):
            return ActionDist(logits=out)
        if self.output == "deterministic":
            return ActionDist(mean=out, log_std=self._log_sigma.expand_as(out))
        mean, log_std = out
        return ActionDist(mean=mean, log_std=log_std.expand_as(mean))

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """State value ``[B]``: the given critic, else max_a Q(x, a) for Q-policies."""
        if self._value is None:
            if self.kind == "q":
                return self.q(x).max(-1).values
            raise AcoeError("this victim has no value function (give value= to victim_from)")
        v = self._value(x.to(self.device))
        return v.squeeze(-1) if v.dim() == 2 else v

    def q(self, x: torch.Tensor) -> torch.Tensor:
        if self.kind != "q":
            raise AcoeError(f"this {self.kind} victim has no Q-function")
        return self.net(x.to(self.device))

    def act_from(self, d: ActionDist) -> torch.Tensor:
        """Deterministic action: argmax, tanh(mean) onto [low, high] (squash), or the clipped mean."""
        if not d.is_gaussian:
            assert d.logits is not None
            return d.logits.argmax(-1)
        assert d.mean is not None
        if self.squash:
            return self._a_low + 0.5 * (torch.tanh(d.mean) + 1.0) * (self._a_high - self._a_low)
        return torch.maximum(torch.minimum(d.mean, self._a_high), self._a_low)


def _device_of(policy) -> torch.device:
    params = getattr(policy, "parameters", None)
    if callable(params):
        for p in params():
            return p.device
    return torch.device("cpu")


def _probe(victim: ExternalVictim) -> None:
    """Run the policy (and critic) on a probe batch of 2 inputs; refuse a wrong output or one
    without a gradient with respect to the input."""
    space = victim.observation_space
    lo = np.nan_to_num(np.maximum(space.low, -1.0), nan=0.0)
    hi = np.nan_to_num(np.minimum(space.high, 1.0), nan=0.0)
    obs = np.stack([lo + (hi - lo) * 0.25, lo + (hi - lo) * 0.75]).astype(np.float32)
    x = victim.to_input(obs).requires_grad_(True)
    shape = tuple(x.shape)
    try:
        out = victim.net(x)
    except Exception as exc:  # whatever the callable raises
        raise AcoeError(
            f"the policy fails on a batch of inputs of shape {shape}: {type(exc).__name__}: {exc}"
        ) from None
    want = "a (mean, log_std) pair" if victim.output == "gaussian" else "a tensor"
    if victim.output == "gaussian":
        if not (isinstance(out, (tuple, list)) and len(out) == 2 and all(torch.is_tensor(o) for o in out)):
            raise AcoeError(f"a gaussian policy must return (mean, log_std), got {type(out).__name__}")
        parts = list(out)
    elif not torch.is_tensor(out):
        raise AcoeError(f"a {victim.output} policy must return {want}, got {type(out).__name__}")
    else:
        parts = [out]
    space_a = victim.action_space
    n = int(space_a.n) if isinstance(space_a, gym.spaces.Discrete) else int(np.prod(space_a.shape))
    what = {"categorical": "logits", "q": "Q-values"}.get(victim.output, "action means")
    if tuple(parts[0].shape) != (2, n):
        raise AcoeError(f"the policy's {what} have shape {tuple(parts[0].shape)} for 2 inputs; expected (2, {n})")
    if victim.output == "gaussian":
        try:
            torch.broadcast_to(parts[1], parts[0].shape)
        except RuntimeError:
            raise AcoeError(
                f"the policy's log_std has shape {tuple(parts[1].shape)}; expected (2, {n}) or ({n},)"
            ) from None
    if not parts[0].requires_grad:
        raise AcoeError(f"the policy's {what} have no gradient with respect to its input (run without no_grad/numpy)")
    if victim._value is not None:
        try:
            v = victim._value(x)
        except Exception as exc:
            raise AcoeError(
                f"the value function fails on inputs of shape {shape}: {type(exc).__name__}: {exc}"
            ) from None
        if not torch.is_tensor(v) or tuple(v.shape) not in ((2,), (2, 1)):
            got = tuple(v.shape) if torch.is_tensor(v) else type(v).__name__
            raise AcoeError(f"the value function must return [B] or [B, 1] values, got {got} for 2 inputs")
        if not v.requires_grad:
            raise AcoeError("the value function has no gradient with respect to its input")


def victim_from(
    policy: Callable,
    observation_space: gym.Space,
    action_space: gym.Space,
    kind: str | None = None,
    squash: bool = False,
    value: Callable | None = None,
    normalizer: Any = None,
    sigma: Any = None,
) -> ExternalVictim:
    """The `Victim` of any differentiable `policy` over policy inputs (see the module docstring).

    `kind` is required for Discrete actions (``categorical`` or ``q``); for Box actions it is
    ``gaussian`` or ``deterministic`` (default: ``gaussian`` if the policy returns a pair, else
    ``deterministic``). Refuses, in one line, anything it cannot attack.
    """
    if not callable(policy):
        raise AcoeError(f"policy must be a torch.nn.Module or a callable, got {type(policy).__name__}")
    if not isinstance(observation_space, gym.spaces.Box):
        raise AcoeError(f"attacks perturb vector or image (Box) observations; this policy observes {observation_space}")
    if isinstance(action_space, gym.spaces.Discrete):
        family = "discrete"
    elif isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        family = "box"
    else:
        raise AcoeError(f"unsupported action space {action_space} (Discrete or 1-D Box)")
    if kind is None and family == "discrete":
        raise AcoeError("kind is required for Discrete actions: kind='categorical' (logits) or kind='q' (Q-values)")
    if kind is not None and kind not in KINDS:
        raise AcoeError(f"unknown kind {kind!r} (choose from: {', '.join(KINDS)})")
    if kind is not None and KINDS[kind] != family:
        fits = ", ".join(k for k, f in KINDS.items() if f == family)
        raise AcoeError(f"kind '{kind}' does not fit the action space {action_space} (use {fits})")
    if value is not None and not callable(value):
        raise AcoeError(f"value must be a callable over policy inputs, got {type(value).__name__}")
    if squash and family != "box":
        raise AcoeError("squash applies to continuous (Box) actions only")
    norm = Normalizer.of(normalizer, tuple(observation_space.shape)) if normalizer is not None else None
    device = _device_of(policy)
    if kind is None:  # Box actions: a pair is a Gaussian, a tensor a deterministic actor
        probe = ExternalVictim(policy, observation_space, action_space, "deterministic", normalizer=norm, device=device)
        x = probe.to_input(np.zeros((2, *observation_space.shape), dtype=np.float32))
        try:
            out = policy(x)
        except Exception as exc:
            raise AcoeError(f"the policy fails on a batch of inputs of shape {tuple(x.shape)}: {exc}") from None
        kind = "gaussian" if isinstance(out, (tuple, list)) else "deterministic"
    victim = ExternalVictim(
        policy,
        observation_space,
        action_space,
        kind,
        squash=squash,
        value=value,
        normalizer=norm,
        sigma=sigma,
        device=device,
    )
    _probe(victim)
    return victim
