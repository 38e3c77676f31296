"""acoe: adversarially robust RL (C-ACoE and its baselines, attacks, benchmarks).

The package face: the public API is re-exported here; the layers are the packages below it
(core, policy, envs, bounds, attacks, algorithms, runs, evaluation, experiments, reporting).
"""

from .core import aliases as _aliases
from .core.version import __version__

_aliases.install()


def load(path, device: str = "auto", checkpoint: int | None = None):
    """Load a trained run directory; returns an `acoe.runs.agent.Agent` that can act and evaluate
    (`checkpoint`: the env step of a kept older checkpoint)."""
    from .runs.agent import load as _load

    return _load(path, device=device, checkpoint=checkpoint)


__all__ = ["__version__", "load"]
