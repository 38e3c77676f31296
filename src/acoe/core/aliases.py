"""Old module paths of moved modules, kept importable for the checkpoints that pickled them.

A checkpoint (SB3's model.zip, an adversary's) pickles classes by module path; the runs committed
under results/ name the flat layout the package had before its packages by layer
(``acoe.algorithms.delta_ppo``, ``acoe.attacks.learned``, ...). `install` adds an import hook that
answers each old path with the module now at the new one (the same module object, so a class
unpickled through either path is one class). Nothing new should import an old path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys

#: old module path → where the module is now (the moves of the packages by layer)
MOVED = {
    "acoe.errors": "acoe.core.errors",
    "acoe.coercion": "acoe.core.coercion",
    "acoe.locks": "acoe.core.locks",
    "acoe.progress": "acoe.core.progress",
    "acoe.paths": "acoe.core.paths",
    "acoe.threads": "acoe.core.threads",
    "acoe.threat": "acoe.policy.threat",
    "acoe.inputs": "acoe.policy.inputs",
    "acoe.distributions": "acoe.policy.distributions",
    "acoe.victim": "acoe.policy.victim",
    "acoe.recurrent": "acoe.policy.recurrent",
    "acoe.mlp_backprop": "acoe.policy.mlp_backprop",
    "acoe.dueling": "acoe.policy.dueling",
    "acoe.ascent": "acoe.policy.ascent",
    "acoe.envs": "acoe.envs.factory",
    "acoe.highway_fast": "acoe.envs.highway_fast",
    "acoe.highway_isolation": "acoe.envs.highway_isolation",
    "acoe.highway_observation": "acoe.envs.highway_observation",
    "acoe.evaluation": "acoe.envs.episodes",
    "acoe.schedules": "acoe.algorithms.schedules",
    "acoe.cacoe": "acoe.algorithms.cacoe.blocks",
    "acoe.beliefs": "acoe.algorithms.cacoe.beliefs",
    "acoe.algorithms.delta_ppo": "acoe.algorithms.cacoe.delta_ppo",
    "acoe.algorithms.delta_dqn": "acoe.algorithms.cacoe.delta_dqn",
    "acoe.algorithms.lstm_ppo": "acoe.algorithms.cacoe.lstm_ppo",
    "acoe.config": "acoe.runs.config",
    "acoe.rundir": "acoe.runs.rundir",
    "acoe.agent": "acoe.runs.agent",
    "acoe.training": "acoe.runs.training",
    "acoe.importing": "acoe.runs.importing",
    "acoe.store": "acoe.runs.store",
    "acoe.curriculum": "acoe.runs.curriculum",
    "acoe.evaluation_suite": "acoe.evaluation.suite",
    "acoe.adaptation": "acoe.evaluation.adaptation",
    "acoe.exp3": "acoe.evaluation.exp3",
    "acoe.certify": "acoe.evaluation.certify",
    "acoe.render": "acoe.evaluation.render",
    "acoe.learning_curve": "acoe.evaluation.learning_curve",
}
#: public short paths of modules that live in a layer (``import acoe.wrappers``)
PUBLIC = {"acoe.wrappers": "acoe.attacks.wrappers"}
#: old paths that are packages now: no checkpoint pickles anything of theirs (their classes are
#: runtime-only), so the packages themselves answer to those names
_NOW_PACKAGES = {"acoe.envs", "acoe.evaluation"}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if (fullname in MOVED and fullname not in _NOW_PACKAGES) or fullname in PUBLIC:
            return importlib.machinery.ModuleSpec(fullname, self)
        return None

    def create_module(self, spec):
        return importlib.import_module(MOVED.get(spec.name) or PUBLIC[spec.name])

    def exec_module(self, module):
        sys.modules[module.__spec__.name] = module  # keep the module under its own name too


def install() -> None:
    """Add the import hook once (idempotent)."""
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())
