"""The pandas-free Kinematics observation gives highway-env's own array, bit for bit."""

import gymnasium as gym
import numpy as np
import pytest

from acoe.envs.factory import PAPER_ENVS, env_info, make_vec_env

pytestmark = [
    pytest.mark.filterwarnings("ignore:.*is out of date"),
    pytest.mark.filterwarnings("ignore:.*is not within the observation space"),
]


def _highway():
    env_info("highway-fast-v0")  # registers the highway-env ids
    from highway_env.envs.common.observation import KinematicObservation

    from acoe.envs.highway_observation import FastKinematicObservation, use_fast_kinematics

    return KinematicObservation, FastKinematicObservation, use_fast_kinematics


@pytest.mark.parametrize("env_id", PAPER_ENVS["highway"])
def test_trajectories_equal_highway_envs_own(env_id):
    """Same seed, same actions: the fast env and highway-env's own give the same observations,
    rewards and ends (two short episodes of each paper env)."""
    _, fast_cls, use_fast = _highway()
    fast, plain = use_fast(gym.make(env_id)), gym.make(env_id)
    rng = np.random.default_rng(3)
    steps = 0
    for episode in range(2):
        a, _ = fast.reset(seed=episode)
        b, _ = plain.reset(seed=episode)
        assert type(fast.unwrapped.observation_type) is fast_cls  # survives the reset
        assert type(plain.unwrapped.observation_type) is not fast_cls
        assert a.dtype == b.dtype == np.float32 and np.array_equal(a, b)
        for _ in range(8):
            action = int(rng.integers(fast.action_space.n))
            a, ra, ta, ua, _ = fast.step(action)
            b, rb, tb, ub, _ = plain.step(action)
            assert np.array_equal(a, b) and ra == rb and (ta, ua) == (tb, ub), (env_id, episode)
            steps += 1
            if ta or ua:
                break
    assert steps >= 8


def _observations(env_id, **config):
    """(fast observe, highway-env's observe) at the same state of `env_id` configured with `config`."""
    base_cls, fast_cls, use_fast = _highway()
    env = use_fast(gym.make(env_id, config={"observation": {"type": "Kinematics", **config}}))
    env.reset(seed=5)
    for _ in range(3):
        env.step(1)
    observation = env.unwrapped.observation_type
    assert type(observation) is fast_cls
    state = env.unwrapped.np_random.bit_generator.state
    fast = observation.observe()
    env.unwrapped.np_random.bit_generator.state = state  # "shuffled" draws from the env's RNG
    return fast, base_cls.observe(observation), env


@pytest.mark.parametrize(
    "config",
    [
        {"absolute": True},
        {"order": "shuffled"},
        {"normalize": False},
        {"clip": False, "vehicles_count": 8, "see_behind": True},
        {
            "features": [
                "presence",
                "x",
                "y",
                "vx",
                "vy",
                "heading",
                "cos_h",
                "sin_h",
                "cos_d",
                "sin_d",
                "long_off",
                "lat_off",
                "ang_off",
            ],
            "observe_intentions": True,
        },
        {"features": ["x", "cos_h", "presence"], "features_range": {"x": [-50, 50]}},
        {"vehicles_count": 1},
        {"features": ["presence", "x", "x"]},  # highway-env repeats the column: so does the fallback
        {"features_range": {"x": [-50, 50, 0], "vx": [-20, 20]}},  # extra range entries are ignored
    ],
)
def test_each_observation_setting_matches(config):
    fast, own, _ = _observations("highway-fast-v0", **config)
    assert fast.dtype == own.dtype == np.float32 and fast.shape == own.shape
    assert np.array_equal(fast, own)


def test_obstacles_match_and_unknown_records_fall_back(monkeypatch):
    """A road object is observed like highway-env does (no speed, its heading's cosine); a
    feature only vehicles have falls back to highway-env's observe (a NaN for the object)."""
    base_cls, _, _ = _highway()
    from highway_env.vehicle.objects import Obstacle

    own_observe = base_cls.observe
    calls = []
    monkeypatch.setattr(base_cls, "observe", lambda self: calls.append(1) or own_observe(self))
    for features, falls_back in (
        (["presence", "x", "y", "vx", "vy", "cos_h"], False),
        (["presence", "x", "heading"], True),
    ):
        _, _, env = _observations("highway-fast-v0", features=features)
        road, ego = env.unwrapped.road, env.unwrapped.vehicle
        obstacle = Obstacle(road, ego.position + np.array([8.0, 0.0]), heading=0.3)
        road.objects.append(obstacle)
        observation = env.unwrapped.observation_type
        assert obstacle in road.close_objects_to(ego, env.unwrapped.PERCEPTION_DISTANCE, count=4, see_behind=False)
        calls.clear()
        fast = observation.observe()
        assert len(calls) == int(falls_back)
        own = own_observe(observation)
        assert np.array_equal(fast, own, equal_nan=True)
        assert np.isnan(fast).any() == falls_back


def test_make_vec_env_uses_it():
    _, fast_cls, _ = _highway()
    venv = make_vec_env("highway-fast-v0", n_envs=1, seed=0, training=False)
    try:
        venv.reset()
        assert type(venv.envs[0].unwrapped.observation_type) is fast_cls
    finally:
        venv.close()


def test_copies_and_pickles_keep_their_own_fast_observation():
    """A deep copy (as tree-search planners make) swaps its own observation types, reconfigured;
    a pickled env comes back observing the same way."""
    import copy
    import pickle

    _, fast_cls, use_fast = _highway()
    env = use_fast(gym.make("highway-fast-v0")).unwrapped
    env.reset(seed=2)
    twin = copy.deepcopy(env)
    twin.configure({"observation": {"type": "Kinematics", "vehicles_count": 9}})
    obs, _ = twin.reset(seed=2)
    assert obs.shape == (9, 5) and type(twin.observation_type) is fast_cls
    assert env.observation_type.vehicles_count == 5  # the original is untouched
    back = pickle.loads(pickle.dumps(env))
    assert type(back.observation_type) is fast_cls
    a, *_ = back.step(1)
    b, *_ = env.step(1)
    assert np.array_equal(a, b)
    back.reset(seed=3)
    assert type(back.observation_type) is fast_cls
