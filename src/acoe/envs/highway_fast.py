"""highway-env's simulator with its hot loops batched: the same trajectories, bit for bit, faster.

An env step of highway-env spends most of its time in Python loops over lanes and vehicles that
call one small numpy function per element. This module replaces the hottest of them with
batched versions that compute the same float64 operations in the same order on arrays (so the
same bits; `tests/test_highway_fast.py` compares every step of seeded episodes of each paper env
with stock highway-env):

* ``RoadNetwork.get_closest_lane_index`` (each vehicle, each simulation frame): the
  heading-weighted distance to every lane at once per lane geometry (straight, sine, circular;
  any other lane type through its own method), and for all the vehicles moved in a frame
  together (a vehicle's move does not read another's lane).
* ``Road.neighbour_vehicles`` (IDM and MOBIL, several per vehicle and frame): while the vehicles
  decide (``Road.act``, in which none of the vehicle classes allowed moves) the road objects'
  coordinates on each searched lane are computed once and sorted, and each search bisects them,
  ties resolved as highway-env's loop resolves them; ``lane_distance_to`` reads the same
  coordinates. Outside that phase one search is one batch over the road objects.
* ``Road.step``'s collision loop: the spherical pre-check of every pair at once; only pairs that
  pass it reach ``handle_collisions`` (for the others it changes nothing).
* ``RegulatedRoad.enforce_road_rules`` (intersection): each vehicle's constant-speed trajectory
  is predicted once per call instead of once per pair, and the pairs' distances are batched; the
  rectangle test runs only where highway-env's loop reaches it.
* ``np.clip`` of one number (a dozen per vehicle and frame in the IDM and steering controllers):
  plain comparisons returning the same numpy scalar, through vehicle classes whose methods are
  highway-env's own code run with that ``clip``.

The batched dots are ``np.vecdot``, which runs the same float64 dot kernel as ``np.dot`` on one
pair of rows (highway-env's form), and numpy's transcendental functions give the same bits on one
element as on many; the tests hold both to it. Each replacement falls back to highway-env's own
code wherever its inputs are not the ones it was written for (another lane class, a vehicle
class overriding the methods involved, the connected-lanes neighbour search).

`use_fast_highway(env)` installs it on one env: its road and road network are switched to the
subclasses of highway-env's classes defined here as soon as the env makes them (each reset), its
IDM and MDP vehicles at each simulation frame (so vehicles spawned during an episode too);
copies and pickles keep them; other envs in the process are untouched. It is pinned to the
highway-env version it was checked against (`TESTED_VERSION`): with any other version installed
(or numpy < 2, which lacks ``np.vecdot``) it warns once and leaves the env as it is.

Measured (``benchmarks/highway_step.py``, random actions, with the pandas-free observation of
`acoe.envs.highway_observation`; ±10% between runs on a loaded 2-core machine): 3.8× the env steps/s
of stock highway-env on highway-fast-v0, 2.5× on merge-v0, 3.9× on roundabout-v0 and 3.5× on
intersection-v0.
"""

from __future__ import annotations

import functools
import types
import warnings
from bisect import bisect_left, bisect_right
from typing import Any

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    import highway_env
    from highway_env import utils
    from highway_env.road import lane as _lane
    from highway_env.road.lane import CircularLane, SineLane, StraightLane
    from highway_env.road.regulation import RegulatedRoad
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.controller import ControlledVehicle, MDPVehicle
    from highway_env.vehicle.kinematics import Vehicle
    from highway_env.vehicle.objects import Landmark, RoadObject

#: The highway-env version whose trajectories the fast path reproduces (checked by the tests).
TESTED_VERSION = "1.12.2"


def installed_version() -> str:
    """The installed highway-env's version string."""
    return str(getattr(highway_env, "__version__", ""))


