"""Training configuration: dataclasses, versioned YAML presets, ``--set`` overrides, validation.

A configuration is flat for the user: every key is either a field of `TrainConfig` (run-level:
env, steps, seed, normalization, checkpoints) or a field of the algorithm's hyperparameter
dataclass (e.g. `PPOParams.learning_rate`). Resolution order, last wins:

    dataclass defaults < preset ``defaults`` < preset ``envs[ENV]`` < ``--config FILE`` < ``--set``

Presets live in ``acoe/presets/train/{algo}-{family}.yaml`` with a ``version`` number that is
recorded in every run's resolved config.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from ..algorithms import get_algo
from ..core.coercion import coerce as _coerce
from ..core.coercion import field_types as _field_types
from ..core.errors import AcoeError, suggest
from ..envs.factory import check_vec_env, env_info


@dataclass
class TrainConfig:
    """Run-level settings; `hp` holds the algorithm's hyperparameters."""

    env: str = field(metadata={"help": "environment id (canonical, e.g. Hopper-v5, ALE/Pong-v5)"})
    algo: str = field(metadata={"help": "algorithm name (see `acoe train --help`)"})
    steps: int = field(default=100_000, metadata={"help": "total environment steps"})
    seed: int = field(default=0, metadata={"help": "random seed (torch, numpy, envs)"})
    device: str = field(default="auto", metadata={"help": "auto | cpu | cuda[:N]"})
    n_envs: int = field(default=1, metadata={"help": "parallel training envs"})
    vec_env: str = field(
        default="dummy",
        metadata={
            "help": "dummy (envs stepped in turn in this process) | subproc "
            "(one process per env; faster for slow envs such as highway "
            "or MuJoCo); the same results either way"
        },
    )
    normalize_obs: bool = field(default=False, metadata={"help": "running mean/std observation normalization"})
    normalize_reward: bool = field(default=False, metadata={"help": "return-based reward scaling in training"})
    clip_obs: float = field(default=10.0, metadata={"help": "clip normalized observations to ±clip_obs"})
    checkpoint_every: int = field(default=50_000, metadata={"help": "steps between checkpoints"})
    keep_checkpoints: int = field(default=2, metadata={"help": "how many recent checkpoints to keep"})
    save_replay_buffer: bool = field(
        default=True, metadata={"help": "off-policy: save the replay buffer with checkpoints (for exact resume)"}
    )
    env_kwargs: dict = field(default_factory=dict, metadata={"help": "keyword arguments for gymnasium.make"})
    preset: str = field(default="", metadata={"help": "preset file the defaults came from (set automatically)"})
    preset_version: int = field(default=0, metadata={"help": "version of that preset (set automatically)"})
    hp: Any = None

    def to_dict(self) -> dict[str, Any]:
        """Flat dict of every key (run-level and hyperparameters), as saved in config.yaml."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "hp"}
        out.update(dataclasses.asdict(self.hp))
        return out


RUN_KEYS = tuple(f.name for f in dataclasses.fields(TrainConfig) if f.name not in ("hp", "env", "algo"))
_AUTO_KEYS = ("preset", "preset_version")

#: Largest seed: numpy's legacy seeding (which SB3 uses) takes 32-bit seeds.
MAX_SEED = 2**32 - 1
_INF = float("inf")

#: Allowed values of the numeric config keys, as (low, low included, high, high included);
#: a key an algorithm does not have is skipped. Floats must also be finite.
RANGES: dict[str, tuple[float, bool, float, bool]] = {
    # run-level
    "steps": (1, True, _INF, False),
    "seed": (0, True, MAX_SEED, True),
    "n_envs": (1, True, _INF, False),
    "clip_obs": (0, False, _INF, False),
    "checkpoint_every": (1, True, _INF, False),
    "keep_checkpoints": (1, True, _INF, False),
    # PPO and its variants
    "learning_rate": (0, False, _INF, False),
    "n_steps": (1, True, _INF, False),
    "n_minibatches": (1, True, _INF, False),
    "n_epochs": (1, True, _INF, False),
    "gamma": (0, False, 1, True),
    "gae_lambda": (0, False, 1, True),
    "clip_range": (0, False, _INF, False),
    "ent_coef": (0, True, _INF, False),
    "vf_coef": (0, True, _INF, False),
    "max_grad_norm": (0, False, _INF, False),
    "log_std_init": (-_INF, False, _INF, False),
    "lstm_hidden_size": (1, True, _INF, False),
    "n_lstm_layers": (1, True, _INF, False),
    "history_topk": (1, True, _INF, False),
    # DQN and δ-DQN
    "buffer_size": (1, True, _INF, False),
    "learning_starts": (0, True, _INF, False),
    "batch_size": (1, True, _INF, False),
    "tau": (0, False, 1, True),
    "train_freq": (1, True, _INF, False),
    "target_update_interval": (1, True, _INF, False),
    "exploration_fraction": (0, True, 1, True),
    "exploration_initial_eps": (0, True, 1, True),
    "exploration_final_eps": (0, True, 1, True),
    "belief_fraction": (0, False, 1, True),
    # C-ACoE (ε in policy-input units)
    "robust_lambda": (0, True, _INF, False),
    "neighbours": (1, True, _INF, False),
    "belief_eps": (0, True, _INF, False),
    "pgd_steps": (0, True, _INF, False),
    "pgd_step": (0, False, _INF, False),
    "temperature": (0, False, _INF, False),
    "delta_lr": (0, False, _INF, False),
    "reward_lr": (0, False, _INF, False),
    "reward_epochs": (1, True, _INF, False),
    "reward_buffer": (1, True, _INF, False),
    "lambda_warmup": (0, True, 1, True),
    "smoothness_coef": (0, True, _INF, False),
    "smoothness_eps": (0, True, _INF, False),
    "smoothness_steps": (0, True, _INF, False),
    "smoothness_warmup": (0, True, 1, True),
}
#: Keys holding hidden-layer sizes: every entry at least 1.
LAYER_KEYS = ("pi_layers", "vf_layers", "net_arch", "delta_layers", "reward_layers")


def _range_text(low: float, low_in: bool, high: float, high_in: bool, integer: bool) -> str:
    """'positive', 'non-negative', 'at most 5' or interval notation such as '(0, 1]'."""
    if high == _INF:
        if low == -_INF:
            return "finite"
        if (low == 0 and not low_in) or (integer and low == 1 and low_in):
            return "positive"
        if low == 0 and low_in:
            return "non-negative"
        return f"{'≥' if low_in else '>'} {_num(low)}"
    return f"in {'[' if low_in else '('}{_num(low)}, {_num(high)}{']' if high_in else ')'}"


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def check_range(key: str, value: float) -> None:
    """Refuse (one line) a value of `key` outside `RANGES[key]` (or a non-finite float)."""
    low, low_in, high, high_in = RANGES[key]
    if not isinstance(value, int) and not math.isfinite(value):
        raise AcoeError(f"{key} must be a finite number, got {value}")
    ok = (low < value or (low_in and value == low)) and (value < high or (high_in and value == high))
    if not ok:
        rng = _range_text(low, low_in, high, high_in, isinstance(value, int))
        raise AcoeError(f"{key} must be {rng}, got {value}")


def parse_int(value: Any, what: str = "value") -> int:
    """An integer from an int, an integer-valued float or a string such as ``1e6`` or ``2.5e5``
    (a command-line option's text); 1.5 or ``abc`` is a one-line AcoeError naming `what`."""
    if isinstance(value, bool):
        raise AcoeError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, int):
        return value
    text = value.strip().replace("_", "") if isinstance(value, str) else value
    if isinstance(text, str):
        try:
            return int(text)
        except ValueError:
            pass
    try:
        f = float(text)
    except (TypeError, ValueError):
        f = math.nan
    if not math.isfinite(f) or not f.is_integer():
        raise AcoeError(f"{what} must be an integer (1e6 and 2.5e5 are), got {value!r}")
    return int(f)


