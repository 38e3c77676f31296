"""`vec_env: subproc` gives what `dummy` gives: the same env data, training and evaluation."""

import pickle

import numpy as np
import pytest
import torch

from acoe.core.errors import AcoeError
from acoe.envs.factory import _single_env_thunk, env_info, make_vec_env
from acoe.runs.config import config_from_dict, resolve_config
from acoe.runs.training import train


def _params(model):
    return torch.cat([p.detach().flatten() for p in model.policy.parameters()])


def _rollout(env_id, vec_env, n_envs=2, steps=60, **kw):
    """(observations, rewards, dones) of `steps` steps of a fixed random action sequence."""
    venv = make_vec_env(env_id, n_envs=n_envs, seed=7, vec_env=vec_env, **kw)
    try:
        space = venv.action_space
        space.seed(3)
        actions = [np.stack([space.sample() for _ in range(n_envs)]) for _ in range(steps)]
        obs, rews, dones = [venv.reset()], [], []
        for a in actions:
            o, r, d, _ = venv.step(a)
            obs.append(o)
            rews.append(r)
            dones.append(d)
        return np.stack(obs), np.stack(rews), np.stack(dones)
    finally:
        venv.close()


def test_unknown_vec_env_is_refused_before_any_work():
    # the vec_env check comes first: the (also unknown) env is never looked up
    with pytest.raises(AcoeError, match=r"^unknown vec_env 'subprocess' \(use dummy or subproc\)$"):
        make_vec_env("NoSuchEnv-v0", vec_env="subprocess")
    with pytest.raises(AcoeError, match="unknown vec_env 'threads'"):
        resolve_config("CartPole-v1", "ppo", overrides={"vec_env": "threads"})


def test_vec_env_config_key():
    cfg = resolve_config("CartPole-v1", "ppo", overrides={"vec_env": "subproc"})
    assert cfg.vec_env == "subproc"
    assert resolve_config("CartPole-v1", "ppo").vec_env == "dummy"
    saved = cfg.to_dict()
    assert config_from_dict(saved, "config.yaml").vec_env == "subproc"
    del saved["vec_env"]  # a run saved before the key existed ran its envs in process
    assert config_from_dict(saved, "config.yaml").vec_env == "dummy"


def test_env_thunks_pickle_and_build():
    thunk = _single_env_thunk(env_info("CartPole-v1"), True, {"max_episode_steps": 7}, None, seeds=[5, 6])
    env = pickle.loads(pickle.dumps(thunk))()
    try:
        first, _ = env.reset()
        again, _ = env.reset()
        np.testing.assert_array_equal(env.reset(seed=5)[0], first)  # the listed seeds, in order
        assert not np.array_equal(first, again)
        assert env.spec.max_episode_steps == 7
    finally:
        env.close()


@pytest.mark.parametrize(
    "env_id, kw",
    [
        ("Hopper-v5", {"normalize_obs": True, "normalize_reward": True}),  # float64 obs and rewards
        ("Pendulum-v1", {"normalize_obs": True, "normalize_reward": True}),
        ("CartPole-v1", {}),
    ],
)
def test_subproc_steps_like_dummy(env_id, kw):
    obs_d, rew_d, done_d = _rollout(env_id, "dummy", **kw)
    obs_s, rew_s, done_s = _rollout(env_id, "subproc", **kw)
    assert (obs_s.dtype, rew_s.dtype) == (obs_d.dtype, rew_d.dtype) == (obs_d.dtype, np.float32)
    np.testing.assert_array_equal(obs_s, obs_d)
    np.testing.assert_array_equal(rew_s, rew_d)
    np.testing.assert_array_equal(done_s, done_d)
    if env_id == "Hopper-v5":
        assert done_d.any()  # random actions topple Hopper: auto-resets were compared too


def test_subproc_highway_and_one_env():
    # highway-env draws other vehicles' behaviour partly from the process's global numpy RNG, which
    # a seeded reset does not fix: the seeded first observation must agree, later steps keep shape
    obs_d, rew_d, _ = _rollout("highway-fast-v0", "dummy", n_envs=1, steps=8)
    obs_s, rew_s, _ = _rollout("highway-fast-v0", "subproc", n_envs=1, steps=8)  # registers in its process
    np.testing.assert_array_equal(obs_s[0], obs_d[0])
    assert obs_s.shape == obs_d.shape and obs_s.dtype == obs_d.dtype and rew_s.shape == rew_d.shape
    assert np.isfinite(obs_s).all() and np.isfinite(rew_s).all()


def test_subproc_bad_env_kwargs_is_the_same_one_line_error():
    messages = []
    for vec_env in ("dummy", "subproc"):
        with pytest.raises(AcoeError) as info:
            make_vec_env("CartPole-v1", n_envs=2, vec_env=vec_env, env_kwargs={"bogus": 1})
        messages.append(str(info.value))
    assert messages[0] == messages[1]
    assert "env_kwargs {'bogus': 1} are not accepted by CartPole-v1" in messages[0]
    assert "\n" not in messages[0]