# ----------------------------------------------------------------------------------------------
# Lane geometry, batched: the arithmetic of highway-env's lane methods on arrays of lanes or of
# positions. np.vecdot on float64 rows runs the same dot kernel as np.dot on one row (the tests
# pin this), and the transcendental functions run the same loop on one element as on many.
# ----------------------------------------------------------------------------------------------


def _wrap_to_pi(x):
    """``utils.wrap_to_pi`` on an array."""
    return ((x + np.pi) % (2 * np.pi)) - np.pi


class _LaneTable:
    """A network's lanes in ``graph`` order, their geometry as arrays by lane type.

    ``lanes``: the lane objects (identity is what `matches` checks); ``indexes``: their
    ``(from, to, id)``. Straight and sine lanes ``[k, 2]`` starts and directions, circular lanes
    ``[c, 2]`` centers and ``[c]`` radii/phases; lanes of any other type are kept as objects.
    """

    def __init__(self, graph):
        self.lanes, self.indexes = [], []
        for _from, to_dict in graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    self.lanes.append(lane)
                    self.indexes.append((_from, _to, _id))
        kinds = [type(lane) for lane in self.lanes]
        self.straight = np.array([k in (StraightLane, SineLane) for k in kinds], dtype=bool)
        self.circular = np.array([k is CircularLane for k in kinds], dtype=bool)
        self.other = [i for i, k in enumerate(kinds) if k not in (StraightLane, SineLane, CircularLane)]
        st = [lane for lane, m in zip(self.lanes, self.straight) if m]
        self.s_start = np.array([lane.start for lane in st], dtype=np.float64).reshape(-1, 2)
        self.s_dir = np.array([lane.direction for lane in st], dtype=np.float64).reshape(-1, 2)
        self.s_lat = np.array([lane.direction_lateral for lane in st], dtype=np.float64).reshape(-1, 2)
        self.s_len = np.array([lane.length for lane in st], dtype=np.float64)
        self.s_heading = np.array([lane.heading for lane in st], dtype=np.float64)
        sine = [type(lane) is SineLane for lane in st]
        self.sine = np.array(sine, dtype=bool)
        self.any_sine = any(sine)
        self.amplitude = np.array([lane.amplitude if s else 0.0 for lane, s in zip(st, sine)], dtype=np.float64)
        self.pulsation = np.array([lane.pulsation if s else 0.0 for lane, s in zip(st, sine)], dtype=np.float64)
        self.phase = np.array([lane.phase if s else 0.0 for lane, s in zip(st, sine)], dtype=np.float64)
        ci = [lane for lane, m in zip(self.lanes, self.circular) if m]
        self.c_center = np.array([lane.center for lane in ci], dtype=np.float64).reshape(-1, 2)
        self.c_radius = np.array([lane.radius for lane in ci], dtype=np.float64)
        self.c_start = np.array([lane.start_phase for lane in ci], dtype=np.float64)
        self.c_dir = np.array([lane.direction for lane in ci], dtype=np.float64)
        self.c_len = np.array([lane.length for lane in ci], dtype=np.float64)
        self.n_straight, self.n_circular = len(st), len(ci)

    def matches(self, graph) -> bool:
        """Whether `graph` still holds exactly these lane objects, in this order."""
        return self.lanes == [lane for to in graph.values() for ids in to.values() for lane in ids]

    def distances(self, positions: np.ndarray, headings) -> np.ndarray:
        """``lane.distance_with_heading(position, heading)`` for each row of `positions` ``[v, 2]``
        [m] and of `headings` ``[v]`` [rad] (None: ``lane.distance``) and each lane:
        ``[v, n]`` float64."""
        out = np.empty((len(positions), len(self.lanes)), dtype=np.float64)
        heading = None if headings is None else headings[:, None]
        if self.n_straight:
            delta = positions[:, None, :] - self.s_start
            s = np.vecdot(delta, self.s_dir)
            r = np.vecdot(delta, self.s_lat)
            heading_at = self.s_heading
            if self.any_sine:
                arg = self.pulsation * s + self.phase
                r = np.where(self.sine, r - self.amplitude * np.sin(arg), r)
                heading_at = np.where(
                    self.sine, heading_at + np.arctan(self.amplitude * self.pulsation * np.cos(arg)), heading_at
                )
            out[:, self.straight] = _distance(s, r, self.s_len, heading, heading_at)
        if self.n_circular:
            delta = positions[:, None, :] - self.c_center
            phi = np.arctan2(delta[..., 1], delta[..., 0])
            phi = self.c_start + _wrap_to_pi(phi - self.c_start)
            radial = np.sqrt(np.vecdot(delta, delta))
            s = self.c_dir * (phi - self.c_start) * self.c_radius
            r = self.c_dir * (self.c_radius - radial)
            heading_at = None
            if heading is not None:
                heading_at = (self.c_dir * s / self.c_radius + self.c_start) + np.pi / 2 * self.c_dir
            out[:, self.circular] = _distance(s, r, self.c_len, heading, heading_at)
        for i in self.other:
            for k, position in enumerate(positions):
                out[k, i] = self.lanes[i].distance_with_heading(position, None if headings is None else headings[k])
        return out


