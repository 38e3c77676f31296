"""Environment factory: one place that knows every env family acoe supports.

Families and what the policy sees (the "policy input", the space attacks perturb):

* ``classic``  — gymnasium classic control (CartPole-v1, Pendulum-v1, ...): raw observation
  vectors, or normalized ones where the config turns normalization on.
* ``mujoco``   — gymnasium MuJoCo v5 (Hopper, Walker2d, HalfCheetah, Ant, InvertedPendulum,
  ...): observations normalized by a running mean/std (``VecNormalize``) and clipped to
  ±``clip_obs``; the statistics are frozen at evaluation and saved with the model.
* ``atari``    — ALE v5 with the standard DQN preprocessing (30 no-op reset, frame-skip 4 with
  max-pooling, 84×84 grey, 4 stacked frames, channel-first ``uint8 [4, 84, 84]``; life-loss
  termination and reward clipping in training only). The policy sees pixels scaled to [0, 1].
* ``highway``  — highway-env (highway-fast-v0, merge-v0, roundabout-v0, intersection-v0) with
  Kinematics observations and discrete meta-actions, as in the paper; normalized like MuJoCo.
  The Kinematics observation is computed by `acoe.envs.highway_observation` (highway-env's array
  without its pandas frames) and the simulation's hot loops by `acoe.envs.highway_fast`: highway-env's
  trajectories bit for bit, 2.5–4× more env steps/s.

Code outside the package adds a family with ``register_family`` (which ids it claims, the wrapper
that turns their observations into a policy input); an id no family claims is ``classic``.

``make_vec_env`` builds training and evaluation environments alike; ``policy_input_bounds``
gives the box the policy input lives in (for attacks), ``eps_presets`` the paper's ε values.
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np

from ..core.errors import AcoeError, suggest

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

FAMILIES = ("classic", "mujoco", "atari", "highway")

# The paper's highway domains are the v0 versions; gymnasium warns on every make that newer
# versions exist. That choice is deliberate, so the warning is noise for our users.
warnings.filterwarnings("ignore", message=r".*is out of date\. You should consider upgrading.*")

#: Short names accepted on the command line, mapped to their canonical ids.
ALIASES: dict[str, str] = {
    **{
        name: f"{name}-v5"
        for name in (
            "Hopper",
            "Walker2d",
            "HalfCheetah",
            "Ant",
            "InvertedPendulum",
            "InvertedDoublePendulum",
            "Humanoid",
            "Swimmer",
            "Reacher",
        )
    },
    **{name: f"ALE/{name}-v5" for name in ("Pong", "Freeway", "BankHeist", "RoadRunner", "Breakout")},
    **{f"{name}-v5": f"ALE/{name}-v5" for name in ("Pong", "Freeway", "BankHeist", "RoadRunner", "Breakout")},
    "highway-fast": "highway-fast-v0",
    "merge": "merge-v0",
    "roundabout": "roundabout-v0",
    "intersection": "intersection-v0",
    "CartPole": "CartPole-v1",
    "Pendulum": "Pendulum-v1",
}

#: The environments of the paper's tables (and the fast CPU cases), by family.
PAPER_ENVS: dict[str, tuple[str, ...]] = {
    "classic": ("CartPole-v1", "Pendulum-v1"),
    "mujoco": (
        "Hopper-v5",
        "Walker2d-v5",
        "HalfCheetah-v5",
        "Ant-v5",
        "InvertedPendulum-v5",
        "InvertedDoublePendulum-v5",
    ),
    "atari": ("ALE/Pong-v5", "ALE/Freeway-v5", "ALE/BankHeist-v5", "ALE/RoadRunner-v5"),
    "highway": ("highway-fast-v0", "merge-v0", "roundabout-v0", "intersection-v0"),
}

#: Evaluation and training ε of the paper (policy-input units): PGD 0.1, MAD 0.15, training 0.1.
PAPER_EPS: dict[str, float] = {"pgd": 0.1, "mad": 0.15, "train": 0.1}
#: Per-env ε used by the peers (SA-PPO, ATLA, WocaR, PA-AD) for MuJoCo, all attacks alike.
PEER_EPS: dict[str, float] = {"Hopper-v5": 0.075, "Walker2d-v5": 0.05, "HalfCheetah-v5": 0.15, "Ant-v5": 0.15}

_registered_extras = False


def _register_extras() -> None:
    """Register the ALE and highway-env ids with gymnasium (imports are slow, so lazily)."""
    global _registered_extras
    if _registered_extras:
        return
    import ale_py

    gym.register_envs(ale_py)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import highway_env  # noqa: F401  (registers its ids on import)
    _registered_extras = True


@dataclass(frozen=True)
class EnvInfo:
    """What acoe knows about an env id: its canonical id and family."""

    id: str
    family: str

    @property
    def is_pixels(self) -> bool:
        """Whether the policy input is pixels (Atari frames, scaled to [0, 1])."""
        return self.family == "atari"


@dataclass(frozen=True)
class EnvFamily:
    """A family added with `register_family`: `claims(spec)` says whether the gymnasium
    ``EnvSpec`` `spec` belongs to it; `wrapper(env)`, if given, wraps each of its envs right
    inside ``Monitor`` (so episode returns stay the env's own)."""

    name: str
    claims: Callable[[Any], bool]
    wrapper: Callable[[gym.Env], gym.Env] | None = None


#: Families added with `register_family`, by name, asked in registration order before an id falls
#: back to ``classic`` (the built-in families keep their ids).
REGISTERED_FAMILIES: dict[str, EnvFamily] = {}


def register_family(
    name: str,
    claims: Callable[[Any], bool],
    wrapper: Callable[[gym.Env], gym.Env] | None = None,
    aliases: dict[str, str] | None = None,
) -> EnvFamily:
    """Add env family `name` (see `EnvFamily`) and its short names `aliases` (name → id); the
    same name again replaces it only with a wrapper of the same name (a module imported twice).

    The wrapper must be picklable (a module-level class or function) for subprocess envs, whose
    processes must have imported the registering module too. Presets are read from
    ``presets/train/{preset}-{name}.yaml`` as for any family; without a file a method runs from
    its settings' defaults."""
    if name in FAMILIES:
        raise AcoeError(f"env family '{name}' is built in")
    old = REGISTERED_FAMILIES.get(name)
    if old is not None and getattr(old.wrapper, "__qualname__", None) != getattr(wrapper, "__qualname__", None):
        raise AcoeError(f"env family '{name}' is registered already, with another wrapper")
    family = EnvFamily(name, claims, wrapper)
    REGISTERED_FAMILIES[name] = family
    ALIASES.update(aliases or {})
    return family


def _family_of(env_id: str) -> str:
    spec = gym.spec(env_id)
    entry = str(spec.entry_point)
    if env_id.startswith("ALE/") or "ale_py" in entry:
        return "atari"
    if "gymnasium.envs.mujoco" in entry:
        return "mujoco"
    if "highway_env" in entry:
        return "highway"
    for family in REGISTERED_FAMILIES.values():
        if family.claims(spec):
            return family.name
    return "classic"


def env_info(name: str) -> EnvInfo:
    """Resolve a user-given env name (id or alias) or raise a one-line error with suggestions."""
    env_id = ALIASES.get(name, name)
    if env_id not in gym.registry:
        _register_extras()
    if env_id not in gym.registry:
        known = list(gym.registry) + list(ALIASES)
        raise AcoeError(f"unknown env '{name}'{suggest(name, known)}")
    return EnvInfo(id=env_id, family=_family_of(env_id))


def env_spaces(name: str, env_kwargs: dict[str, Any] | None = None) -> tuple[gym.Space, gym.Space]:
    """(observation space of the policy input, action space) without training anything."""
    venv = make_vec_env(name, n_envs=1, seed=0, training=False, env_kwargs=env_kwargs)
    try:
        return venv.observation_space, venv.action_space
    finally:
        venv.close()


class EpisodeSeeds(gym.Wrapper):
    """Reset each new episode with the next seed of a fixed list (then fall back to the env's RNG).

    Evaluation uses it so that episode k starts from the same state whatever the number of
    parallel envs or the attack — the basis of per-episode comparisons (``worst``).
    """

    def __init__(self, env: gym.Env, seeds: list[int]):
        super().__init__(env)
        self._seeds = list(seeds)

    def reset(self, *, seed=None, options=None):
        if self._seeds:
            seed = self._seeds.pop(0)
        return self.env.reset(seed=seed, options=options)


def episode_seed(seed: int, index: int) -> int:
    """The reset seed of evaluation episode `index` under evaluation seed `seed`."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def _make(env_id: str, kwargs: dict[str, Any], env_kwargs: dict[str, Any]) -> gym.Env:
    """``gymnasium.make`` with one-line errors for a missing optional dependency (naming what to
    install) and for user-given `env_kwargs` the env does not take."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            return gym.make(env_id, **kwargs)
    except gym.error.DependencyNotInstalled as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AcoeError(f"{env_id} needs an optional package that is not installed: {first}") from None
    except (TypeError, ValueError, gym.error.Error) as exc:
        if not env_kwargs:
            raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        first = first.split(" was raised from the environment creator")[0]
        raise AcoeError(f"env_kwargs {env_kwargs} are not accepted by {env_id}: {first}") from None


@dataclass(frozen=True)
class _EnvThunk:
    """Builds one env of a vectorized env: a plain picklable object (not a closure), so that
    subprocess envs can be built from it under any multiprocessing start method."""

    info: EnvInfo
    training: bool
    env_kwargs: dict[str, Any]
    render_mode: str | None = None
    seeds: tuple[int, ...] | None = None

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        info = self.info
        if info.family in ("atari", "highway"):  # a fresh subprocess has not registered them yet
            _register_extras()
        kwargs = dict(self.env_kwargs)
        if self.render_mode is not None:
            kwargs["render_mode"] = self.render_mode
        if info.family == "atari":
            # Frame skipping happens in the wrapper (with max-pooling); no sticky actions,
            # the convention of the robust-RL literature (NoFrameskip-v4).
            kwargs.setdefault("frameskip", 1)
            kwargs.setdefault("repeat_action_probability", 0.0)
        env = _make(info.id, kwargs, self.env_kwargs)
        if info.family == "highway":  # the same trajectories, faster (see the modules)
            from .highway_fast import use_fast_highway
            from .highway_isolation import VehicleParameters
            from .highway_observation import use_fast_kinematics

            env = VehicleParameters(use_fast_highway(use_fast_kinematics(env)))
        if self.seeds is not None:
            env = EpisodeSeeds(env, list(self.seeds))
        env = Monitor(env)  # inside the Atari wrapper: records true game returns
        if info.family not in FAMILIES:
            registered = REGISTERED_FAMILIES.get(info.family)
            if registered is None:  # a subprocess env whose process has not run the registration
                raise AcoeError(f"env family '{info.family}' is not registered in this process")
            if registered.wrapper is not None:
                env = registered.wrapper(env)
        if info.family == "atari":
            from stable_baselines3.common.atari_wrappers import AtariWrapper

            env = AtariWrapper(
                env,
                noop_max=30,
                frame_skip=4,
                screen_size=84,
                terminal_on_life_loss=self.training,
                clip_reward=self.training,
            )
        return env


def _single_env_thunk(
    info: EnvInfo, training: bool, env_kwargs: dict[str, Any], render_mode: str | None, seeds: list[int] | None = None
) -> _EnvThunk:
    """A picklable zero-argument callable that builds one env (see `_EnvThunk`)."""
    return _EnvThunk(
        info, training, dict(env_kwargs), render_mode, None if seeds is None else tuple(int(s) for s in seeds)
    )


#: How the envs of a vectorized env run: ``dummy`` one after another in this process,
#: ``subproc`` each in its own process (SB3 ``SubprocVecEnv``). Results are the same.
VEC_ENVS = ("dummy", "subproc")
#: Start method of subprocess envs: they are forked from a clean server process, not from this
#: one, whose torch threads make plain ``fork`` unsafe.
SUBPROC_START_METHOD = "forkserver"


def check_vec_env(vec_env: Any) -> str:
    """`vec_env` if it is one of `VEC_ENVS`, else a one-line AcoeError."""
    if vec_env not in VEC_ENVS:
        raise AcoeError(f"unknown vec_env '{vec_env}' (use {' or '.join(VEC_ENVS)})")
    return vec_env


def _start_method() -> str:
    import multiprocessing as mp

    if SUBPROC_START_METHOD not in mp.get_all_start_methods():
        return "spawn"
    # the env server imports these once; each env process is forked from it ready to go
    mp.get_context(SUBPROC_START_METHOD).set_forkserver_preload(
        ["__main__", "stable_baselines3.common.vec_env.subproc_vec_env", "acoe.envs.factory"]
    )
    return SUBPROC_START_METHOD


def _subproc_vec_env(thunks: list[_EnvThunk]):
    """A ``SubprocVecEnv`` of `thunks` that returns what ``DummyVecEnv`` would (see
    `_as_dummy_class`). An env that cannot be built fails here as it would in this process."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    try:
        venv = SubprocVecEnv([_InSubprocess(t) for t in thunks], start_method=_start_method())
    except (EOFError, ConnectionError):
        thunks[0]().close()  # raises the env's own one-line error where it is one
        raise AcoeError(
            "an env process failed to start (see the traceback above); vec_env dummy runs the envs in this process"
        ) from None
    return _as_dummy_class()(venv)


@dataclass(frozen=True)
class _InSubprocess:
    """`thunk` run in an env process: an AcoeError (bad input, reproduced and reported by the
    parent) ends the process quietly instead of printing a traceback."""

    thunk: _EnvThunk

    def __call__(self) -> gym.Env:
        try:
            return self.thunk()
        except AcoeError:
            os._exit(1)


@functools.cache
def _as_dummy_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class AsDummy(VecEnvWrapper):
        """Subprocess envs made to return exactly what ``DummyVecEnv`` returns: observations in
        the observation space's dtype, rewards as float32 (``[n_envs]``) and infos as a list.
        ``SubprocVecEnv`` stacks whatever the envs return (float64 rewards), which would change
        normalized rewards and evaluation returns in their last bits."""

        def __init__(self, venv):
            super().__init__(venv)
            space = venv.observation_space
            self._obs_dtype = (
                getattr(space, "dtype", None) if not isinstance(space, gym.spaces.Dict | gym.spaces.Tuple) else None
            )

        def _obs(self, obs):
            return obs if self._obs_dtype is None else np.asarray(obs, dtype=self._obs_dtype)

        def reset(self):
            return self._obs(self.venv.reset())

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            return self._obs(obs), np.asarray(rewards, dtype=np.float32), dones, list(infos)

    return AsDummy


def make_vec_env(
    name: str,
    n_envs: int = 1,
    seed: int | None = 0,
    training: bool = True,
    normalize_obs: bool = False,
    normalize_reward: bool = False,
    clip_obs: float = 10.0,
    gamma: float = 0.99,
    env_kwargs: dict[str, Any] | None = None,
    render_mode: str | None = None,
    episode_seeds: list[list[int]] | None = None,
    vec_env: str = "dummy",
):
    """A vectorized env whose observations are the policy input's source.

    `vec_env`: ``dummy`` (``DummyVecEnv``, envs stepped in turn in this process) or ``subproc``
    (``SubprocVecEnv``, one process per env, for envs slow to step such as highway or MuJoCo);
    both give the same observations, rewards and episodes for the same seeds.
    MuJoCo/highway/classic with ``normalize_obs``: wrapped in ``VecNormalize`` (observations
    clipped to ±``clip_obs``; in evaluation, ``training=False`` freezes the statistics and
    leaves rewards raw). Atari: frame-stacked and channel-first, ``uint8 [n_envs, 4, 84, 84]``.
    `episode_seeds[i]` fixes the reset seed of each of env i's episodes, in order.
    """
    check_vec_env(vec_env)
    info = env_info(name)
    if n_envs < 1:
        raise AcoeError(f"n_envs must be positive, got {n_envs}")
    if episode_seeds is not None and len(episode_seeds) != n_envs:
        raise AcoeError(f"episode_seeds needs one list per env ({n_envs}), got {len(episode_seeds)}")
    from stable_baselines3.common.vec_env import VecFrameStack, VecTransposeImage

    from .vec_fast import vec_classes

    dummy_cls, normalize_cls = vec_classes()  # SB3's bits without its per-step copies

    thunks = [
        _single_env_thunk(
            info, training, env_kwargs or {}, render_mode, None if episode_seeds is None else episode_seeds[i]
        )
        for i in range(n_envs)
    ]
    if vec_env == "subproc":
        venv = _subproc_vec_env(thunks)
    else:
        # SB3 annotates a list of callables (invariant): each thunk is a Callable[[], gym.Env]
        venv = dummy_cls(cast(list[Callable[[], gym.Env]], thunks))
    if seed is not None:
        venv.seed(seed)
    if info.family == "atari":
        venv = VecTransposeImage(VecFrameStack(venv, n_stack=4))
    elif normalize_obs or normalize_reward:
        venv = normalize_cls(
            venv,
            training=training,
            norm_obs=normalize_obs,
            norm_reward=normalize_reward and training,
            clip_obs=clip_obs,
            gamma=gamma,
        )
    return venv


def policy_input_bounds(
    name: str, normalize_obs: bool, clip_obs: float = 10.0, observation_space: gym.Space | None = None
):
    """(low, high) of the policy input, broadcastable to one observation, or (None, None).

    Units are policy-input units: ±clip_obs for normalized observations, [0, 1] for Atari
    pixels, else the observation space's own finite bounds.
    """
    info = env_info(name)
    if info.is_pixels:
        return 0.0, 1.0
    if normalize_obs:
        return -float(clip_obs), float(clip_obs)
    space = observation_space
    if space is None:
        space, _ = env_spaces(name)
    if isinstance(space, gym.spaces.Box) and np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
        return space.low.astype(np.float32), space.high.astype(np.float32)
    return None, None


def eps_presets(name: str) -> dict[str, dict[str, float]]:
    """ε presets for an env, in policy-input units: ``paper`` always, ``peers`` for MuJoCo."""
    info = env_info(name)
    presets = {"paper": dict(PAPER_EPS)}
    if info.id in PEER_EPS:
        e = PEER_EPS[info.id]
        presets["peers"] = {"pgd": e, "mad": e, "train": e}
    return presets


#: MuJoCo v5 observation layouts (gymnasium's documented order, default options): qpos without
#: the x-coordinate, then qvel. A joint's angle is ``<joint>_angle``, its angular velocity ``<joint>_vel``.
_MUJOCO_FEATURES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "Hopper-v5": (
        ("z", "torso_angle", "thigh_angle", "leg_angle", "foot_angle"),
        ("vx", "vz", "torso_vel", "thigh_vel", "leg_vel", "foot_vel"),
    ),
    "Walker2d-v5": (
        ("z", "torso_angle", "thigh_angle", "leg_angle", "foot_angle")
        + ("thigh_left_angle", "leg_left_angle", "foot_left_angle"),
        (
            "vx",
            "vz",
            "torso_vel",
            "thigh_vel",
            "leg_vel",
            "foot_vel",
            "thigh_left_vel",
            "leg_left_vel",
            "foot_left_vel",
        ),
    ),
}


def feature_names(name: str, env_kwargs: dict[str, Any] | None = None) -> dict[str, tuple[int, ...]] | None:
    """The env's feature names → indices of the flattened policy input, or None where acoe knows
    no names (indices only).

    MuJoCo (Hopper-v5, Walker2d-v5): each observation entry by name (``z``, ``torso_angle``, ...,
    ``vx``, ``thigh_vel``, ...) and the groups ``qpos`` (positions and angles) and ``qvel``
    (velocities). Highway (Kinematics observations, ``[vehicles, features]`` flattened row by
    row; row 0 is the ego vehicle): ``<row>.<feature>`` with rows ``ego``, ``v1``, ``v2``, ...;
    a feature alone (``vx``) is that column in every row, a row alone (``ego``, ``v2``) the whole
    row, ``others`` every row but the ego's and ``others.<feature>`` that column in those rows.
    Highway names come from the env's observation config (`env_kwargs` included).
    """
    import json

    return _feature_names(name, json.dumps(env_kwargs or {}, sort_keys=True, default=str))


@functools.lru_cache(maxsize=32)
def _feature_names(name: str, kwargs_json: str) -> dict[str, tuple[int, ...]] | None:
    import json

    env_kwargs = json.loads(kwargs_json)
    info = env_info(name)
    if info.id in _MUJOCO_FEATURES:
        if env_kwargs:  # options such as exclude_current_positions_from_observation change the layout
            return None
        qpos, qvel = _MUJOCO_FEATURES[info.id]
        names = {n: (i,) for i, n in enumerate(qpos + qvel)}
        return {**names, "qpos": tuple(range(len(qpos))), "qvel": tuple(range(len(qpos), len(qpos) + len(qvel)))}
    if info.family != "highway":
        return None
    env = gym.make(info.id, **(env_kwargs or {}))
    try:
        obs_type = getattr(env.unwrapped, "observation_type", None)  # highway-env's observation object
        features, rows = getattr(obs_type, "features", None), getattr(obs_type, "vehicles_count", None)
        shape = env.observation_space.shape
    finally:
        env.close()
    if not features or rows is None or shape is None or tuple(shape) != (rows, len(features)):
        return None  # not a Kinematics observation
    width = len(features)
    row_names = ["ego"] + [f"v{r}" for r in range(1, rows)]
    out: dict[str, tuple[int, ...]] = {}
    for r, row in enumerate(row_names):
        for j, f in enumerate(features):
            out[f"{row}.{f}"] = (r * width + j,)
    for j, f in enumerate(features):
        out[f] = tuple(r * width + j for r in range(rows))
        out[f"others.{f}"] = tuple(r * width + j for r in range(1, rows))
    for r, row in enumerate(row_names):
        out[row] = tuple(range(r * width, (r + 1) * width))
    out["others"] = tuple(range(width, rows * width))
    return out
