"""Attacks as env wrappers: the agent sees the attacked policy input, for any `Victim`.

* `ObservationAttack(env, victim, attack="mad", eps=0.1)` — a gymnasium ObservationWrapper;
* `VectorObservationAttack(envs, victim, ...)` — the same for gymnasium's vector API;
* `VecObservationAttack(venv, victim, ...)` — the same for an SB3 VecEnv.

Each wrapper maps the env's observations to the victim's policy input (`Victim.to_input`:
normalized where the victim has a normalizer), attacks the whole batch in this process with the
named attack (`make_attack`: any attack of the suite that needs only the victim, with its
parameters as keywords) at radius `eps` in `units` (``policy`` | ``raw``), and returns the
attacked input as float32; the clean one is in ``info["clean_observation"]`` (vector infos:
a ``[n, *obs]`` array, SB3: per env). The attack is rebuilt with seed s on ``reset(seed=s)`` and
told when each env's episode ends (budgets of ``timed``). With ε 0 the wrappers return the
clean policy input itself. `norm` (``linf`` | ``l2`` | ``l1``) is the ball; an attack spec that
names its own (``pgd:norm=l2``) wins. The keywords ``dims`` and ``eps_dim`` make the threat partial
(only those dimensions attacked, per-dimension ε multipliers; see `acoe.policy.threat`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ..core.errors import AcoeError
from ..policy.threat import check_norm
from .base import ATTACKS, Attack, make_attack, parse_spec


def _needs_envs(cls: type[Attack]) -> bool:
    return getattr(cls, "bind", Attack.bind) is not Attack.bind


def victim_attacks() -> list[str]:
    """The attacks a wrapper applies by name alone: those that need only the victim and the
    observation (not the envs themselves). A learned one (paad, optimal, rs) applies too, given its
    adversary's ``path`` (`acoe.train_adversary`)."""
    return [name for name, cls in ATTACKS.items() if not _needs_envs(cls) and cls.kind != "learned"]


class _Attacker:
    """The attack state the wrappers share: victim, threat model, the attack and its seed."""

    def __init__(
        self, victim, attack: str, eps: float, units: str, seed: int, params: dict[str, Any], norm: str = "linf"
    ):
        name, _ = parse_spec(attack)
        cls = ATTACKS.get(name)
        if cls is not None and _needs_envs(cls):
            raise AcoeError(
                f"attack '{name}' needs more than the victim (it reads the envs themselves); "
                f"a wrapper applies: {', '.join(victim_attacks())}"
            )
        self.victim, self.spec, self.params = victim, attack, params
        self.threat = victim.threat(eps, units).with_norm(check_norm(norm))
        self.attack = self._build(seed)
        self.attack.check(victim)

    def _build(self, seed: int) -> Attack:
        return make_attack(self.spec, self.threat, seed=int(seed), **self.params)

    def reseed(self, seed: int | None) -> None:
        if seed is not None:
            self.attack = self._build(seed)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(attacked, clean) policy inputs ``[B, *obs]`` (float32) of env observations `obs`."""
        x = self.victim.to_input(obs)
        x_adv = self.attack(self.victim, x)
        return x_adv.detach().cpu().numpy(), x.cpu().numpy()

    def end_episode(self, i: int) -> None:
        self.attack.end_episode(int(i))

    def observation_space(self, space: gym.spaces.Box) -> gym.spaces.Box:
        """The space of the policy input: the victim's input bounds (unbounded where it has none)."""
        shape = tuple(space.shape)
        lo, hi = self.victim.input.low, self.victim.input.high
        lo = np.full(shape, -np.inf, np.float32) if lo is None else np.broadcast_to(lo, shape).astype(np.float32)
        hi = np.full(shape, np.inf, np.float32) if hi is None else np.broadcast_to(hi, shape).astype(np.float32)
        return gym.spaces.Box(lo, hi, shape, np.float32)


def _space(env_space, victim) -> gym.spaces.Box:
    shape = tuple(victim.input.shape)
    if not isinstance(env_space, gym.spaces.Box) or tuple(env_space.shape) != shape:
        raise AcoeError(f"the env observes {env_space}, the victim reads inputs of shape {shape}")
    return env_space


