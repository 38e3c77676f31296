"""acoe: adversarially robust RL (C-ACoE and its baselines, attacks, benchmarks).

The package face: the public API is re-exported here; the layers are the packages below it
(core, policy, envs, bounds, attacks, algorithms, runs, evaluation, experiments, reporting).
`victim_from`, `evaluate_under_attack`, `train_adversary`, `wrappers` (the attack wrappers of
`acoe.attacks.wrappers`, also importable as ``acoe.wrappers``), and `evaluate_run` /
`certify_run` (what ``acoe evaluate`` and ``acoe certify`` do: play or certify a run folder and
store the rows in its results database) load on first use.
"""

from .core import aliases as _aliases
from .core.version import __version__

_aliases.install()

#: public names loaded on first use (so that ``import acoe`` stays light): name → module, attribute
_LAZY = {
    "victim_from": ("acoe.policy.external", "victim_from"),
    "evaluate_under_attack": ("acoe.reporting.robustness", "evaluate_under_attack"),
    "train_adversary": ("acoe.evaluation.external", "train_adversary"),
    "wrappers": ("acoe.attacks.wrappers", None),
    "evaluate_run": ("acoe.evaluation.stored", "evaluate_and_store"),
    "certify_run": ("acoe.evaluation.stored", "certify_and_store"),
}


def load(path, device: str = "auto", checkpoint: int | None = None):
    """Load a trained run directory; returns an `acoe.runs.agent.Agent` that can act and evaluate
    (`checkpoint`: the env step of a kept older checkpoint)."""
    from .runs.agent import load as _load

    return _load(path, device=device, checkpoint=checkpoint)


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'acoe' has no attribute {name!r}")
    import importlib

    module, attr = _LAZY[name]
    value = importlib.import_module(module)
    return value if attr is None else getattr(value, attr)


__all__ = [
    "__version__",
    "certify_run",
    "evaluate_run",
    "evaluate_under_attack",
    "load",
    "train_adversary",
    "victim_from",
    "wrappers",
]
