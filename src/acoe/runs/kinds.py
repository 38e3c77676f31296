"""Run kinds: how a run directory's config and model are read back, per kind of run.

A run is either trained here (its ``algo`` a registered method: `acoe.algorithms.get_algo`) or
imported (`acoe.runs.imported`: an SB3 model ``acoe import`` wrapped). Each kind says which
``algo`` names are its, how to rebuild the run's `TrainConfig` from config.yaml and how to load a
checkpoint's model; the run directory and the Agent ask `kind_of` instead of testing names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import AcoeError
from . import imported


@dataclass(frozen=True)
class RunKind:
    """`owns(algo)`: whether a run of `algo` is of this kind; `config_from_dict(data, where)`: its
    TrainConfig from config.yaml's flat mapping; `load_model(algo, path, device)`: the SB3 model
    of a checkpoint's model.zip (one-line AcoeError where it cannot be loaded)."""

    name: str
    owns: Callable[[str], bool]
    config_from_dict: Callable[[dict[str, Any], str], Any]
    load_model: Callable[[str, Path, str], Any]


def _trained_config(data: dict[str, Any], where: str):
    from .config import config_from_dict

    return config_from_dict(data, where)


def _load_trained(algo: str, path: Path, device: str):
    from ..algorithms import get_algo

    try:
        return get_algo(algo).sb3_class().load(path, device=device)
    except AcoeError:
        raise
    except Exception as exc:  # SB3 and torch raise many types here
        raise AcoeError(f"checkpoint {path.parent} cannot be loaded: {exc}") from None


IMPORTED = RunKind("imported", imported.is_imported, imported.imported_config_from_dict, imported.load_model)
TRAINED = RunKind("trained", lambda algo: True, _trained_config, _load_trained)
#: in the order they are asked; the last one owns every algo name
KINDS: tuple[RunKind, ...] = (IMPORTED, TRAINED)


def kind_of(algo: str) -> RunKind:
    """The kind of a run of `algo`."""
    return next(k for k in KINDS if k.owns(str(algo)))
