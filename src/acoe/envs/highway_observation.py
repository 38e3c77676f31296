"""highway-env's Kinematics observation without pandas: the same array, bit for bit, in a
fraction of the time.

highway-env builds each Kinematics observation through ``pandas`` data frames (one record per
observed vehicle, a concat, a column normalization), and every nearby vehicle's record
recomputes the observer's own record, lane offsets included. On highway-fast-v0 that is a
quarter of an env step. `FastKinematicObservation.observe` computes only the requested
features, with the same float64 arithmetic in the same order (so the same bits: the tests
compare it with highway-env's own ``observe`` over whole episodes of every paper env), and falls
back to highway-env's ``observe`` for any object whose record it does not know (and for a
feature listed twice). `use_fast_kinematics(env)` installs it on an env, including the
observation types its resets create; copies and pickles of the env keep it. Importing this
module imports highway-env. Output: ``float32 [vehicles_count, len(features)]``, as highway-env's.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from highway_env import utils
    from highway_env.envs.common.observation import KinematicObservation
    from highway_env.vehicle.kinematics import Vehicle
    from highway_env.vehicle.objects import RoadObject

#: Features of a road object's record (``RoadObject.to_dict``); vehicles have all of FEATURES.
_OBJECT_FEATURES = frozenset({"presence", "x", "y", "vx", "vy", "cos_h", "sin_h", "cos_d", "sin_d"})
#: Features made relative to the observer unless the observation is absolute.
_RELATIVE = ("x", "y", "vx", "vy")


def _vehicle_value(vehicle, name: str, observe_intentions: bool):
    """One entry of ``Vehicle.to_dict`` (before making it relative), computed alone."""
    if name == "presence":
        return 1
    if name in ("x", "y"):
        return vehicle.position[0 if name == "x" else 1]
    if name in ("vx", "vy"):
        return vehicle.velocity[0 if name == "vx" else 1]
    if name == "heading":
        return vehicle.heading
    if name in ("cos_h", "sin_h"):
        return vehicle.direction[0 if name == "cos_h" else 1]
    if name in ("cos_d", "sin_d"):
        return vehicle.destination_direction[0 if name == "cos_d" else 1] if observe_intentions else 0
    if name in ("long_off", "lat_off", "ang_off"):
        return vehicle.lane_offset[("long_off", "lat_off", "ang_off").index(name)]
    raise KeyError(name)


def _object_value(obj, name: str, observe_intentions: bool):
    """One entry of ``RoadObject.to_dict`` (before making it relative), computed alone."""
    if name == "presence":
        return 1
    if name in ("x", "y"):
        return obj.position[0 if name == "x" else 1]
    if name in ("vx", "vy", "cos_d", "sin_d"):
        return 0.0
    if name == "cos_h":
        return np.cos(obj.heading)
    if name == "sin_h":
        return np.sin(obj.heading)
    raise KeyError(name)


def _record_kind(obj, features: Sequence[str]):
    """The function giving `obj`'s record entries, or None where only its own ``to_dict`` knows."""
    method = type(obj).to_dict
    if method is Vehicle.to_dict:
        return _vehicle_value
    if method is RoadObject.to_dict and _OBJECT_FEATURES.issuperset(features):
        return _object_value
    return None


def _row(obj, kind, origin, origin_kind, features: list[str], observe_intentions: bool) -> list:
    """``obj.to_dict(origin, observe_intentions)`` restricted to `features`, in their order."""
    row = [kind(obj, name, observe_intentions) for name in features]
    if origin is not None:
        for i, name in enumerate(features):
            if name in _RELATIVE:
                # to_dict subtracts the origin's own default record (intentions observed)
                row[i] = row[i] - origin_kind(origin, name, True)
    return row


class FastKinematicObservation(KinematicObservation):
    """`KinematicObservation` whose ``observe`` builds the array directly (see the module)."""

    def observe(self) -> np.ndarray:
        features = list(self.features)
        if not self.env.road or len(set(features)) < len(features):  # pandas repeats columns
            return super().observe()
        ego = self.observer_vehicle
        ego_kind = _record_kind(ego, features)
        close = self.env.road.close_objects_to(
            ego,
            self.env.PERCEPTION_DISTANCE,
            count=self.vehicles_count - 1,
            see_behind=self.see_behind,
            sort=self.order == "sorted",
            vehicles_only=not self.include_obstacles,
        )
        observed = close[-self.vehicles_count + 1 :] if close else []
        kinds = [_record_kind(v, features) for v in observed]
        origin = ego if not self.absolute else None
        origin_kind = _record_kind(ego, _RELATIVE) if origin is not None else None
        if ego_kind is None or None in kinds or (observed and origin is not None and origin_kind is None):
            return super().observe()
        rows = [_row(ego, ego_kind, None, None, features, True)]
        rows += [_row(v, k, origin, origin_kind, features, self.observe_intentions) for v, k in zip(observed, kinds)]
        obs = np.asarray(rows, dtype=np.float64)
        if self.normalize:
            if not self.features_range:
                KinematicObservation.normalize_obs(self, {})  # highway-env's default ranges
            for feature, f_range in self.features_range.items():
                if feature in features:
                    j = features.index(feature)
                    column = utils.lmap(obs[:, j], [f_range[0], f_range[1]], [-1, 1])
                    obs[:, j] = np.clip(column, -1, 1) if self.clip else column
        if obs.shape[0] < self.vehicles_count:
            obs = np.concatenate([obs, np.zeros((self.vehicles_count - obs.shape[0], len(features)))])
        if self.order == "shuffled":
            self.env.np_random.shuffle(obs[1:])
        return obs.astype(self.space().dtype)


class _DefineSpacesFast:
    """An env's ``define_spaces`` followed by the swap of a plain `KinematicObservation` for
    `FastKinematicObservation`: a plain object holding its env, so that the env still pickles and
    a deep copy of it swaps its own observation types."""

    def __init__(self, env):
        self.env = env

    def __call__(self) -> None:
        type(self.env).define_spaces(self.env)
        _swap(self.env)


def _swap(base) -> None:
    if type(getattr(base, "observation_type", None)) is KinematicObservation:
        base.observation_type.__class__ = FastKinematicObservation


def use_fast_kinematics(env: Any) -> Any:
    """Make `env` (a highway-env env, possibly wrapped) observe through `FastKinematicObservation`,
    now and after every reset; other observation types are left as they are. Returns `env`."""
    base = env.unwrapped
    base.define_spaces = _DefineSpacesFast(base)
    _swap(base)
    return env
