"""The imported run kind: a stable-baselines3 model that `acoe import` made a run of (its
``algo`` ``sb3-<name>``). What loading such a run needs — its config (`ImportedParams`), its SB3
class and loader — lives here, below the run directory and the Agent that open it; the import
command itself (reading a zoo folder, writing the run) is `acoe.runs.importing`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..core.errors import AcoeError, suggest

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

#: ``--algo`` name → (recorded algo, module, SB3 class name).
SUPPORTED: dict[str, tuple[str, str, str]] = {
    "ppo": ("sb3-ppo", "stable_baselines3", "PPO"),
    "a2c": ("sb3-a2c", "stable_baselines3", "A2C"),
    "dqn": ("sb3-dqn", "stable_baselines3", "DQN"),
    "sac": ("sb3-sac", "stable_baselines3", "SAC"),
    "td3": ("sb3-td3", "stable_baselines3", "TD3"),
    "ddpg": ("sb3-ddpg", "stable_baselines3", "DDPG"),
    "trpo": ("sb3-trpo", "sb3_contrib", "TRPO"),
    "ppo_lstm": ("sb3-ppo-lstm", "sb3_contrib", "RecurrentPPO"),
}
ALIASES = {
    "recurrentppo": "ppo_lstm",
    "ppo-lstm": "ppo_lstm",
    "recurrent_ppo": "ppo_lstm",
    **{rec: name for name, (rec, _, _) in SUPPORTED.items()},
}
#: Known SB3 / sb3-contrib algorithms acoe cannot attack (yet).
UNSUPPORTED = {"qrdqn": "QR-DQN", "tqc": "TQC", "ars": "ARS", "crossq": "CrossQ", "her": "HER"}
#: Recorded algo names of imported runs.
IMPORTED_ALGOS = {rec: name for name, (rec, _, _) in SUPPORTED.items()}
PREFIX = "sb3-"

# Entries of a model's `data` that evaluation never uses and that older Python or SB3 versions
# pickled in ways this one may not read (schedules are closures): replaced on load.
_CUSTOM_OBJECTS = {
    "learning_rate": 0.0,
    "lr_schedule": lambda _: 0.0,
    "clip_range": lambda _: 0.0,
    "clip_range_vf": None,
    "exploration_schedule": lambda _: 0.0,
}


@dataclass
class ImportedParams:
    """What acoe keeps of an imported SB3 model's settings (it never trains it)."""

    policy: str = field(default="mlp", metadata={"help": "mlp | cnn (image input, scaled by the network)"})
    gamma: float = field(default=0.99, metadata={"help": "the model's discount factor"})
    sb3_class: str = field(default="", metadata={"help": "SB3 class of the model, e.g. SAC"})

    def validate(self, n_envs: int) -> None:
        if self.policy not in ("mlp", "cnn"):
            raise AcoeError(f"policy must be mlp or cnn, got '{self.policy}'")
        if not 0.0 < self.gamma <= 1.0:
            raise AcoeError(f"gamma must be in (0, 1], got {self.gamma}")


def is_imported(algo: str) -> bool:
    return str(algo).startswith(PREFIX)


def imported_config_from_dict(data: dict[str, Any], where: str):
    """Rebuild the TrainConfig of an imported run from its saved flat config.yaml."""
    from .config import build_config

    data = dict(data)
    try:
        env, algo = data.pop("env"), data.pop("algo")
    except KeyError as exc:
        raise AcoeError(f"{where}: missing key {exc}") from None
    if algo not in IMPORTED_ALGOS:
        raise AcoeError(f"{where}: unknown imported algorithm '{algo}'{suggest(str(algo), IMPORTED_ALGOS)}")
    cfg = build_config(env, algo, ImportedParams, data, where)
    return cfg


def sb3_class(algo: str) -> type[BaseAlgorithm]:
    """The SB3 class of an ``--algo`` name or a recorded ``sb3-*`` name."""
    name = IMPORTED_ALGOS.get(algo, algo)
    _, module, cls = SUPPORTED[name]
    mod = __import__(module, fromlist=[cls])
    return getattr(mod, cls)


def load_model(algo: str, path: Path, device: str = "auto"):
    """Load an SB3 zip with the class of `algo`, without the training-only schedules."""
    try:
        return sb3_class(algo).load(path, device=device, custom_objects=_CUSTOM_OBJECTS)
    except Exception as exc:  # SB3 and torch raise many types here
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise AcoeError(f"{path} cannot be loaded as {sb3_class(algo).__name__}: {first}") from None