def _distance(s, r, length, heading, heading_at):
    """``AbstractLane.distance_with_heading`` (``distance`` when `heading` is None), batched."""
    d = np.abs(r) + np.maximum(s - length, 0.0) + np.maximum(0.0 - s, 0.0)
    if heading is None:
        return d
    return d + 1.0 * np.abs(_wrap_to_pi(heading - heading_at))


def _lane_coordinates(lane, positions: np.ndarray):
    """``lane.local_coordinates`` of each row of `positions` ``[m, 2]``: ``(s [m], r [m])``, or
    None for a lane type not batched here."""
    kind = type(lane)
    if kind is StraightLane or kind is SineLane:
        delta = positions - lane.start
        s = np.vecdot(delta, lane.direction)
        r = np.vecdot(delta, lane.direction_lateral)
        if kind is SineLane:
            r = r - lane.amplitude * np.sin(lane.pulsation * s + lane.phase)
        return s, r
    if kind is CircularLane:
        delta = positions - lane.center
        phi = np.arctan2(delta[:, 1], delta[:, 0])
        phi = lane.start_phase + _wrap_to_pi(phi - lane.start_phase)
        radial = np.sqrt(np.vecdot(delta, delta))
        return lane.direction * (phi - lane.start_phase) * lane.radius, lane.direction * (lane.radius - radial)
    return None


def _on_lane(lane, s, r, margin: float):
    """``lane.on_lane(position, s, r, margin)`` for arrays `s`, `r` (lanes of constant width)."""
    return (
        (np.abs(r) <= lane.width / 2 + margin) & (-lane.VEHICLE_LENGTH <= s) & (s < lane.length + lane.VEHICLE_LENGTH)
    )


_OWN_ON_LANE = _lane.AbstractLane.on_lane
_OWN_WIDTH_AT = {
    StraightLane: StraightLane.width_at,
    SineLane: StraightLane.width_at,
    CircularLane: CircularLane.width_at,
}


def _batchable(lane) -> bool:
    """Whether `lane` is of a type `_lane_coordinates`/`_on_lane` reproduce exactly."""
    kind = type(lane)
    return kind in _OWN_WIDTH_AT and kind.on_lane is _OWN_ON_LANE and kind.width_at is _OWN_WIDTH_AT[kind]


def _positions(objects) -> np.ndarray | None:
    """The ``[m, 2]`` float64 stack of the objects' positions, or None if they are not all such."""
    if not objects:
        return None
    try:
        positions = np.array([o.position for o in objects])
    except (ValueError, TypeError):
        return None
    if positions.dtype != np.float64 or positions.shape != (len(objects), 2):
        return None
    return positions


# ----------------------------------------------------------------------------------------------
# Road network and roads.
# ----------------------------------------------------------------------------------------------