@pytest.mark.parametrize(
    "env_id, steps, overrides",
    [
        ("CartPole-v1", 256, {"n_envs": "2", "n_steps": "64", "n_epochs": "2"}),
        # normalized float rewards: identical only if subprocess rewards are float32 like DummyVecEnv's
        (
            "Pendulum-v1",
            256,
            {"n_envs": "2", "n_steps": "64", "n_minibatches": "4", "n_epochs": "2", "normalize_reward": "true"},
        ),
    ],
)
def test_training_subproc_equals_dummy(tmp_path, env_id, steps, overrides):
    agents = {}
    for vec_env in ("dummy", "subproc"):
        cfg = resolve_config(
            env_id,
            "ppo",
            overrides={**overrides, "vec_env": vec_env},
            extra={"steps": steps, "seed": 1, "device": "cpu"},
        )
        agents[vec_env] = train(cfg, tmp_path / vec_env, progress=False).agent
    d, s = agents["dummy"], agents["subproc"]
    assert d.steps == s.steps == steps
    assert torch.equal(_params(d.model), _params(s.model))
    if d.config.normalize_obs:
        np.testing.assert_array_equal(d.obs_rms.mean, s.obs_rms.mean)
        np.testing.assert_array_equal(d.obs_rms.var, s.obs_rms.var)
    # and the policy did change: equal parameters are not just the untouched initialization
    init = resolve_config(env_id, "ppo", overrides=overrides, extra={"steps": 1, "seed": 1, "device": "cpu"})
    from acoe.algorithms import get_algo

    venv = make_vec_env(env_id, n_envs=2, seed=1, normalize_obs=init.normalize_obs)
    try:
        fresh = get_algo("ppo").build(init, venv, "cpu", None)
        assert not torch.equal(_params(fresh), _params(d.model))
    finally:
        venv.close()


def test_evaluate_subproc_equals_dummy(tmp_path):
    # unnormalized float64 rewards: no VecNormalize casts them, the returns are sums of env rewards
    cfg = resolve_config(
        "Pendulum-v1",
        "ppo",
        overrides={"n_envs": "2", "n_steps": "64", "n_minibatches": "2", "n_epochs": "1", "normalize_obs": "false"},
        extra={"steps": 128, "seed": 0, "device": "cpu"},
    )
    agent = train(cfg, tmp_path / "run", progress=False).agent
    dummy = agent.evaluate(episodes=5, seed=3, n_envs=3)
    sub = agent.evaluate(episodes=5, seed=3, n_envs=3, vec_env="subproc")
    one = agent.evaluate(episodes=5, seed=3, n_envs=1, vec_env="subproc")
    np.testing.assert_array_equal(sub.returns, dummy.returns)
    np.testing.assert_array_equal(sub.lengths, dummy.lengths)
    assert len(set(dummy.returns.tolist())) == 5  # five different episodes, not one repeated
    np.testing.assert_allclose(one.returns, dummy.returns, rtol=1e-5)  # same episodes whatever n_envs
    with pytest.raises(AcoeError, match="unknown vec_env 'x'"):
        agent.evaluate(episodes=1, vec_env="x")


def test_attacks_that_read_the_envs_get_them_in_process():
    from acoe.attacks.base import make_attack
    from acoe.policy.threat import ThreatModel
    from acoe.runs.agent import _reads_envs

    threat = ThreatModel(0.1)
    assert _reads_envs(make_attack("critical", threat))
    assert not _reads_envs(make_attack("pgd", threat))
    assert not _reads_envs(make_attack("random", threat))


def test_how_a_run_is_stepped_stays_out_of_its_grid_cell_key(tmp_path):
    from acoe.experiments.cells import build_cells
    from acoe.experiments.spec import parse_spec

    def keys(extra):
        spec = parse_spec(
            {
                "name": "g",
                "envs": ["CartPole-v1"],
                "methods": [{"algo": "ppo", "set": extra}],
                "steps": 256,
                "evaluation": {"episodes": 1, "attacks": ["none"]},
            }
        )
        return [(c["key"], c.get("path")) for c in build_cells(spec, tmp_path)]

    plain = keys({})
    assert keys({"vec_env": "subproc"}) == plain == keys({"device": "cpu"})
    assert keys({"learning_rate": 1e-3}) != plain


def test_evaluate_cli_takes_vec_env(cli, tmp_path):
    code, _, err = cli(
        "train",
        "--env",
        "CartPole-v1",
        "--steps",
        "256",
        "--out",
        "r",
        "--no-progress",
        "--set",
        "n_steps=128",
        "--set",
        "n_minibatches=2",
        "--set",
        "n_epochs=1",
    )
    assert code == 0, err
    code, out, err = cli("evaluate", "r", "--episodes", "2", "--n-envs", "2", "--vec-env", "subproc")
    assert code == 0, err
    code, _, err = cli("evaluate", "r", "--vec-env", "threads")
    assert code != 0 and "unknown vec_env" in err
