"""The batched highway simulation gives stock highway-env's trajectories, bit for bit."""

import copy
import itertools
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

from acoe.envs.factory import PAPER_ENVS, env_info, make_vec_env

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*is out of date"),
    pytest.mark.filterwarnings("ignore:.*is not within the observation space"),
]

#: Episode length cap in the default trajectory tests (env steps; the envs' own durations are
#: 30/11/13, merge-v0 ends where its road does; random actions mostly crash before).
DURATION = {"highway-fast-v0": 15, "roundabout-v0": 11, "intersection-v0": 13}


def _fast():
    env_info("highway-fast-v0")  # registers the highway-env ids
    from acoe.envs import highway_fast

    return highway_fast


def _pair(env_id, full=False, **config):
    """(env simulated by acoe's fast path, stock highway-env env), both of `env_id`, episodes
    capped at `DURATION` unless `full`."""
    fast = _fast()
    from acoe.envs.highway_observation import use_fast_kinematics

    if not full and env_id in DURATION:
        config = {"duration": DURATION[env_id], **config}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = fast.use_fast_highway(use_fast_kinematics(gym.make(env_id, config=config)))
        b = gym.make(env_id, config=config)
    return a, b


def _stock_class(vehicle) -> str:
    """The highway-env class a vehicle is (or was switched from)."""
    return next(c for c in type(vehicle).__mro__ if c.__module__.startswith("highway_env")).__name__


def _vehicles(env):
    """Every vehicle's exact state: class, position and heading/speed bits, lanes, crash flag."""
    return [
        (
            _stock_class(v),
            v.position.tobytes(),
            np.float64(v.heading).tobytes(),
            np.float64(v.speed).tobytes(),
            v.lane_index,
            getattr(v, "target_lane_index", None),
            v.crashed,
        )
        for v in env.unwrapped.road.vehicles
    ]


def _play(env_id, episodes, seed=0, fast_vehicles=True, idle=0.0, full=False, **config):
    """Play `episodes` seeded episodes of `env_id` (configured with `config`) with the same
    pre-drawn actions in both envs (IDLE with probability `idle`, else uniform), comparing
    everything at every step. Returns the number of steps compared."""
    fast_module = _fast()
    a, b = _pair(env_id, full=full, **config)
    rng = np.random.default_rng(seed)
    actions = rng.integers(a.action_space.n, size=(episodes, 100))
    actions[rng.random(actions.shape) < idle] = 1  # IDLE in every paper env's action set
    steps = 0
    for episode in range(episodes):
        oa, _ = a.reset(seed=seed + episode)
        ob, _ = b.reset(seed=seed + episode)
        assert isinstance(a.unwrapped.road, fast_module._FastRoadMixin)
        assert not isinstance(b.unwrapped.road, fast_module._FastRoadMixin)
        assert np.array_equal(oa, ob) and _vehicles(a) == _vehicles(b)
        for action in actions[episode]:
            ra, rb = a.step(int(action)), b.step(int(action))
            steps += 1
            assert np.array_equal(ra[0], rb[0]), (env_id, episode, steps)
            assert ra[1] == rb[1] and type(ra[1]) is type(rb[1])
            assert ra[2:4] == rb[2:4]
            assert _vehicles(a) == _vehicles(b), (env_id, episode, steps)
            if ra[2] or ra[3]:
                break
        # the fast classes were in use, not just installed
        kinds = {type(v) for v in a.unwrapped.road.vehicles}
        assert fast_module.FastMDPVehicle in kinds
        assert (fast_module.FastIDMVehicle in kinds) == fast_vehicles
    return steps


@pytest.mark.parametrize("env_id", PAPER_ENVS["highway"])
def test_trajectories_equal_stock_highway_env(env_id):
    assert _play(env_id, 3) >= 3 * 2


@pytest.mark.slow
@pytest.mark.parametrize("env_id", PAPER_ENVS["highway"])
def test_trajectories_equal_stock_highway_env_many(env_id):
    """20 episodes at the envs' own durations, mostly IDLE so that many run to their end."""
    assert _play(env_id, 20, seed=100, idle=0.7, full=True) >= 20 * 4


@pytest.mark.parametrize(
    "env_id, config",
    [
        ("highway-fast-v0", {"other_vehicles_type": "highway_env.vehicle.behavior.AggressiveVehicle"}),
        ("merge-v0", {"neighbour_vehicles_connected_lanes": True}),
        ("roundabout-v0", {"show_trajectories": True}),  # the road records vehicle histories
    ],
)
def test_settings_the_fast_path_leaves_to_highway_env(env_id, config):
    """Other vehicle classes (not switched), the connected-lanes neighbour search and recorded
    histories: still highway-env's trajectories."""
    other = "other_vehicles_type" in config
    assert _play(env_id, 2, seed=7, fast_vehicles=not other, **config) >= 2