def check_device(device: Any, here: bool = False) -> str:
    """`device` if torch can parse it (auto, cpu, cuda, cuda:N, mps), else a one-line AcoeError.
    With `here`, a GPU index this machine does not have is refused too."""
    import torch

    if device == "auto":
        return device
    try:
        d = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        d = None
    if d is None or d.type not in ("cpu", "cuda", "mps"):
        raise AcoeError(f"unknown device '{device}' (use auto, cpu, cuda or cuda:N)")
    if (
        here
        and d.type == "cuda"
        and d.index is not None
        and torch.cuda.is_available()
        and d.index >= torch.cuda.device_count()
    ):
        raise AcoeError(f"device {device}: this machine has {torch.cuda.device_count()} GPU(s)")
    return device


def parse_set(items: list[str] | None) -> dict[str, str]:
    """Parse ``--set key=value`` items into a dict of raw strings."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise AcoeError(f"--set expects key=value, got '{item}'")
        out[key.strip()] = value.strip()
    return out


def load_yaml(path: str | Path, what: str = "config") -> dict[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise AcoeError(f"{what} file not found: {p}")
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except yaml.YAMLError as exc:
        raise AcoeError(f"{what} file {p} is not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise AcoeError(f"{what} file {p} must hold a mapping of key: value")
    return data


def _preset_path(algo_preset: str, family: str):
    return resources.files("acoe") / "presets" / "train" / f"{algo_preset}-{family}.yaml"


def load_preset(algo: str, env_id: str) -> tuple[str, int, dict[str, Any]]:
    """(preset name, version, merged defaults for `env_id`) of the algorithm's family preset."""
    spec = get_algo(algo)
    family = env_info(env_id).family
    path = _preset_path(spec.preset, family)
    if not path.is_file():
        return "", 0, {}
    merged, version = _read_preset(path, env_id)
    return f"{spec.preset}-{family}", version, merged