class FastRoadNetwork(RoadNetwork):
    """`RoadNetwork` whose ``get_closest_lane_index`` measures all lanes at once."""

    def _table(self) -> _LaneTable:
        table = self.__dict__.get("_acoe_lanes")
        if table is None or not table.matches(self.graph):
            table = _LaneTable(self.graph)
            self.__dict__["_acoe_lanes"] = table
        return table

    def get_closest_lane_index(self, position, heading=None):
        if type(position) is not np.ndarray or position.shape != (2,) or position.dtype != np.float64:
            return RoadNetwork.get_closest_lane_index(self, position, heading)
        table = self._table()
        if not table.lanes:
            return RoadNetwork.get_closest_lane_index(self, position, heading)
        headings = None if heading is None else np.array([heading], dtype=np.float64)
        return table.indexes[int(np.argmin(table.distances(position[None], headings)[0]))]

    def closest_lane_indexes(self, positions: np.ndarray, headings: np.ndarray) -> list:
        """``get_closest_lane_index`` of each row of `positions` ``[v, 2]`` and `headings` ``[v]``."""
        table = self._table()
        indexes = table.indexes
        return [indexes[i] for i in np.argmin(table.distances(positions, headings), axis=1).tolist()]

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_acoe_")}


class _FastRoadMixin:
    """``neighbour_vehicles`` and the collision loop of ``step``, batched (see the module)."""

    # the attributes of the highway-env ``Road`` this is mixed into (declared, not set here)
    vehicles: list[Vehicle]
    objects: list[RoadObject]
    network: RoadNetwork
    record_history: bool
    neighbour_vehicles_connected_lanes: bool

    def __getstate__(self):
        # what is stacked for one decision or move phase stays with this road (a copy made
        # during one falls back to highway-env's own code)
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_acoe_")}

    def act(self) -> None:
        """``Road.act``, the vehicles first switched to the fast classes, and the road objects'
        positions stacked once for all neighbour searches of the phase (no vehicle of the
        classes allowed here moves while deciding)."""
        for v in self.vehicles:
            fast = _VEHICLES.get(type(v))
            if fast is not None:
                v.__class__ = fast
        if all(type(v).act in _STILL_ACTS for v in self.vehicles):
            self.__dict__["_acoe_act"] = _ActPhase(self)
        try:
            for vehicle in self.vehicles:
                vehicle.act()
        finally:
            self.__dict__.pop("_acoe_act", None)

    def neighbour_vehicles(self, vehicle, lane_index=None):
        lane_index = lane_index or vehicle.lane_index
        if not lane_index or self.neighbour_vehicles_connected_lanes:
            return Road.neighbour_vehicles(self, vehicle, lane_index)
        lane = self.network.get_lane(lane_index)
        if not _batchable(lane):
            return Road.neighbour_vehicles(self, vehicle, lane_index)
        phase = self.__dict__.get("_acoe_act")
        if phase is not None and phase.positions is not None:
            return phase.neighbours(lane, vehicle)
        others = [v for v in self.vehicles + self.objects if v is not vehicle and not isinstance(v, Landmark)]
        if not others:
            return None, None
        positions = _positions(others)
        if positions is None:
            return Road.neighbour_vehicles(self, vehicle, lane_index)
        s = lane.local_coordinates(vehicle.position)[0]
        s_v, r_v = _lane_coordinates(lane, positions)
        on = _on_lane(lane, s_v, r_v, 1)
        v_front = v_rear = None
        ahead = on & (s <= s_v)
        if ahead.any():
            # the last of the nearest ahead (highway-env keeps replacing on ties)
            nearest = ahead & (s_v == s_v[ahead].min())
            v_front = others[len(nearest) - 1 - int(np.argmax(nearest[::-1]))]
        behind = on & (s_v < s)
        if behind.any():
            v_rear = others[int(np.argmax(behind & (s_v == s_v[behind].max())))]  # the first
        return v_front, v_rear

    def step(self, dt: float) -> None:
        """``Road.step``: the vehicles' lane updates after their moves are made together (a
        vehicle's move does not read another's lane), then the collisions."""
        pending: list[Vehicle] | None = (
            [] if isinstance(self.network, FastRoadNetwork) and not self.record_history else None
        )
        self.__dict__["_acoe_moved"] = pending
        try:
            for vehicle in self.vehicles:
                vehicle.step(dt)
        finally:
            self.__dict__.pop("_acoe_moved", None)
        if pending:
            self._update_lanes(pending)
        self._handle_collisions(dt)

    def _update_lanes(self, moved: list) -> None:
        """``Vehicle.on_state_update`` of the `moved` vehicles, all lanes measured at once."""
        positions = _positions(moved)
        if positions is None:
            for vehicle in moved:
                Vehicle.on_state_update(vehicle)
            return
        headings = np.array([v.heading for v in moved], dtype=np.float64)
        network = self.network
        for vehicle, index in zip(moved, network.closest_lane_indexes(positions, headings)):
            vehicle.lane_index = index
            vehicle.lane = network.get_lane(index)

    def _handle_collisions(self, dt: float) -> None:
        """``Road.step``'s collision loop, calling ``handle_collisions`` only for the pairs that
        pass its spherical pre-check (for the others it changes nothing)."""
        vehicles, objects = self.vehicles, self.objects
        everything = vehicles + objects
        positions = _positions(everything)
        own = all(
            type(o).handle_collisions is RoadObject.handle_collisions
            and type(o)._is_colliding is RoadObject._is_colliding
            for o in everything
        )
        if positions is None or not own:
            for i, vehicle in enumerate(vehicles):
                for other in vehicles[i + 1 :]:
                    vehicle.handle_collisions(other, dt)
                for other in objects:
                    vehicle.handle_collisions(other, dt)
            return
        n = len(vehicles)
        diagonal = np.array([o.diagonal for o in everything], dtype=np.float64)
        speed = np.array([v.speed for v in vehicles], dtype=np.float64)
        delta = positions[None, :, :] - positions[:n, None, :]  # other - self
        distance = np.sqrt(np.vecdot(delta, delta))
        reach = (diagonal[:n, None] + diagonal[None, :]) / 2 + speed[:, None] * dt
        close = ~(distance > reach) & _later(n, len(everything))
        for i, j in zip(*np.nonzero(close)):
            vehicles[i].handle_collisions(everything[j], dt)


