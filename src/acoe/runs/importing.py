"""Bring your own policy: turn a stable-baselines3 model into an acoe run directory.

``acoe import --env ENV --model model.zip [--vecnormalize vecnormalize.pkl]`` (or an RL
Baselines3 Zoo run folder) writes a normal, finished run directory — ``run.json``,
``config.yaml`` and one checkpoint holding byte-for-byte copies of the given files with their
manifest — that `acoe.load`, ``acoe evaluate``, ``acoe attack train`` and ``acoe render`` open
like any trained run.

What is recorded:

* ``algo``: ``sb3-<name>`` (``sb3-ppo``, ``sb3-a2c``, ``sb3-dqn``, ``sb3-sac``, ``sb3-td3``,
  ``sb3-ddpg``, ``sb3-trpo``, ``sb3-ppo-lstm``): the SB3 class that loads the model;
  `ImportedParams` holds what evaluation needs of it (policy type, γ).
* the policy input: with a ``vecnormalize.pkl`` whose ``norm_obs`` is on, ``normalize_obs:
  true`` and its ``clip_obs`` — evaluation normalizes with the file's frozen statistics;
  otherwise ``normalize_obs: false`` — raw observations, for every env family (MuJoCo
  included, where acoe's own runs normalize).
* ``run.json``: ``status: finished``, ``steps_done`` = the model's ``num_timesteps`` and
  ``imported_from`` with each source file's path and SHA-256.

Every check (files, algorithm, observation and action spaces, normalization statistics, the
output directory) runs before anything is written; the run is assembled under a temporary
name and renamed into place, so a refused or failed import leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
import time
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..core.errors import AcoeError, suggest
from .imported import (  # noqa: F401  (the import command names these too)
    ALIASES,
    IMPORTED_ALGOS,
    PREFIX,
    SUPPORTED,
    UNSUPPORTED,
    ImportedParams,
    imported_config_from_dict,
    is_imported,
    load_model,
    sb3_class,
)

_SUPPORTED_LINE = "supported: " + ", ".join(SUPPORTED)


# -- reading the source ---------------------------------------------------------------------
def read_zip_data(path: Path) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 model zip; one-line errors for anything else."""
    if not path.exists():
        raise AcoeError(f"model file not found: {path}")
    if not path.is_file():
        raise AcoeError(f"model {path} is not a file")
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except KeyError:
        raise AcoeError(f"{path} is not a stable-baselines3 model (no 'data' in the zip)") from None
    except (zipfile.BadZipFile, OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise AcoeError(f"{path} is not a readable stable-baselines3 model zip ({type(exc).__name__})") from None
    if not isinstance(data, dict):
        raise AcoeError(f"{path} is not a stable-baselines3 model (its 'data' is not a mapping)")
    return data


def detect_algo(data: dict[str, Any]) -> tuple[list[str], str]:
    """(candidate ``--algo`` names, policy module) from a model's ``data``: the policy class's
    module names the family, algorithm-specific keys tell PPO, A2C and TRPO apart."""
    pc = data.get("policy_class")
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    if module == "stable_baselines3.common.policies":
        if "cg_max_steps" in data:
            return ["trpo"], module
        if "clip_range" in data:
            return ["ppo"], module
        if "n_steps" in data and "buffer_size" not in data:
            return ["a2c"], module
        return ["ppo", "a2c", "trpo"], module
    if module == "stable_baselines3.dqn.policies":
        return ["dqn"], module
    if module == "stable_baselines3.sac.policies":
        return ["sac"], module
    if module == "stable_baselines3.td3.policies":
        ddpg = data.get("policy_delay") == 1 and data.get("target_noise_clip") == 0.0
        return ["ddpg" if ddpg else "td3"], module
    if module.startswith("sb3_contrib.common.recurrent"):
        return ["ppo_lstm"], module
    for key, label in UNSUPPORTED.items():
        if module.startswith(f"sb3_contrib.{key}"):
            raise AcoeError(f"{label} policies cannot be imported; {_SUPPORTED_LINE}")
    return [], module


def resolve_algo(given: str | None, data: dict[str, Any], path: Path, hint: str | None = None) -> str:
    """The ``--algo`` name to load `path` with: the given one (checked against the zip) or the
    one the zip names; `hint` (a Zoo folder's algorithm) settles an ambiguous zip."""
    found, module = detect_algo(data)
    if given is not None:
        name = ALIASES.get(given.lower(), given.lower())
        if name in UNSUPPORTED:
            raise AcoeError(f"--algo {given}: {UNSUPPORTED[name]} policies cannot be imported; {_SUPPORTED_LINE}")
        if name not in SUPPORTED:
            raise AcoeError(f"unknown --algo '{given}'{suggest(given, list(SUPPORTED))}; {_SUPPORTED_LINE}")
        if found and name not in found and not {name, *found} <= {"td3", "ddpg"}:
            raise AcoeError(
                f"{path} looks like a {'/'.join(found)} model ({module}), not {name}; "
                f"drop --algo or pass --algo {found[0]}"
            )
        return name
    if hint is not None:
        hint = ALIASES.get(hint.lower(), hint.lower())
        if hint in found:
            return hint
    if len(found) == 1:
        return found[0]
    what = f"it could be {' or '.join(found)}" if found else f"its policy class ({module or 'unknown'}) names none"
    raise AcoeError(f"cannot tell which algorithm trained {path} ({what}); pass --algo ({', '.join(SUPPORTED)})")


@dataclass
class Source:
    """The files of one import: the model zip, its VecNormalize pickle (if any), a Zoo folder."""

    model: Path
    vecnormalize: Path | None = None
    zoo: Path | None = None
    algo_hint: str | None = None


def find_zoo(folder: Path) -> Source:
    """The model and normalization files of an RL Zoo run folder (``logs/ALGO/ENV_N/``).

    The model is ``ENV.zip`` (the final model, the Zoo's default) or else ``best_model.zip`` or
    else the folder's only zip; the statistics are ``ENV/vecnormalize.pkl`` (or the one
    ``*/vecnormalize.pkl``, or ``vecnormalize.pkl`` beside the model). The parent folder's name
    (``ppo``, ``sac``, ...) breaks a tie between algorithms with the same policy class.
    """
    if not folder.is_dir():
        raise AcoeError(f"Zoo folder not found: {folder}")
    stem = re.sub(r"_\d+$", "", folder.name)
    zips = sorted(p for p in folder.glob("*.zip") if p.is_file())
    model = next((p for p in (folder / f"{stem}.zip", folder / "best_model.zip") if p.is_file()), None)
    if model is None:
        finals = [p for p in zips if not re.fullmatch(r"rl_model_\d+_steps\.zip", p.name)]
        if len(finals) != 1:
            listed = ", ".join(p.name for p in zips) or "none"
            raise AcoeError(
                f"cannot tell which model of Zoo folder {folder} to import (zips: {listed}); pass --model FILE.zip"
            )
        model = finals[0]
    own = folder / stem / "vecnormalize.pkl"
    norm: Path | None = own
    if not own.is_file():
        nested = sorted(p for p in folder.glob("*/vecnormalize.pkl") if p.is_file())
        if len(nested) > 1:
            raise AcoeError(
                f"Zoo folder {folder} holds several vecnormalize.pkl "
                f"({', '.join(str(p.relative_to(folder)) for p in nested)}); pass --vecnormalize"
            )
        beside = folder / "vecnormalize.pkl"
        norm = nested[0] if nested else (beside if beside.is_file() else None)
    hint = folder.parent.name.lower()
    return Source(model, norm, folder, hint if ALIASES.get(hint, hint) in SUPPORTED else None)


def _describe(space: gym.Space) -> str:
    if isinstance(space, gym.spaces.Box):
        return f"Box{tuple(space.shape)} {space.dtype}"
    if isinstance(space, gym.spaces.Discrete):
        return f"Discrete({space.n})"
    return type(space).__name__


def space_mismatch(model_space: gym.Space, env_space: gym.Space) -> str | None:
    """Why `model_space` differs from `env_space` (shape, dtype, bounds; n), or None."""
    if not isinstance(model_space, gym.Space):
        return f"it holds {type(model_space).__name__}, not a gymnasium space"
    if type(model_space) is not type(env_space):
        return f"{_describe(model_space)} vs {_describe(env_space)}"
    if isinstance(env_space, gym.spaces.Box):
        assert isinstance(model_space, gym.spaces.Box)  # the same type (checked above)
        if model_space.shape != env_space.shape:
            return f"shape {tuple(model_space.shape)} vs {tuple(env_space.shape)}"
        if model_space.dtype != env_space.dtype:
            return f"dtype {model_space.dtype} vs {env_space.dtype}"
        for side in ("low", "high"):
            a, b = getattr(model_space, side), getattr(env_space, side)
            if not np.array_equal(a, b):
                i = int(np.flatnonzero(np.asarray(a != b).ravel())[0])
                return f"{side} bound {a.ravel()[i]:g} vs {b.ravel()[i]:g} (coordinate {i})"
        return None
    if isinstance(env_space, gym.spaces.Discrete):
        assert isinstance(model_space, gym.spaces.Discrete)  # the same type (checked above)
        if model_space.n != env_space.n or model_space.start != env_space.start:
            return f"Discrete({model_space.n}) vs Discrete({env_space.n})"
        return None
    return f"{_describe(env_space)} spaces are not supported"


def _check_policy(name: str, model, path: Path) -> None:
    """The loaded policy is one acoe's victims understand."""
    policy = model.policy
    if getattr(policy, "use_sde", False) or getattr(model, "use_sde", False):
        raise AcoeError(f"{path}: policies trained with gSDE are not supported as victims")
    if name in ("sac", "td3", "ddpg"):
        from stable_baselines3.sac.policies import SACPolicy
        from stable_baselines3.td3.policies import TD3Policy

        if not isinstance(policy, SACPolicy if name == "sac" else TD3Policy):
            raise AcoeError(f"{path}: a {type(policy).__name__} is not a {name} policy acoe can attack")
    elif name == "dqn":
        if not hasattr(policy, "q_net"):
            raise AcoeError(f"{path}: a {type(policy).__name__} is not a DQN policy")
    elif not hasattr(policy, "action_net"):
        raise AcoeError(f"{path}: a {type(policy).__name__} is not an actor-critic policy")


def _load_vecnormalize(path: Path, obs_shape: tuple[int, ...], family: str):
    """(normalizes observations, clip_obs) of a VecNormalize pickle, checked against the env
    (its ε travels in the pickle, which the run keeps and evaluation reads)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from .agent import load_normalizer_stats

    if not path.is_file():
        raise AcoeError(f"normalization statistics not found: {path}")
    norm = load_normalizer_stats(path)
    if not isinstance(norm, VecNormalize):
        raise AcoeError(f"{path} is not a saved VecNormalize (it holds {type(norm).__name__})")
    norm_obs = bool(getattr(norm, "norm_obs", True))
    if not norm_obs:
        return False, 10.0
    rms = getattr(norm, "obs_rms", None)
    if isinstance(rms, dict) or not hasattr(rms, "mean"):
        raise AcoeError(f"{path} normalizes dict observations, which acoe's envs do not have")
    assert rms is not None  # it has a mean
    if tuple(np.shape(rms.mean)) != tuple(obs_shape) or tuple(np.shape(rms.var)) != tuple(obs_shape):
        raise AcoeError(
            f"{path} holds statistics of shape {tuple(np.shape(rms.mean))}, but the env's "
            f"observations have shape {tuple(obs_shape)}"
        )
    if family == "atari":
        raise AcoeError(f"{path} normalizes observations, but acoe's Atari policies read raw frames")
    if not (np.all(np.isfinite(rms.mean)) and np.all(np.isfinite(rms.var)) and np.all(np.asarray(rms.var) >= 0)):
        raise AcoeError(f"{path} holds non-finite or negative statistics")
    clip = float(norm.clip_obs)
    if not clip > 0:
        raise AcoeError(f"{path} has clip_obs {clip}; it must be positive")
    if not float(getattr(norm, "epsilon", 1e-8)) >= 0:
        raise AcoeError(f"{path} has a negative epsilon")
    return True, clip


def default_out(env_id: str, algo: str) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / f"{env_id.replace('/', '-')}_{algo}_imported_{stamp}-{uuid.uuid4().hex[:4]}"


@dataclass
class Imported:
    """The outcome of `import_policy`: the run directory and what went into it."""

    run: Any
    algo: str
    steps: int
    normalized: bool
    source: Source


def import_policy(
    env: str,
    model: str | Path | None = None,
    vecnormalize: str | Path | None = None,
    algo: str | None = None,
    out: str | Path | None = None,
    zoo: str | Path | None = None,
) -> Imported:
    """Make a finished run directory from an SB3 model (see the module docstring)."""
    from ..envs.factory import env_info, make_vec_env
    from .config import TrainConfig, validate

    info = env_info(env)
    if model is not None and zoo is not None:
        raise AcoeError("pass either --model or --zoo, not both")
    if model is None and zoo is None:
        raise AcoeError("--model model.zip (or a Zoo folder, or --zoo FOLDER) is required")
    given = zoo if zoo is not None else model
    assert given is not None  # one of them (checked above)
    where = Path(given)
    source = find_zoo(where) if zoo is not None or where.is_dir() else Source(where)
    if vecnormalize is not None:
        source.vecnormalize = Path(vecnormalize)
        if not source.vecnormalize.is_file():
            raise AcoeError(f"normalization statistics not found: {source.vecnormalize}")
    data = read_zip_data(source.model)
    name = resolve_algo(algo, data, source.model, source.algo_hint)
    recorded = SUPPORTED[name][0]
    target = Path(out) if out is not None else default_out(info.id, recorded)
    if target.exists() or target.is_symlink():
        raise AcoeError(f"output directory {target} exists already; choose another --out")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise AcoeError(f"cannot create {target}: {parent} is not a directory")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise AcoeError(f"cannot create {target}: {parent} is not writable")
            break

    sb3_model = load_model(name, source.model, device="cpu")
    _check_policy(name, sb3_model, source.model)
    venv = make_vec_env(info.id, n_envs=1, seed=0, training=False)
    try:
        env_obs, env_act = venv.observation_space, venv.action_space
    finally:
        venv.close()
    for what, ms, es in (
        ("observation", sb3_model.observation_space, env_obs),
        ("action", sb3_model.action_space, env_act),
    ):
        why = space_mismatch(ms, es)
        if why is not None:
            raise AcoeError(f"{source.model} does not fit {info.id}: its {what} space differs ({why})")
    normalized, clip_obs = False, 10.0
    if source.vecnormalize is not None:
        normalized, clip_obs = _load_vecnormalize(source.vecnormalize, env_obs.shape, info.family)
    steps = int(sb3_model.num_timesteps)
    if steps < 1:
        raise AcoeError(f"{source.model} has num_timesteps {steps}: it was saved before any training")
    seed = sb3_model.seed if isinstance(sb3_model.seed, int) and sb3_model.seed >= 0 else 0
    pixels = isinstance(env_obs, gym.spaces.Box) and env_obs.dtype == np.uint8 and len(env_obs.shape) == 3
    hp = ImportedParams(
        policy="cnn" if pixels else "mlp", gamma=float(getattr(sb3_model, "gamma", 0.99)), sb3_class=SUPPORTED[name][2]
    )
    cfg = TrainConfig(
        env=info.id,
        algo=recorded,
        steps=steps,
        seed=seed,
        device="auto",
        n_envs=max(int(getattr(sb3_model, "n_envs", 1) or 1), 1),
        normalize_obs=normalized,
        normalize_reward=False,
        clip_obs=clip_obs,
        checkpoint_every=steps,
        keep_checkpoints=1,
        save_replay_buffer=False,
        hp=hp,
    )
    validate(cfg)
    policy = type(sb3_model.policy)
    run = _write_run(target, cfg, source, steps, f"{policy.__module__}.{policy.__qualname__}")
    return Imported(run, recorded, steps, normalized, source)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_run(target: Path, cfg, source: Source, steps: int, policy_class: str):
    """Assemble the run under a temporary name beside `target`, check it opens, rename it;
    `policy_class` is the model's policy class, ``module.QualifiedName``."""
    from . import rundir as rd
    from .agent import Agent

    missing = next((p for p in reversed([target.parent, *target.parent.parents]) if not p.exists()), None)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.import-"))
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        run = rd.RunDir.create(tmp, cfg)
        ckpt = tmp / rd.CHECKPOINTS / f"step-{steps:012d}"
        ckpt.mkdir()
        files = {rd.MODEL_FILE: source.model}
        if source.vecnormalize is not None:
            files[rd.NORM_FILE] = source.vecnormalize
        for dest, src in files.items():
            shutil.copyfile(src, ckpt / dest)
        digests = {p.name: rd.sha256(p) for p in sorted(ckpt.iterdir())}
        manifest = {"steps": steps, "files": digests, "created_at": time.time()}
        rd.atomic_write_text(ckpt / rd.MANIFEST, json.dumps(manifest, indent=2) + "\n")
        provenance = {
            "model": str(source.model.resolve()),
            "model_sha256": digests[rd.MODEL_FILE],
            "vecnormalize": str(source.vecnormalize.resolve()) if source.vecnormalize is not None else None,
            "vecnormalize_sha256": digests.get(rd.NORM_FILE),
            "zoo_folder": str(source.zoo.resolve()) if source.zoo is not None else None,
            "sb3_class": cfg.hp.sb3_class,
            "sb3_version": _zip_version(source.model),
            "policy_class": policy_class,
            "imported_at": time.time(),
        }
        run.save_meta(name=target.name, status="finished", steps_done=steps, imported_from=provenance)
        Agent.from_run(tmp, device="cpu").victim()  # it opens as a run and as a victim
        if target.exists():
            raise AcoeError(f"output directory {target} appeared meanwhile; choose another --out")
        os.rename(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if missing is not None:
            shutil.rmtree(missing, ignore_errors=True)
        raise
    return rd.RunDir.open(target)


def _zip_version(path: Path) -> str | None:
    """The stable-baselines3 version that saved the zip, where it says."""
    try:
        with zipfile.ZipFile(path) as z:
            return z.read("_stable_baselines3_version").decode().strip() or None
    except (KeyError, OSError, zipfile.BadZipFile, UnicodeDecodeError):
        return None
