"""The method registry: every trainable method is registered once, next to its code.

A method is a name, a base learner (``ppo``, ``ppo-lstm`` or ``dqn``), its parts (`base.Part`
classes chosen from its settings), its hyperparameter dataclass with the default settings, a
display label, its preset family, its cost relative to its base at equal steps (the grid
scheduler starts costly cells first; the numbers are `benchmarks/method_cost.py`'s, one thread,
steady state: Hopper-v5 for PPO methods, CartPole-v1's preset for DQN methods) and, where needed, how it adjusts its learner's
constructor (e.g. a policy class with its own action rule)::

    @method("a3b-ppo", base="ppo", label="A3B-PPO", summary="δ-PPO with A3B beliefs",
            parts=cacoe_parts, cost=1.4)
    @dataclass
    class A3BPPOParams(DeltaPPOParams): ...

The modules of `acoe.algorithms` are imported on first use of the registry (so registering a
method in a new module there needs no other file changed); a method registered anywhere else
(a test, a user's script) is available once its module is imported. Methods the project plans
but has not built yet are registered with `planned`: specs may name them and the report lists
them as missing.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ..core.errors import AcoeError, suggest

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

    from .base import RobustMixin

BASES = {
    # base: (learner class, constructor-kwargs builder, default action spaces, default preset family)
    "ppo": ("acoe.algorithms.base:RobustPPO", "acoe.algorithms.ppo:build_ppo_kwargs", ("Box", "Discrete"), "ppo"),
    "ppo-lstm": (
        "acoe.algorithms.base:RobustRecurrentPPO",
        "acoe.algorithms.cacoe.lstm_ppo:lstm_kwargs",
        ("Box", "Discrete"),
        "ppo",
    ),
    "dqn": ("acoe.algorithms.base:RobustDQN", "acoe.algorithms.dqn:dqn_kwargs", ("Discrete",), "dqn"),
}


def _resolve(path: str):
    module, name = path.split(":")
    return getattr(importlib.import_module(module), name)


def _no_parts(hp) -> tuple:
    return ()


@dataclass(frozen=True)
class MethodSpec:
    """One trainable method.

    `parts(hp)` gives the `Part` classes for the settings `hp` (an instance of `params`);
    `customize(cfg, kwargs)` may edit the learner's constructor arguments in place;
    `preset` names the preset family file (``presets/train/{preset}-{env family}.yaml``);
    `action_spaces` the gymnasium space class names it accepts; `cost` its wall time relative to
    its base at equal steps (scheduling only; a float, or a function of the settings `hp` where
    they change it, see `cost_for`); `log_prefix` the prefix of the part whose logged
    keys name the run's stats.csv columns unprefixed; `victim` the ``module:Class`` of the
    `Victim` adapter attacks use on its policies (None: chosen by policy class); `wraps` the
    methods whose finished runs it can wrap without training (``acoe train --from RUN``: a
    decision-time method around trained weights, CARRL around a DQN); `driver` the module of a
    method whose run trains several learners (BCL's curriculum of phase runs): it provides
    ``train(cfg, out, progress, on_checkpoint)`` and ``resume(path, progress, device,
    on_checkpoint)``, which `acoe.runs.training` calls instead of its own single-learner loop;
    `evaluator` the ``module:function`` of a method's own test-time protocol (Protected's EXP3
    rounds over its set), which `acoe evaluate --rounds` and a grid's evaluation cells call instead
    of the attack suite, with the suite's arguments and ``rounds`` (None: the run's own setting),
    and, for a grid's ``worst`` cell, ``reuse`` (its members' stored results); it returns the
    suite's entries (`acoe.evaluation.suite.SuiteEntry`).
    """

    name: str
    params: type[DataclassInstance]
    base: str
    label: str
    summary: str
    parts: Callable[[Any], tuple] = _no_parts
    action_spaces: tuple[str, ...] = ()
    preset: str = ""
    cost: float | Callable[[Any], float] = 1.0
    log_prefix: str = ""
    customize: Callable[[Any, dict], None] | None = None
    victim: str | None = None
    wraps: tuple[str, ...] = ()
    driver: str | None = None
    evaluator: str | None = None

    def cost_for(self, hp: Any = None) -> float:
        """Wall time per step relative to the base's, for the settings `hp` (default: the
        method's own defaults)."""
        if not callable(self.cost):
            return float(self.cost)
        return float(self.cost(self.params() if hp is None else hp))

    def victim_adapter(self) -> type | None:
        """The `Victim` class attacks use on this method's policies (None: chosen by policy class)."""
        return _resolve(self.victim) if self.victim else None

    def test_time_evaluator(self) -> Callable | None:
        """The method's own test-time protocol (`evaluator`), or None: the attack suite."""
        return _resolve(self.evaluator) if self.evaluator else None

    def sb3_class(self) -> type[RobustMixin]:
        """The learner class (what `load` is called on)."""
        return _resolve(BASES[self.base][0])

    def build(self, cfg, venv, device: str, tensorboard_log: str | None):
        """A fresh learner for the resolved TrainConfig `cfg` on `venv`."""
        kwargs = _resolve(BASES[self.base][1])(cfg, tensorboard_log, device)
        if self.customize is not None:
            self.customize(cfg, kwargs)
        model = self.sb3_class()(kwargs.pop("policy"), venv, parts=tuple(self.parts(cfg.hp)), hp=cfg.hp, **kwargs)
        model.train_config = cfg
        return model