@functools.lru_cache(maxsize=64)
def _later(n: int, m: int) -> np.ndarray:
    """``[n, m]`` bool: object j comes after vehicle i in ``Road.step``'s collision loop."""
    mask = np.triu(np.ones((n, m), dtype=bool), 1)
    mask.flags.writeable = False
    return mask


class _ActPhase:
    """What stays fixed while the vehicles of a road decide (``Road.act``): the road objects a
    neighbour search looks at (Landmarks excluded), their ``[m, 2]`` positions and, per lane
    searched, their longitudinal coordinates ``[m]`` and the objects on it sorted by them."""

    def __init__(self, road):
        self.objects = [v for v in road.vehicles + road.objects if not isinstance(v, Landmark)]
        self.positions = _positions(self.objects)
        self.index = {id(v): i for i, v in enumerate(self.objects)}
        self.lanes = {}

    def lane(self, lane):
        """``(s [m] float64, sorted (s, index) of the objects on it, their s)`` for `lane`."""
        found = self.lanes.get(id(lane))
        if found is None:
            s, r = _lane_coordinates(lane, self.positions)
            on = np.nonzero(_on_lane(lane, s, r, 1))[0]
            entries = sorted(zip(s[on].tolist(), on.tolist()))  # ties in index order
            found = self.lanes[id(lane)] = (s, entries, [e[0] for e in entries], lane)
        return found[:3]

    def neighbours(self, lane, vehicle):
        """``Road.neighbour_vehicles(vehicle, <lane's index>)``: the nearest object on `lane` at
        or ahead of `vehicle` (the last of equals, as highway-env keeps replacing on ties) and
        the nearest behind (the first of equals)."""
        s_all, entries, values = self.lane(lane)
        mine = self.index.get(id(vehicle), -1)
        s = float(s_all[mine]) if mine >= 0 else float(lane.local_coordinates(vehicle.position)[0])
        if s != s or not entries:
            return None, None
        n, split = len(entries), bisect_left(values, s)
        v_front = v_rear = None
        i = split
        while i < n and entries[i][1] == mine:
            i += 1
        if i < n:
            j = bisect_right(values, values[i]) - 1
            while entries[j][1] == mine:
                j -= 1
            v_front = self.objects[entries[j][1]]
        k = split - 1
        while k >= 0 and entries[k][1] == mine:
            k -= 1
        if k >= 0:
            j = bisect_left(values, values[k])
            while entries[j][1] == mine:
                j += 1
            v_rear = self.objects[entries[j][1]]
        return v_front, v_rear

    def lane_distance(self, vehicle, other, lane):
        """``vehicle.lane_distance_to(other, lane)`` from the stacked coordinates, or None when
        either is not among the stacked objects."""
        i, j = self.index.get(id(vehicle)), self.index.get(id(other))
        if i is None or j is None or not _batchable(lane):
            return None
        s = self.lane(lane)[0]
        if type(lane) is CircularLane:
            return s[j] - s[i]
        return float(s[j]) - float(s[i])