def _mid_episode(env_id, steps=3, seed=4):
    a, _ = _pair(env_id)
    a.reset(seed=seed)
    for _ in range(steps):
        a.step(1)
    return a.unwrapped


@pytest.mark.parametrize("env_id", PAPER_ENVS["highway"])
def test_closest_lane_matches_every_lane_type(env_id):
    """Random positions and headings (and no heading) over the whole network: the index
    highway-env's own search finds, one at a time and as a batch."""
    from highway_env.road.road import RoadNetwork

    network = _mid_episode(env_id).road.network
    fast = _fast()
    assert type(network) is fast.FastRoadNetwork
    rng = np.random.default_rng(1)
    centers = np.array([lane.position(lane.length / 2, 0) for lane in network.lanes_list()])
    positions = centers[rng.integers(len(centers), size=300)] + rng.normal(scale=8, size=(300, 2))
    headings = rng.uniform(-4, 4, size=300)
    own = [RoadNetwork.get_closest_lane_index(network, p, h) for p, h in zip(positions, headings)]
    assert [network.get_closest_lane_index(p, h) for p, h in zip(positions, headings)] == own
    assert network.closest_lane_indexes(positions, headings) == own
    assert [network.get_closest_lane_index(p) for p in positions[:50]] == [
        RoadNetwork.get_closest_lane_index(network, p) for p in positions[:50]
    ]
    assert len(set(own)) > 1


@pytest.mark.parametrize("env_id", PAPER_ENVS["highway"])
def test_neighbours_match_on_every_lane(env_id):
    """Every vehicle, every lane of the network: highway-env's neighbours, outside and inside a
    decision phase (stacked coordinates)."""
    from highway_env.road.road import Road

    fast = _fast()
    road = _mid_episode(env_id).road
    lanes = list(road.network.lanes_dict())
    own = [Road.neighbour_vehicles(road, v, i) for v in road.vehicles for i in lanes]
    assert [road.neighbour_vehicles(v, i) for v in road.vehicles for i in lanes] == own
    road.__dict__["_acoe_act"] = fast._ActPhase(road)
    try:
        assert [road.neighbour_vehicles(v, i) for v in road.vehicles for i in lanes] == own
        d_own = [type(v).__mro__[1].lane_distance_to(v, w) for v, w in itertools.permutations(road.vehicles, 2)]
        d_fast = [v.lane_distance_to(w) for v, w in itertools.permutations(road.vehicles, 2)]
    finally:
        road.__dict__.pop("_acoe_act")
    assert [np.float64(d).tobytes() for d in d_fast] == [np.float64(d).tobytes() for d in d_own]
    assert [type(d) for d in d_fast] == [type(d) for d in d_own]
    assert any(f is not None for f, _ in own) and any(r is not None for _, r in own)


def test_neighbours_ties_resolved_as_highway_env():
    """Vehicles at the very same longitudinal position: the last of them ahead, the first
    behind, as highway-env's loop picks them."""
    from highway_env.road.road import Road
    from highway_env.vehicle.behavior import IDMVehicle

    fast = _fast()
    env = _mid_episode("highway-fast-v0", steps=1)
    road, ego = env.road, env.vehicle
    lane = road.network.get_lane(ego.lane_index)
    s = lane.local_coordinates(ego.position)[0]
    twins = [IDMVehicle(road, lane.position(s + d, 0)) for d in (0.25, 0.25, -0.25, -0.25)]
    road.vehicles.extend(twins)
    own = Road.neighbour_vehicles(road, ego)
    assert own == (twins[1], twins[2])
    assert road.neighbour_vehicles(ego) == own
    road.__dict__["_acoe_act"] = fast._ActPhase(road)
    try:
        assert road.neighbour_vehicles(ego) == own
    finally:
        road.__dict__.pop("_acoe_act")


def test_connected_lanes_search_falls_back_to_highway_env(monkeypatch):
    from highway_env.road.road import Road

    road = _mid_episode("merge-v0").road
    road.neighbour_vehicles_connected_lanes = True
    calls = []
    own = Road.neighbour_vehicles
    monkeypatch.setattr(Road, "neighbour_vehicles", lambda *a, **k: calls.append(1) or own(*a, **k))
    road.neighbour_vehicles(road.vehicles[0])
    assert calls == [1]


@pytest.mark.parametrize(
    "a", [0.0, -0.0, 0.5, -2.5, 3, -3, 0, 7, np.inf, -np.inf, np.nan, np.float64(0.25), np.float64(-0.0), np.pi / 4]
)
def test_scalar_clip_is_numpys(a):
    clip = _fast().scalar_clip
    bounds = [0, -0.0, 0.0, 1, -1.0, np.pi / 4, -np.pi / 4, np.float64(2.0), np.inf]
    for lo, hi in itertools.product(bounds, repeat=2):
        want, got = np.clip(a, lo, hi), clip(a, lo, hi)
        assert type(got) is type(want)
        assert np.float64(got).tobytes() == np.float64(want).tobytes() or (np.isnan(got) and np.isnan(want))
    assert clip(np.array([2.0, -2.0]), -1, 1).tolist() == [1.0, -1.0]  # arrays: numpy's own
    assert np.isnan(clip(0.5, np.nan, 1.0)) == np.isnan(np.clip(0.5, np.nan, 1.0))


