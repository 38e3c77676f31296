import warnings

import gymnasium as gym
import numpy as np
import pytest

from acoe.envs.factory import env_info, eps_presets, make_vec_env, policy_input_bounds


def test_aliases_and_families():
    assert env_info("Hopper").id == "Hopper-v5"
    assert env_info("Pong").id == "ALE/Pong-v5"
    assert env_info("CartPole-v1").family == "classic"
    assert env_info("Walker2d-v5").family == "mujoco"
    assert env_info("ALE/Freeway-v5").family == "atari"
    assert env_info("merge-v0").family == "highway"


def test_classic_shapes_and_bounds():
    venv = make_vec_env("CartPole-v1", n_envs=2, seed=0, training=False)
    assert venv.reset().shape == (2, 4)
    assert policy_input_bounds("CartPole-v1", normalize_obs=False) == (None, None)  # infinite velocities
    low, high = policy_input_bounds("Pendulum-v1", normalize_obs=False)
    np.testing.assert_array_equal(high, [1.0, 1.0, 8.0])
    np.testing.assert_array_equal(low, -high)


@pytest.mark.parametrize(
    "env_id, dim",
    [
        ("Hopper-v5", 11),
        ("Walker2d-v5", 17),
        ("HalfCheetah-v5", 17),
        ("Ant-v5", 105),
        ("InvertedPendulum-v5", 4),
        ("InvertedDoublePendulum-v5", 9),
    ],
)
def test_mujoco_normalized_inputs_stay_in_bounds(env_id, dim):
    venv = make_vec_env(env_id, n_envs=1, seed=0, training=True, normalize_obs=True, clip_obs=0.5)
    obs = venv.reset()
    assert obs.shape == (1, dim)
    for _ in range(5):
        obs, *_ = venv.step(np.array([venv.action_space.sample()]))
        assert np.all(np.abs(obs) <= 0.5)
    assert policy_input_bounds(env_id, normalize_obs=True, clip_obs=0.5) == (-0.5, 0.5)


def test_mujoco_eval_env_freezes_statistics():
    venv = make_vec_env("Hopper-v5", seed=0, training=False, normalize_obs=True)
    before = venv.obs_rms.mean.copy()
    venv.reset()
    venv.step(np.array([venv.action_space.sample()]))
    np.testing.assert_array_equal(venv.obs_rms.mean, before)


@pytest.mark.parametrize("env_id", ["ALE/Pong-v5", "ALE/Freeway-v5", "ALE/BankHeist-v5", "ALE/RoadRunner-v5"])
def test_atari_preprocessing(env_id):
    venv = make_vec_env(env_id, n_envs=1, seed=0, training=True)
    obs = venv.reset()
    assert obs.shape == (1, 4, 84, 84) and obs.dtype == np.uint8
    for _ in range(3):
        obs, rew, *_ = venv.step(np.array([venv.action_space.sample()]))
        assert set(np.unique(rew)) <= {-1.0, 0.0, 1.0}  # clipped in training
    assert policy_input_bounds(env_id, normalize_obs=False) == (0.0, 1.0)
    venv.close()


def test_atari_eval_env_keeps_lives_and_raw_rewards():
    train_env = make_vec_env("ALE/BankHeist-v5", training=True)
    eval_env = make_vec_env("ALE/BankHeist-v5", training=False)
    names = lambda venv: {type(w).__name__ for w in _wrappers(venv.venv.venv.envs[0])}
    assert {"EpisodicLifeEnv", "ClipRewardEnv"} <= names(train_env)
    assert not {"EpisodicLifeEnv", "ClipRewardEnv"} & names(eval_env)


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


@pytest.mark.parametrize(
    "env_id, shape, n_actions",
    [
        ("highway-fast-v0", (5, 5), 5),
        ("merge-v0", (5, 5), 5),
        ("roundabout-v0", (5, 5), 5),
        ("intersection-v0", (15, 7), 3),
    ],
)
def test_highway_spaces_without_deprecation_noise(env_id, shape, n_actions):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        venv = make_vec_env(env_id, n_envs=1, seed=0, training=False, normalize_obs=True)
        obs = venv.reset()
        venv.step(np.array([0]))
    assert obs.shape == (1, *shape)
    assert venv.action_space == gym.spaces.Discrete(n_actions)
    assert not [w for w in caught if "out of date" in str(w.message)]
    venv.close()


def test_eps_presets():
    assert eps_presets("Pong")["paper"] == {"pgd": 0.1, "mad": 0.15, "train": 0.1}
    assert eps_presets("Hopper-v5")["peers"]["mad"] == 0.075
    assert eps_presets("Walker2d-v5")["peers"]["pgd"] == 0.05
    assert "peers" not in eps_presets("CartPole-v1")


class _Doubled(gym.ObservationWrapper):
    """Test wrapper: twice the observation."""

    def observation(self, obs):
        return 2 * obs


def test_a_registered_family_claims_its_ids_and_wraps_their_envs(monkeypatch):
    from acoe.core.errors import AcoeError
    from acoe.envs import factory

    monkeypatch.setattr(factory, "REGISTERED_FAMILIES", {})  # restored after the test
    monkeypatch.setattr(factory, "ALIASES", dict(factory.ALIASES))
    plain = make_vec_env("Pendulum-v1", n_envs=2, seed=0).reset()
    factory.register_family("doubled", lambda spec: spec.id == "Pendulum-v1", _Doubled, aliases={"Pend": "Pendulum-v1"})
    assert env_info("Pend") == factory.EnvInfo("Pendulum-v1", "doubled")
    assert env_info("CartPole-v1").family == "classic"  # ids it does not claim
    np.testing.assert_array_equal(make_vec_env("Pend", n_envs=2, seed=0).reset(), 2 * plain)
    factory.register_family("doubled", lambda spec: spec.id == "Pendulum-v1", _Doubled)  # a module imported again
    with pytest.raises(AcoeError, match="registered already, with another wrapper"):
        factory.register_family("doubled", lambda spec: False, gym.ObservationWrapper)
    with pytest.raises(AcoeError, match="'atari' is built in"):
        factory.register_family("atari", lambda spec: False)