class FastRoad(_FastRoadMixin, Road):
    """`Road` with batched neighbour search and collision pre-check."""


class FastRegulatedRoad(_FastRoadMixin, RegulatedRoad):
    """`RegulatedRoad` (intersection) with the batched road methods and conflict search."""

    def step(self, dt: float) -> None:
        self.steps += 1
        if self.steps % int(1 / dt / self.REGULATION_FREQUENCY) == 0:
            self.enforce_road_rules()
        _FastRoadMixin.step(self, dt)

    def enforce_road_rules(self) -> None:
        self.__dict__["_acoe_trajectories"] = {}
        try:
            RegulatedRoad.enforce_road_rules(self)
        finally:
            self.__dict__.pop("_acoe_trajectories", None)

    @staticmethod
    def _trajectory(v, times):
        """``v.predict_trajectory_constant_speed(times)`` as ``(positions, headings, [k, 2]
        positions)``, memoized on `v`'s road during one ``enforce_road_rules`` (which changes no
        vehicle's route, lane, position or speed) for vehicles predicting as `ControlledVehicle`."""
        road = getattr(v, "road", None)
        cache = road.__dict__.get("_acoe_trajectories") if road is not None else None
        pure = type(v).predict_trajectory_constant_speed is ControlledVehicle.predict_trajectory_constant_speed
        key = id(v)
        if cache is not None and pure and key in cache:
            return cache[key][1]
        positions, headings = v.predict_trajectory_constant_speed(times)
        out = (positions, headings, np.array(positions, dtype=np.float64))
        if cache is not None and pure:
            cache[key] = (v, out)  # v kept alive so that its id stays its own
        return out

    @staticmethod
    def is_conflict_possible(v1, v2, horizon: int = 3, step: float = 0.25):
        """``RegulatedRoad.is_conflict_possible``: trajectories memoized, distances batched."""
        if (horizon, step) != (3, 0.25):
            return RegulatedRoad.is_conflict_possible(v1, v2, horizon, step)
        times = np.arange(step, horizon, step)
        positions_1, headings_1, p1 = FastRegulatedRoad._trajectory(v1, times)
        positions_2, headings_2, p2 = FastRegulatedRoad._trajectory(v2, times)
        k = min(len(positions_1), len(positions_2))
        if k == 0:
            return None
        if p1.shape != (len(positions_1), 2) or p2.shape != (len(positions_2), 2):
            return RegulatedRoad.is_conflict_possible(v1, v2, horizon, step)
        delta = p2[:k] - p1[:k]
        far = np.sqrt(np.vecdot(delta, delta)) > v1.LENGTH
        for t in np.nonzero(~far)[0]:
            if utils.rotated_rectangles_intersect(
                (positions_1[t], 1.5 * v1.LENGTH, 0.9 * v1.WIDTH, headings_1[t]),
                (positions_2[t], 1.5 * v2.LENGTH, 0.9 * v2.WIDTH, headings_2[t]),
            ):
                return True
        return None


