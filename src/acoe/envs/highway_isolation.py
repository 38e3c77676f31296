"""One process, several highway envs, each with its own vehicle parameters.

highway-env's intersection env writes three class attributes of its other vehicles' class when
it makes its vehicles (``DISTANCE_WANTED`` 7, ``COMFORT_ACC_MAX`` 6, ``COMFORT_ACC_MIN`` −3 on
``IDMVehicle``, at every reset), and every vehicle of that class in the process reads them from
then on: a highway-fast-v0 env made after an intersection env in the same process drives other
cars by the intersection's parameters, so its episodes depend on what the process made before
(a grid worker that evaluated an intersection cell, a test suite). `VehicleParameters` wraps one
env and, before each of its resets and steps, sets those attributes to the values that env
would see in a process of its own: highway-env's defaults (as the class held them when this
module was imported), or, for an env whose own reset sets them, the values its last reset set.
The env's own trajectories are unchanged; only other envs in the process stop leaking into it.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from highway_env import utils
    from highway_env.vehicle.behavior import IDMVehicle

#: The class attributes highway-env's envs write on a vehicle class.
ATTRIBUTES = ("DISTANCE_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN")
_DEFAULTS: dict[type, dict[str, Any]] = {}


def _defaults(cls: type) -> dict[str, Any]:
    """`cls`'s attributes as first seen by this module (its import-time values for IDMVehicle)."""
    if cls not in _DEFAULTS:
        _DEFAULTS[cls] = {a: getattr(cls, a) for a in ATTRIBUTES if hasattr(cls, a)}
    return _DEFAULTS[cls]


def _vehicle_class(env: gym.Env) -> type | None:
    path = getattr(env.unwrapped, "config", {}).get("other_vehicles_type")
    try:
        return utils.class_from_path(path) if isinstance(path, str) else None
    except (ImportError, AttributeError, ValueError):
        return None


class VehicleParameters(gym.Wrapper):
    """Sets the other vehicles' class attributes (`ATTRIBUTES`) to this env's own values before
    each reset and step (see the module docstring)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._class = _vehicle_class(env)
        self._own = dict(_defaults(self._class)) if self._class is not None else {}

    def _apply(self) -> None:
        for name, value in self._own.items():
            if getattr(self._class, name) != value:
                setattr(self._class, name, value)

    def reset(self, **kwargs):
        self._apply()
        out = self.env.reset(**kwargs)
        if self._class is not None:  # an env whose reset sets them keeps what it set
            self._own = {a: getattr(self._class, a) for a in self._own}
        return out

    def step(self, action):
        self._apply()
        return self.env.step(action)


_defaults(IDMVehicle)  # highway-env's own values, before this process makes any env