@dataclass(frozen=True)
class PlannedMethod:
    name: str
    label: str
    note: str = ""


_METHODS: dict[str, MethodSpec] = {}
_PLANNED: dict[str, PlannedMethod] = {}
_state = {"discovered": False}


def register(spec: MethodSpec) -> MethodSpec:
    """Add `spec` (a name registered twice with another settings class is an error)."""
    if spec.base not in BASES:
        raise AcoeError(f"method {spec.name}: unknown base '{spec.base}' (use {', '.join(BASES)})")
    old = _METHODS.get(spec.name)
    if old is not None and old.params.__qualname__ != spec.params.__qualname__:
        raise AcoeError(
            f"method '{spec.name}' is registered twice ({old.params.__qualname__}, {spec.params.__qualname__})"
        )
    _METHODS[spec.name] = spec
    _PLANNED.pop(spec.name, None)
    return spec


def method(
    name: str,
    *,
    base: str,
    label: str,
    summary: str,
    parts: Callable[[Any], tuple] = _no_parts,
    action_spaces: tuple[str, ...] | None = None,
    preset: str | None = None,
    cost: float | Callable[[Any], float] = 1.0,
    log_prefix: str = "",
    customize: Callable[[Any, dict], None] | None = None,
    victim: str | None = None,
    wraps: tuple[str, ...] = (),
    driver: str | None = None,
    evaluator: str | None = None,
):
    """Class decorator on a method's settings dataclass: registers the method `name`."""
    if base not in BASES:
        raise AcoeError(f"method {name}: unknown base '{base}' (use {', '.join(BASES)})")

    def wrap(params: type) -> type:
        register(
            MethodSpec(
                name=name,
                params=params,
                base=base,
                label=label,
                summary=summary,
                parts=parts,
                action_spaces=tuple(action_spaces or BASES[base][2]),
                preset=preset or BASES[base][3],
                cost=cost,
                log_prefix=log_prefix,
                customize=customize,
                victim=victim,
                wraps=tuple(wraps),
                driver=driver,
                evaluator=evaluator,
            )
        )
        return params

    return wrap


def planned(name: str, label: str, note: str = "") -> None:
    """A method specs may name before it exists (reported as missing, never trained)."""
    if name not in _METHODS:
        _PLANNED[name] = PlannedMethod(name, label, note)


def unregister(name: str) -> None:
    _METHODS.pop(name, None)


def _discover() -> None:
    if _state["discovered"]:
        return
    _state["discovered"] = True
    modules = {}  # leaf name → module: the baselines here, the paper's method in cacoe/
    for prefix in ("acoe.algorithms", "acoe.algorithms.cacoe"):
        package = importlib.import_module(prefix)
        modules.update(
            {info.name: f"{prefix}.{info.name}" for info in pkgutil.iter_modules(package.__path__) if not info.ispkg}
        )
    names = sorted(modules)  # by leaf name, the order methods have always been listed in
    for name in ["ppo", "dqn"] + [n for n in names if n not in ("ppo", "dqn")]:  # the bases listed first
        importlib.import_module(modules[name])


def methods() -> dict[str, MethodSpec]:
    """Every registered method, by name (in registration order)."""
    _discover()
    return dict(_METHODS)


def planned_methods() -> dict[str, PlannedMethod]:
    _discover()
    return dict(_PLANNED)


def get_algo(name: str) -> MethodSpec:
    """The registered method `name`, or a one-line AcoeError (naming it as planned where it is)."""
    known = methods()
    if name in known:
        return known[name]
    if name in _PLANNED:
        raise AcoeError(f"method '{name}' ({_PLANNED[name].label}) is not implemented yet")
    raise AcoeError(f"unknown algorithm '{name}'{suggest(name, known)}; available: {', '.join(known)}")


def label(name: str) -> str:
    """A method's display label (its name where it is unknown)."""
    known = methods()
    if name in known:
        return known[name].label
    return _PLANNED[name].label if name in _PLANNED else name


def legacy_parts(model, hp) -> tuple:
    """The parts of a model saved before parts existed, from its settings' class."""
    for spec in methods().values():
        if type(hp) is spec.params:
            return tuple(spec.parts(hp))
    raise AcoeError(f"cannot rebuild a saved {type(model).__name__} with settings {type(hp).__name__}")
