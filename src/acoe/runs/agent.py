"""A trained policy together with everything needed to run it: `acoe.load(RUN)` returns one."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import AcoeError
from ..envs.episodes import AttackedPolicy, EvalResult, episode_seeds, evaluate, split_episodes
from ..envs.factory import check_vec_env, episode_seed, feature_names, make_vec_env, policy_input_bounds
from ..policy.inputs import PolicyInput
from ..policy.recurrent import RecurrentVictim  # (importing it registers the LSTM policies' Victim adapter)
from ..policy.threat import ThreatModel, raw_scale
from ..policy.victim import Victim, adapter_for
from .config import TrainConfig
from .kinds import kind_of
from .rundir import RunDir


def load_normalizer_stats(path: Path):
    """The pickled SB3 VecNormalize at `path` (without its env): running stats and settings."""
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except Exception as exc:  # unpickling errors come in many types
        raise AcoeError(f"normalization statistics {path} cannot be read: {exc}") from None


class Agent:
    """An SB3 model, its resolved config and its frozen observation statistics.

    `make_env` builds evaluation envs whose observations are already the policy input
    (normalized with the frozen statistics, or Atari frames); `act` maps a batch of those
    observations to actions.
    """

    # an LSTM policy's state and episode starts per env (set by `reset`; absent until then)
    _lstm_state: Any
    _starts: np.ndarray

    def __init__(
        self,
        model,
        config: TrainConfig,
        obs_rms=None,
        run: RunDir | None = None,
        steps: int | None = None,
        norm_epsilon: float = 1e-8,
    ):
        self.model = model
        self.config = config
        self.obs_rms = copy.deepcopy(obs_rms)
        self.norm_epsilon = float(norm_epsilon)  # the normalizer's ε in (x − μ) / sqrt(σ² + ε)
        self.run = run
        self.steps = steps if steps is not None else int(getattr(model, "num_timesteps", 0))

    @classmethod
    def from_run(cls, path: str | Path, device: str = "auto", checkpoint: int | None = None) -> Agent:
        """Load the latest verified checkpoint of a run directory, or the one written at
        `checkpoint` env steps."""
        run = RunDir.open(path)
        ckpt = run.latest_checkpoint() if checkpoint is None else run.checkpoint_at(checkpoint)
        model = kind_of(run.config.algo).load_model(run.config.algo, ckpt.model, device)
        obs_rms, norm_epsilon = None, 1e-8
        if run.config.normalize_obs:
            if ckpt.normalizer is None:
                raise AcoeError(
                    f"checkpoint {ckpt.path} is incomplete: the run normalizes "
                    "observations but has no normalization statistics"
                )
            normalizer = load_normalizer_stats(ckpt.normalizer)
            obs_rms, norm_epsilon = normalizer.obs_rms, float(getattr(normalizer, "epsilon", 1e-8))
        agent = cls(model, run.config, obs_rms=obs_rms, run=run, steps=ckpt.steps, norm_epsilon=norm_epsilon)
        agent._check_spaces()
        return agent

    def _check_spaces(self) -> None:
        venv = self.make_env(n_envs=1, seed=0)
        try:
            space = venv.observation_space
        finally:
            venv.close()
        ms = self.model.observation_space
        if ms.shape != space.shape:
            raise AcoeError(
                f"model expects observations of shape {ms.shape} but env '{self.config.env}' gives {space.shape}"
            )
        if self.obs_rms is not None and np.shape(self.obs_rms.mean) != space.shape:
            raise AcoeError(
                f"normalization statistics have shape {np.shape(self.obs_rms.mean)} "
                f"but env '{self.config.env}' gives {space.shape}"
            )

    # -- running ------------------------------------------------------------------------
    @property
    def env_id(self) -> str:
        return self.config.env

    def make_env(
        self,
        n_envs: int = 1,
        seed: int | None = 0,
        render_mode: str | None = None,
        env_kwargs: dict[str, Any] | None = None,
        episodes: int | None = None,
        vec_env: str = "dummy",
        indices: list[int] | None = None,
    ):
        """Evaluation env: frozen normalization, raw rewards, no reward clipping or life loss.

        With `episodes`, episode k (env-major) is reset with `envs.episode_seed(seed, k)`; with
        `indices`, the envs play exactly those episode indices, in order (split env-major).
        `vec_env`: ``dummy`` (envs in this process) or ``subproc`` (one process per env).
        """
        cfg = self.config
        seeds = episode_seeds(seed, episodes, n_envs) if episodes is not None and seed is not None else None
        if indices is not None:
            assert seed is not None, "episode indices need an evaluation seed"
            seeds, start = [], 0
            for count in split_episodes(len(indices), n_envs):
                seeds.append([episode_seed(seed, k) for k in indices[start : start + count]])
                start += count
        venv = make_vec_env(
            cfg.env,
            n_envs=n_envs,
            seed=seed,
            training=False,
            normalize_obs=cfg.normalize_obs,
            clip_obs=cfg.clip_obs,
            env_kwargs=env_kwargs if env_kwargs is not None else cfg.env_kwargs,
            render_mode=render_mode,
            episode_seeds=seeds,
            vec_env=vec_env,
        )
        if cfg.normalize_obs:
            venv.obs_rms = copy.deepcopy(self.obs_rms)
            venv.epsilon = self.norm_epsilon
        return venv

    def input_bounds(self):
        """(low, high) of the policy input, in policy-input units (see `envs.policy_input_bounds`)."""
        return policy_input_bounds(
            self.config.env,
            self.config.normalize_obs,
            self.config.clip_obs,
            observation_space=self.model.observation_space,
        )

    @property
    def pixels(self) -> bool:
        """Image observations: the policy input is the frame scaled to [0, 1]."""
        return self.config.hp.policy == "cnn" or self.model.observation_space.dtype == np.uint8

    def raw_scale(self):
        """Policy-input units per raw observation unit ``[*obs]`` (see `threat.raw_scale`), or
        None where raw and policy-input units coincide (no normalization, no pixels)."""
        return raw_scale(self.obs_rms if self.config.normalize_obs else None, self.norm_epsilon, self.pixels)

    @property
    def input(self) -> PolicyInput:
        """What the policy reads: pixels or a vector, its bounds and raw-unit scale (`PolicyInput`)."""
        low, high = self.input_bounds()
        shape = tuple(self.model.observation_space.shape)
        features = feature_names(self.config.env, self.config.env_kwargs)
        if features and max(max(v) for v in features.values()) >= int(np.prod(shape, dtype=np.int64)):
            features = None  # a layout other than the env's documented one: indices only
        return PolicyInput(
            tuple(self.model.observation_space.shape),
            pixels=bool(self.pixels),
            low=low,
            high=high,
            raw_scale=self.raw_scale(),
            features=features,
        )

    def threat(self, eps: float, units: str = "policy", dims: Any = None, eps_dim: Any = None) -> ThreatModel:
        """The threat model at radius `eps` in `units`: ``policy`` (policy-input units) or
        ``raw`` (the env's raw observation units: a per-dimension box of radius
        ε / sqrt(σ_i² + 1e-8) under frozen normalization, ε/255 for pixels), inside the input bounds;
        `dims` (indices, ranges, feature names) and `eps_dim` (per-dimension ε multipliers) make
        it partial (`ThreatModel.restrict`)."""
        return self.input.threat(eps, units, dims, eps_dim)

    @property
    def recurrent(self) -> bool:
        """An LSTM policy: `act` carries its state from call to call (see `reset`, `end_episode`)."""
        return RecurrentVictim.handles(self.model.policy)

    def act(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for a batch of policy inputs ``[n_envs, *obs_shape]`` — one env step; an LSTM
        policy remembers the inputs it has read (state per env, reset by `end_episode`)."""
        if not self.recurrent:
            actions, _ = self.model.predict(obs, deterministic=deterministic)
            return actions
        n = len(obs)
        if getattr(self, "_starts", None) is None or len(self._starts) != n:
            self.reset(n)
        actions, self._lstm_state = self.model.predict(
            obs, state=self._lstm_state, episode_start=self._starts, deterministic=deterministic
        )
        self._starts = np.zeros(n, dtype=bool)
        return actions

    def reset(self, n: int = 1) -> None:
        """Forget what an LSTM policy has read: the next `act` starts every env's episode."""
        self._lstm_state, self._starts = None, np.ones(n, dtype=bool)

    def end_episode(self, i: int) -> dict:
        """Env i's episode ended: an LSTM policy starts the next one from a fresh state."""
        if getattr(self, "_starts", None) is not None:
            self._starts[i] = True
        return {}

    def victim(self):
        """The differentiable `Victim` view of this agent's policy (for attacks): the adapter its
        method registers (`MethodSpec.victim`), else the one for its policy class."""
        from ..algorithms import methods

        spec = methods().get(self.config.algo)
        adapter = spec.victim_adapter() if spec is not None else None
        victim = (adapter or adapter_for(self.model.policy, default=Victim))(self.model, self.input)
        victim.uid = self.run.uid if self.run is not None else None
        return victim

    def actor(self, deterministic: bool = True) -> _Actor:
        """This agent's own (clean) policy as the episode loop plays it (`envs.episodes.evaluate`):
        a callable on a batch of policy inputs, told when an episode ends (an LSTM's state)."""
        return _Actor(self, deterministic)

    def evaluate(
        self,
        episodes: int = 50,
        seed: int = 0,
        n_envs: int = 1,
        deterministic: bool = True,
        progress: bool = False,
        attack=None,
        vec_env: str = "dummy",
        observe=None,
    ) -> EvalResult:
        """Play `episodes` episodes on fresh evaluation envs seeded with `seed`.

        With an `attack` (see `acoe.attacks`), the victim acts deterministically on the
        attacked policy input and each episode records attack statistics in its extras.
        `vec_env` (``dummy`` | ``subproc``) does not change the episodes; an attack that reads
        the envs themselves (it overrides ``bind``, e.g. ``critical``) always gets ``dummy``.
        `observe(obs, active)` sees each env step's (clean) policy inputs before the policy acts
        (see `evaluation.evaluate`); it changes nothing about the episodes.
        """
        check_vec_env(vec_env)
        if episodes < 1:
            raise AcoeError(f"episodes must be positive, got {episodes}")
        if attack is not None:
            victim = self.victim()
            attack.check(victim)
            policy: AttackedPolicy | _Actor = AttackedPolicy(victim, attack)
        else:
            policy = self.actor(deterministic)
            self.reset(n_envs)
        if attack is not None and _reads_envs(attack):
            vec_env = "dummy"
        venv = self.make_env(n_envs=n_envs, seed=seed, episodes=episodes, vec_env=vec_env)
        try:
            if attack is not None:
                attack.bind(venv)
            return evaluate(policy, venv, episodes, progress=progress, observe=observe)
        finally:
            venv.close()


def _reads_envs(attack) -> bool:
    """Whether `attack` needs the evaluation envs in this process (its ``bind`` looks at them)."""
    from ..attacks.base import Attack

    return getattr(type(attack), "bind", Attack.bind) is not Attack.bind


class _Actor:
    """The agent's own (clean) policy for `evaluation.evaluate`, told when episodes end."""

    def __init__(self, agent: Agent, deterministic: bool):
        self.agent, self.deterministic = agent, deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, self.deterministic)

    def end_episode(self, i: int) -> dict:
        return self.agent.end_episode(i)


def load(path: str | Path, device: str = "auto", checkpoint: int | None = None) -> Agent:
    """Load a trained run: ``agent = acoe.load("runs/CartPole-v1_ppo_s0_...")``; `checkpoint`: the
    env step of a kept checkpoint to load instead of the newest."""
    return Agent.from_run(path, device=device, checkpoint=checkpoint)
