"""The lean vec envs and learner settings give SB3's bits: stepped side by side, trained both ways."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from acoe.core import lean
from acoe.core.errors import AcoeError
from acoe.envs import vec_fast
from acoe.envs.vec_fast import LeanDummyVecEnv, LeanVecNormalize, one_row_moments
from acoe.runs.config import resolve_config
from acoe.runs.training import train

FINITE = [0.0, -0.0, 1e15, -1e-300, 3.5, -2.0, 0.25]
NOT_FINITE = [np.inf, -np.inf, np.nan]
SPECIAL = FINITE + NOT_FINITE


class Scripted(gym.Env):
    """Observations and rewards from a fixed stream (-0.0, huge and tiny entries; inf and NaN
    from the 19th observation on), episodes of 5 steps, and one info dict, mutated every step."""

    def __init__(self, dtype, offset: int):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), dtype)
        self.action_space = gym.spaces.Discrete(2)
        self.dtype, self.t, self.k, self.n = dtype, 0, offset, 0
        self.shared_info = {"seen": [], "x": np.float64(1.0)}

    def _obs(self):
        self.k, self.n = self.k + 1, self.n + 1
        values = FINITE if self.n <= 18 else SPECIAL
        return np.array([values[(self.k + i) % len(values)] * (i + 1) for i in range(3)], dtype=self.dtype)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        self.shared_info["seen"].append(self.t)  # the same dict, mutated, every step
        reward = [1.0, -2.5, 0.0, 7.25][self.k % 4]
        return self._obs(), reward, self.t == 5, False, self.shared_info


def _pair(dtype, n_envs: int, training: bool = True):
    def venv(dummy_cls, norm_cls):
        envs = dummy_cls([lambda i=i: Scripted(dtype, 7 * i) for i in range(n_envs)])
        return norm_cls(envs, training=training, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=0.9)

    return venv(DummyVecEnv, VecNormalize), venv(LeanDummyVecEnv, LeanVecNormalize)


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("training", [True, False])
def test_lean_vec_envs_step_as_sb3_bit_for_bit(dtype, n_envs, training):
    ref, lean_env = _pair(dtype, n_envs, training)
    assert _same(ref.reset(), lean_env.reset())
    for t in range(23):
        actions = np.array([t % 2] * n_envs)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ref.step(actions), lean_env.step(actions)
        assert _same(o1, o2) and _same(r1, r2) and _same(d1, d2), t
        for a, b in zip(i1, i2, strict=True):
            assert a.keys() == b.keys()
            assert a["seen"] == b["seen"] and _same(a["x"], b["x"])
            if "terminal_observation" in a:
                assert _same(a["terminal_observation"], b["terminal_observation"])
        for name in ("obs_rms", "ret_rms"):
            s1, s2 = getattr(ref, name), getattr(lean_env, name)
            assert _same(s1.mean, s2.mean) and _same(s1.var, s2.var) and s1.count == s2.count, (name, t)
        if t == 12 and training:  # finite so far: the comparisons above were of real numbers
            assert np.isfinite(lean_env.obs_rms.var).all() and lean_env.obs_rms.count > 13
    if training:  # then the stream's inf and NaN reached the statistics, the same way in both
        assert not np.isfinite(lean_env.obs_rms.var).all()


def test_one_row_moments_are_numpys():
    for dtype in (np.float64, np.float32):
        for row in ([SPECIAL[:3]], [SPECIAL[3:6]], [SPECIAL[6:9]], [SPECIAL[7:10]]):
            arr = np.array(row, dtype=dtype)
            mean, var = one_row_moments(arr)
            with np.errstate(invalid="ignore"):
                assert _same(mean, np.mean(arr, axis=0)) and _same(var, np.var(arr, axis=0))
    scalar = np.array([-0.0])  # the running return: one float per env
    mean, var = one_row_moments(scalar)
    assert type(mean) is type(np.mean(scalar, axis=0)) and _same(mean, np.mean(scalar, axis=0))


def test_lean_infos_are_copies_that_share_nothing():
    _, lean_env = _pair(np.float64, 1)
    lean_env.reset()
    first = lean_env.step(np.array([0]))[3][0]
    first["seen"].append("mutated by a consumer")
    second = lean_env.step(np.array([0]))[3][0]
    assert second["seen"] == [1, 2] and first["seen"] == [1, "mutated by a consumer"]


def test_a_saved_lean_vec_normalize_is_sb3s_own(tmp_path):
    _, lean_env = _pair(np.float64, 1)
    lean_env.reset()
    for _ in range(4):
        lean_env.step(np.array([1]))
    lean_env.save(tmp_path / "vecnormalize.pkl")
    with open(tmp_path / "vecnormalize.pkl", "rb") as fh:
        loaded = pickle.load(fh)
    assert type(loaded) is VecNormalize
    assert _same(loaded.obs_rms.var, lean_env.obs_rms.var) and loaded.ret_rms.count == lean_env.ret_rms.count
    assert b"LeanVecNormalize" not in pickle.dumps(lean_env)
    plain = VecNormalize.load(str(tmp_path / "vecnormalize.pkl"), DummyVecEnv([lambda: Scripted(np.float64, 0)]))
    assert _same(plain.obs_rms.mean, lean_env.obs_rms.mean)


def _trained(tmp_path, name: str, fast: bool, algo: str, env: str, steps: int, overrides: dict):
    vec_fast.enabled, lean.enabled = fast, fast
    try:
        cfg = resolve_config(env, algo, overrides=overrides, extra={"steps": steps, "seed": 2})
        return train(cfg, tmp_path / name, progress=False).agent.model
    finally:
        vec_fast.enabled, lean.enabled = True, True


def _chain(venv) -> list[type]:
    """The classes of a vec env and of every vec env it wraps, outermost first."""
    out = [type(venv)]
    while hasattr(venv, "venv"):
        venv = venv.venv
        out.append(type(venv))
    return out


def _state(model) -> dict[str, torch.Tensor]:
    out = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    for i, opt in enumerate(lean.adam_optimizers(model)):
        for j, st in enumerate(opt.state_dict()["state"].values()):
            out |= {f"opt{i}.{j}.{k}": v for k, v in st.items() if torch.is_tensor(v)}
    return out


@pytest.mark.parametrize(
    "algo, env, steps, overrides",
    [
        ("ppo", "Hopper-v5", 1024, {"n_steps": "256", "n_minibatches": "4", "n_epochs": "3"}),
        ("wocar-ppo", "Pendulum-v1", 512, {"n_steps": "128", "n_minibatches": "2", "n_epochs": "2"}),
        ("dqn", "CartPole-v1", 600, {"learning_starts": "200"}),
    ],
)
def test_training_the_lean_way_gives_sb3s_bits(tmp_path, algo, env, steps, overrides):
    ref = _trained(tmp_path, "ref", False, algo, env, steps, overrides)
    fast = _trained(tmp_path, "fast", True, algo, env, steps, overrides)
    assert LeanDummyVecEnv in _chain(fast.get_env()) and DummyVecEnv in _chain(ref.get_env())
    assert LeanDummyVecEnv not in _chain(ref.get_env())
    a, b = _state(ref), _state(fast)
    assert a.keys() == b.keys() and len(a) > 4
    assert all(torch.equal(a[k], b[k]) for k in a), [k for k in a if not torch.equal(a[k], b[k])]
    na, nb = ref.get_vec_normalize_env(), fast.get_vec_normalize_env()
    if na is not None:
        assert _same(na.obs_rms.var, nb.obs_rms.var) and _same(na.ret_rms.var, nb.ret_rms.var)
    if algo == "wocar-ppo":
        assert len(lean.adam_optimizers(fast)) == 2  # the policy's and the worst-case critic's
        assert all(g["foreach"] for opt in lean.adam_optimizers(fast) for g in opt.param_groups)


def test_lean_learning_restores_the_distribution_checks():
    before = torch.distributions.Distribution._validate_args
    with lean.lean_learning(object()):
        assert torch.distributions.Distribution._validate_args is False
    assert torch.distributions.Distribution._validate_args is before


def test_a_diverged_policy_stops_with_one_line():
    net = torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Linear(2, 1))
    lean.check_finite(net, "at step 5")
    with torch.no_grad():
        net[1].bias.fill_(float("nan"))
    with pytest.raises(AcoeError, match=r"diverged at step 5: parameter 1\.bias is NaN or infinite"):
        lean.check_finite(net, "at step 5")
    assert "\n" not in str(pytest.raises(AcoeError, lean.check_finite, net, "x").value)


def test_the_reference_path_builds_sb3s_classes():
    from acoe.envs.factory import make_vec_env

    vec_fast.enabled = False
    try:
        ref = make_vec_env("Hopper-v5", n_envs=1, seed=0, normalize_obs=True)
    finally:
        vec_fast.enabled = True
    fast = make_vec_env("Hopper-v5", n_envs=1, seed=0, normalize_obs=True)
    assert type(ref) is VecNormalize and type(ref.venv) is DummyVecEnv
    assert type(fast) is LeanVecNormalize and type(fast.venv) is LeanDummyVecEnv
    ref.close()
    fast.close()