# ----------------------------------------------------------------------------------------------
# Vehicles: highway-env's own methods, run with a numpy whose ``clip`` of one number is plain
# comparisons.
# ----------------------------------------------------------------------------------------------

_NUMBER = (int, float, np.float64)
_LARGE = 2**62


def scalar_clip(a, a_min, a_max, *args, **kwargs):
    """``np.clip``, computed without an array where `a` and the bounds are plain numbers: the same
    value and type (``np.float64``, ``np.int64`` for ints), NaN propagated as numpy does."""
    ta, tl, th = type(a), type(a_min), type(a_max)
    if not args and not kwargs and tl in _NUMBER and th in _NUMBER and a_min == a_min and a_max == a_max:
        if ta is float or ta is np.float64:
            if a != a:
                return np.float64(a)
            x = a if a >= a_min else a_min
            return np.float64(x if x <= a_max else a_max)
        if (
            ta is int
            and tl is int
            and th is int
            and -_LARGE < a < _LARGE
            and -_LARGE < a_min < _LARGE
            and -_LARGE < a_max < _LARGE
        ):
            x = a if a >= a_min else a_min
            return np.int64(x if x <= a_max else a_max)
    return np.clip(a, a_min, a_max, *args, **kwargs)


#: numpy as highway-env's vehicle methods see it here: numpy's own names, `scalar_clip` as clip.
_numpy = types.ModuleType("numpy")
_numpy.__dict__.update(np.__dict__)
_numpy.clip = scalar_clip  # type: ignore[attr-defined]  # a module object filled at runtime


def _with_scalar_clip(function):
    """`function` (highway-env's own code) run with `_numpy` as its ``np``."""
    namespace = dict(function.__globals__)
    namespace["np"] = _numpy
    out = types.FunctionType(
        function.__code__, namespace, function.__name__, function.__defaults__, function.__closure__
    )
    out.__kwdefaults__ = function.__kwdefaults__
    out.__qualname__, out.__doc__, out.__module__ = function.__qualname__, function.__doc__, __name__
    return out


def _on_state_update(self) -> None:
    """``Vehicle.on_state_update``, left to the road when it updates its moved vehicles together
    (see ``_FastRoadMixin.step``)."""
    road = self.road
    moved = road.__dict__.get("_acoe_moved") if road is not None else None
    if moved is not None:
        moved.append(self)
    else:
        Vehicle.on_state_update(self)


def _lane_distance_to(self, other, lane=None):
    """``RoadObject.lane_distance_to``, read from the road's decision-phase coordinates when
    there are some (see `_ActPhase`)."""
    if not other:
        return np.nan
    if not lane:
        assert self.lane is not None
        lane = self.lane
    road = self.road
    phase = road.__dict__.get("_acoe_act") if road is not None else None
    if phase is not None and phase.positions is not None:
        d = phase.lane_distance(self, other, lane)
        if d is not None:
            return d
    return RoadObject.lane_distance_to(self, other, lane)


class FastIDMVehicle(IDMVehicle):
    """`IDMVehicle` whose IDM and steering controllers clip numbers without arrays."""

    lane_distance_to = _lane_distance_to
    on_state_update = _on_state_update
    act = _with_scalar_clip(IDMVehicle.act)
    acceleration = _with_scalar_clip(IDMVehicle.acceleration)
    steering_control = _with_scalar_clip(ControlledVehicle.steering_control)