class ObservationAttack(gym.ObservationWrapper):
    """A gymnasium env whose observations are the attacked policy input (see the module docstring)."""

    def __init__(
        self,
        env: gym.Env,
        victim,
        attack: str = "mad",
        eps: float = 0.1,
        units: str = "policy",
        seed: int = 0,
        norm: str = "linf",
        **params,
    ):
        super().__init__(env)
        self.attacker = _Attacker(victim, attack, eps, units, seed, params, norm)
        self.observation_space = self.attacker.observation_space(_space(env.observation_space, victim))

    def _attack(self, obs, info):
        adv, clean = self.attacker(np.asarray(obs)[None])
        return adv[0], {**info, "clean_observation": clean[0]}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.attacker.reseed(seed)
        return self._attack(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._attack(obs, info)
        if terminated or truncated:
            self.attacker.end_episode(0)
        return obs, reward, terminated, truncated, info

    def observation(self, observation):
        return self.attacker(np.asarray(observation)[None])[0][0]


class VectorObservationAttack(gym.vector.VectorObservationWrapper):
    """A gymnasium vector env whose observations are the attacked policy inputs ``[n, *obs]``."""

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        victim,
        attack: str = "mad",
        eps: float = 0.1,
        units: str = "policy",
        seed: int = 0,
        norm: str = "linf",
        **params,
    ):
        super().__init__(env)
        self.attacker = _Attacker(victim, attack, eps, units, seed, params, norm)
        self.single_observation_space = self.attacker.observation_space(_space(env.single_observation_space, victim))
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, env.num_envs)

    def _attack(self, obs, info):
        adv, clean = self.attacker(obs)
        return adv, {**info, "clean_observation": clean, "_clean_observation": np.ones(len(clean), dtype=bool)}

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.attacker.reseed(seed if not isinstance(seed, (list, tuple)) else seed[0])
        return self._attack(obs, info)

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        obs, info = self._attack(obs, info)  # (next-step autoreset: these are the episodes' last observations)
        for i in np.flatnonzero(np.logical_or(terminated, truncated)):
            self.attacker.end_episode(i)
        return obs, reward, terminated, truncated, info

    def observations(self, observations):
        return self.attacker(observations)[0]


def _sb3_wrapper_base():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    return VecEnvWrapper


class VecObservationAttack(_sb3_wrapper_base()):  # type: ignore[misc]  # SB3's VecEnvWrapper, imported late
    """An SB3 VecEnv whose observations are the attacked policy inputs ``[n, *obs]``; each env's
    ``terminal_observation`` (read only to bootstrap values) becomes its clean policy input."""

    def __init__(
        self,
        venv,
        victim,
        attack: str = "mad",
        eps: float = 0.1,
        units: str = "policy",
        seed: int = 0,
        norm: str = "linf",
        **params,
    ):
        self.attacker = _Attacker(victim, attack, eps, units, seed, params, norm)
        space = self.attacker.observation_space(_space(venv.observation_space, victim))
        super().__init__(venv, observation_space=space)
        self._seed: int | None = None

    def seed(self, seed: int | None = None):
        self._seed = seed
        return self.venv.seed(seed)

    def reset(self):
        obs = self.venv.reset()
        self.attacker.reseed(self._seed)
        self._seed = None
        return self.attacker(obs)[0]

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):  # (SB3 resets at once: `obs` starts the next episodes)
            self.attacker.end_episode(i)
        adv, clean = self.attacker(obs)
        infos = [dict(info) for info in infos]
        for i, info in enumerate(infos):
            info["clean_observation"] = clean[i]
            if dones[i] and "terminal_observation" in info:  # read for bootstrapping only: not attacked
                info["terminal_observation"] = (
                    self.attacker.victim.to_input(np.asarray(info["terminal_observation"])[None])[0].cpu().numpy()
                )
        return adv, rewards, dones, infos


__all__ = ["ObservationAttack", "VecObservationAttack", "VectorObservationAttack", "victim_attacks"]