def _read_preset(path, env_id: str) -> tuple[dict[str, Any], int]:
    """A preset's values for `env_id`; ``inherit: NAME`` layers it over another preset file."""
    data = yaml.safe_load(path.read_text()) or {}
    merged: dict[str, Any] = {}
    if data.get("inherit"):
        merged, _ = _read_preset(path.parent / f"{data['inherit']}.yaml", env_id)
    merged.update(data.get("defaults") or {})
    merged.update((data.get("envs") or {}).get(env_id) or {})
    return merged, int(data.get("version", 0))


def resolve_config(
    env: str,
    algo: str,
    config_file: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> TrainConfig:
    """Build and validate a TrainConfig. Raises AcoeError (one line) on any bad input.

    `extra` holds CLI options (steps, seed, device) that sit between the file and --set.
    """
    spec = get_algo(algo)
    info = env_info(env)
    preset_name, preset_version, preset_values = load_preset(algo, info.id)
    layers: list[tuple[str, dict[str, Any]]] = [(f"preset {preset_name}", preset_values)]
    if config_file is not None:
        file_values = load_yaml(config_file)
        for k in ("env", "algo"):
            if k in file_values and file_values[k] is not None:
                given = file_values.pop(k)
                resolved = env_info(given).id if k == "env" else given
                if resolved != (info.id if k == "env" else algo):
                    raise AcoeError(
                        f"config file {config_file} is for {k} '{given}', not '{env if k == 'env' else algo}'"
                    )
        for k in _AUTO_KEYS:
            file_values.pop(k, None)
        layers.append((f"config file {config_file}", file_values))
    layers.append(("command line", {k: v for k, v in (extra or {}).items() if v is not None}))
    layers.append(("--set", overrides or {}))

    run_types = {k: t for k, t in _field_types(TrainConfig).items() if k in RUN_KEYS}
    hp_types = _field_types(spec.params)
    run_values: dict[str, Any] = {}
    hp_values: dict[str, Any] = {}
    for where, values in layers:
        for key, value in values.items():
            if key in _AUTO_KEYS and where.startswith(("--set", "command")):
                raise AcoeError(f"{where}: '{key}' is set automatically")
            if key in run_types:
                run_values[key] = _coerce(key, run_types[key], value, where)
            elif key in hp_types:
                hp_values[key] = _coerce(key, hp_types[key], value, where)
            else:
                known = list(run_types) + list(hp_types)
                raise AcoeError(f"{where}: unknown config key '{key}' for {algo}{suggest(key, known)}")
    run_values["preset"] = preset_name
    run_values["preset_version"] = preset_version
    cfg = TrainConfig(env=info.id, algo=algo, hp=spec.params(**hp_values), **run_values)
    if hasattr(cfg.hp, "apply_profile"):  # a profile fills what the user did not set
        cfg.hp.apply_profile({k for where, values in layers[1:] for k in values})
    validate(cfg)
    if hasattr(cfg.hp, "check_steps"):  # new runs only: a saved run still loads to be evaluated
        cfg.hp.check_steps(cfg.steps, cfg.n_envs)
    return cfg


def validate(cfg: TrainConfig) -> None:
    """Range checks that need no environment (action-space checks happen in training)."""
    for key in RANGES:
        for obj in (cfg, cfg.hp):
            if key in getattr(type(obj), "__dataclass_fields__", {}):
                check_range(key, getattr(obj, key))
    for key in LAYER_KEYS:
        sizes = getattr(cfg.hp, key, None)
        if sizes is not None and any(n < 1 for n in sizes):
            raise AcoeError(f"{key} must list positive layer sizes, got {sizes}")
    steps = getattr(cfg.hp, "gradient_steps", None)
    if steps is not None and steps < 1 and steps != -1:
        raise AcoeError(f"gradient_steps must be positive (or -1: one per env step), got {steps}")
    check_device(cfg.device)
    check_vec_env(cfg.vec_env)
    cfg.hp.validate(cfg.n_envs)
    if getattr(cfg.hp, "normalize_advantage", False) and hasattr(cfg.hp, "n_minibatches"):
        batch = cfg.hp.n_steps * cfg.n_envs // cfg.hp.n_minibatches
        if batch < 2:
            raise AcoeError(
                f"minibatches of n_steps·n_envs/n_minibatches = {batch} sample(s) cannot have "
                "their advantages normalized; use at least 2 (or normalize_advantage=false)"
            )


def build_config(env: str, algo: str, params: type, data: dict[str, Any], where: str) -> TrainConfig:
    """A validated TrainConfig from flat saved keys: run-level keys go to the config, the rest to
    the hyperparameter dataclass `params`; an unknown key is refused."""
    run_types = {k: t for k, t in _field_types(TrainConfig).items() if k in RUN_KEYS}
    hp_types = _field_types(params)
    run_values, hp_values = {}, {}
    for key, value in data.items():
        if key in run_types:
            run_values[key] = _coerce(key, run_types[key], value, where)
        elif key in hp_types:
            hp_values[key] = _coerce(key, hp_types[key], value, where)
        else:
            raise AcoeError(f"{where}: unknown config key '{key}'")
    cfg = TrainConfig(env=env, algo=algo, hp=params(**hp_values), **run_values)
    validate(cfg)
    return cfg


def config_from_dict(data: dict[str, Any], where: str) -> TrainConfig:
    """Rebuild a TrainConfig from a saved flat config.yaml (no presets applied)."""
    data = dict(data)
    try:
        env, algo = data.pop("env"), data.pop("algo")
    except KeyError as exc:
        raise AcoeError(f"{where}: missing key {exc}") from None
    for key, value in (("env", env), ("algo", algo)):
        if not isinstance(value, str):
            raise AcoeError(f"{where}: '{key}' must be a string, got {value!r}")
    cfg = build_config(env, algo, get_algo(algo).params, data, where)
    return cfg