class FastMDPVehicle(MDPVehicle):
    """`MDPVehicle` (the agent's car) whose steering controller clips numbers without arrays."""

    lane_distance_to = _lane_distance_to
    on_state_update = _on_state_update
    act = _with_scalar_clip(MDPVehicle.act)
    steering_control = _with_scalar_clip(ControlledVehicle.steering_control)


#: Exact highway-env classes switched to the fast ones (subclasses may override what these run).
_VEHICLES = {IDMVehicle: FastIDMVehicle, MDPVehicle: FastMDPVehicle}
#: ``act`` methods that move no vehicle (the positions stacked for a decision phase stay valid).
_STILL_ACTS = frozenset(
    {Vehicle.act, ControlledVehicle.act, MDPVehicle.act, IDMVehicle.act, FastIDMVehicle.act, FastMDPVehicle.act}
)

_ROADS = {Road: FastRoad, RegulatedRoad: FastRegulatedRoad}
_NETWORKS = {RoadNetwork: FastRoadNetwork}


def _swap_road(base) -> None:
    """Switch `base`'s road and road network to the fast classes (exact stock classes only)."""
    road = getattr(base, "road", None)
    if road is None:
        return
    fast = _ROADS.get(type(road))
    if fast is not None:
        road.__class__ = fast
    network = getattr(road, "network", None)
    fast = _NETWORKS.get(type(network))
    if fast is not None:
        network.__class__ = fast


class _DefineSpacesHighway:
    """An env's ``define_spaces`` (its own or the one already installed on it) followed by the
    switch to the fast road classes: ``reset`` calls it once the new scene exists. A plain
    object holding its env, so that the env still pickles and deep copies switch their own."""

    def __init__(self, env, inner=None):
        self.env = env
        self.inner = inner

    def __call__(self) -> None:
        if self.inner is not None:
            self.inner()
        else:
            type(self.env).define_spaces(self.env)
        _swap_road(self.env)


class _MakeRoadFast:
    """An env's own road-making method (``_make_road``/``_create_road``) followed by the switch
    to the fast road classes, so that what ``_reset`` simulates before its first observation
    (intersection's warm-up frames) runs fast too. A plain object, as `_DefineSpacesHighway`."""

    def __init__(self, env, name: str):
        self.env, self.name = env, name

    def __call__(self, *args, **kwargs):
        out = getattr(type(self.env), self.name)(self.env, *args, **kwargs)
        _swap_road(self.env)
        return out


#: The road-making methods of highway-env's envs (the four paper envs use one of these).
_MAKE_ROAD = ("_make_road", "_create_road")

_warned = False


def use_fast_highway(env: Any) -> Any:
    """Make `env` (a highway-env env, possibly wrapped) simulate through the batched classes of
    this module, now and after every reset. Returns `env`. With a highway-env other than
    `TESTED_VERSION` installed, warns once and leaves `env` as it is."""
    global _warned
    version = installed_version()
    if version != TESTED_VERSION or not hasattr(np, "vecdot"):
        if not _warned:
            found = f"the installed {version}" if version != TESTED_VERSION else "numpy < 2"
            warnings.warn(
                f"acoe's fast highway simulation is checked against highway-env "
                f"{TESTED_VERSION} and numpy 2, not {found}: running highway-env's own",
                RuntimeWarning,
                stacklevel=2,
            )
            _warned = True
        return env
    base = env.unwrapped
    inner = base.__dict__.get("define_spaces")
    if not isinstance(inner, _DefineSpacesHighway):
        base.define_spaces = _DefineSpacesHighway(base, inner)
    for name in _MAKE_ROAD:
        if callable(getattr(type(base), name, None)) and name not in base.__dict__:
            setattr(base, name, _MakeRoadFast(base, name))
    _swap_road(base)
    return env