def test_copies_and_pickles_keep_the_fast_path():
    """A deep copy and a pickled env simulate through the fast classes and step like the
    original; the original is untouched by the copy's steps."""
    fast = _fast()
    a, _ = _pair("intersection-v0")
    a.reset(seed=2)
    a.step(1)
    twin = copy.deepcopy(a.unwrapped)
    back = pickle.loads(pickle.dumps(a.unwrapped))
    for other in (twin, back):
        assert type(other.road) is fast.FastRegulatedRoad
        assert type(other.road.network) is fast.FastRoadNetwork
        assert not any(k.startswith("_acoe_") for k in other.road.__dict__)
    before = _vehicles(a)
    r_twin, r_back = twin.step(2), back.step(2)
    assert _vehicles(a) == before
    r_a = a.step(2)
    assert np.array_equal(r_a[0], r_twin[0]) and np.array_equal(r_a[0], r_back[0])
    assert _vehicles(a) == _vehicles(twin) == _vehicles(back)
    back.reset(seed=3)
    assert type(back.road) is fast.FastRegulatedRoad


def test_other_highway_env_versions_run_stock(monkeypatch):
    """The fast path is pinned: another installed version leaves the env as highway-env made it,
    with one warning however many envs are made."""
    fast = _fast()
    monkeypatch.setattr(fast, "installed_version", lambda: "1.13.0")
    monkeypatch.setattr(fast, "_warned", False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        envs = [fast.use_fast_highway(gym.make("highway-fast-v0")) for _ in range(2)]
    ours = [w for w in caught if "checked against highway-env 1.12.2" in str(w.message)]
    assert len(ours) == 1 and "1.13.0" in str(ours[0].message)
    for env in envs:
        env.reset(seed=0)
        assert not isinstance(env.unwrapped.road, fast._FastRoadMixin)
    monkeypatch.setattr(fast, "installed_version", lambda: fast.TESTED_VERSION)
    env = fast.use_fast_highway(gym.make("highway-fast-v0"))
    env.reset(seed=0)
    assert isinstance(env.unwrapped.road, fast._FastRoadMixin)


def test_numpy_without_vecdot_runs_stock(monkeypatch):
    fast = _fast()
    env = gym.make("highway-fast-v0")
    monkeypatch.setattr(fast, "_warned", False)
    monkeypatch.delattr(np, "vecdot")
    with pytest.warns(RuntimeWarning, match="not numpy < 2"):
        fast.use_fast_highway(env)
    monkeypatch.undo()
    env.reset(seed=0)
    assert not isinstance(env.unwrapped.road, fast._FastRoadMixin)


def test_make_vec_env_uses_it():
    fast = _fast()
    venv = make_vec_env("roundabout-v0", n_envs=1, seed=0, training=False)
    try:
        venv.reset()
        assert type(venv.envs[0].unwrapped.road) is fast.FastRoad
    finally:
        venv.close()


def test_intersection_conflicts_match():
    """Every pair of vehicles at several intersection states, trajectories memoized as during
    ``enforce_road_rules``: highway-env's answer (True or None), both answers occurring."""
    from highway_env.road.regulation import RegulatedRoad

    fast = _fast()
    a, _ = _pair("intersection-v0")
    answers = []
    for seed in range(3):
        a.reset(seed=seed)
        for _ in range(4):
            a.step(1)
            road = a.unwrapped.road
            pairs = list(itertools.combinations(road.vehicles, 2))
            own = [RegulatedRoad.is_conflict_possible(v, w) for v, w in pairs]
            road.__dict__["_acoe_trajectories"] = {}
            try:
                assert [fast.FastRegulatedRoad.is_conflict_possible(v, w) for v, w in pairs] == own
            finally:
                road.__dict__.pop("_acoe_trajectories")
            answers += own
    assert True in answers and None in answers


def test_closest_lane_follows_lanes_added_later():
    """A lane added to the network after its first search is searched too."""
    from highway_env.road.lane import StraightLane
    from highway_env.road.road import RoadNetwork

    network = _mid_episode("highway-fast-v0", steps=1).road.network
    position = np.array([50.0, 40.0])
    assert network.get_closest_lane_index(position, 0.0) != ("x", "y", 0)
    network.add_lane("x", "y", StraightLane([0.0, 40.0], [100.0, 40.0]))
    assert (
        network.get_closest_lane_index(position, 0.0)
        == ("x", "y", 0)
        == RoadNetwork.get_closest_lane_index(network, position, 0.0)
    )
