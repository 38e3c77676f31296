"""An intersection env in the process no longer changes the other highway envs' traffic."""

import numpy as np

from acoe.envs.factory import make_vec_env


def _play(env_id: str, steps: int, venv=None) -> list[bytes]:
    """Observations of `steps` steps of `env_id` (seed 0, a fixed action sequence)."""
    venv = venv or make_vec_env(env_id, n_envs=1, seed=0, training=False)
    out = [venv.reset().tobytes()]
    for t in range(steps):
        obs, *_ = venv.step(np.array([t % 3]))
        out.append(obs.tobytes())
    venv.close()
    return out


def test_an_intersection_env_does_not_leak_into_highway_fast():
    from highway_env.vehicle.behavior import IDMVehicle

    from acoe.envs.highway_isolation import _DEFAULTS

    defaults = _DEFAULTS[IDMVehicle]
    assert defaults == {"DISTANCE_WANTED": 5.0 + IDMVehicle.LENGTH, "COMFORT_ACC_MAX": 3.0, "COMFORT_ACC_MIN": -5.0}
    alone = _play("highway-fast-v0", 12)
    crossing = make_vec_env("intersection-v0", n_envs=1, seed=0, training=False)
    crossing.reset()  # highway-env writes its parameters on the shared vehicle class
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN) == (7, 6, -3)
    assert _play("highway-fast-v0", 12) == alone  # its own parameters again at every reset and step
    assert {a: getattr(IDMVehicle, a) for a in defaults} == defaults
    crossing.step(np.array([1]))  # and the intersection env gets its own back
    assert (IDMVehicle.DISTANCE_WANTED, IDMVehicle.COMFORT_ACC_MAX, IDMVehicle.COMFORT_ACC_MIN) == (7, 6, -3)
    crossing.close()


def test_an_intersection_env_plays_the_same_beside_another_env():
    """Stepped in turn with a highway-fast env in one process, intersection-v0 plays what it
    plays alone."""
    alone = _play("intersection-v0", 8)
    crossing = make_vec_env("intersection-v0", n_envs=1, seed=0, training=False)
    other = make_vec_env("highway-fast-v0", n_envs=1, seed=0, training=False)
    other.reset()
    out = [crossing.reset().tobytes()]
    for t in range(8):
        other.step(np.array([1]))
        obs, *_ = crossing.step(np.array([t % 3]))
        out.append(obs.tobytes())
    other.close()
    crossing.close()
    assert out == alone
