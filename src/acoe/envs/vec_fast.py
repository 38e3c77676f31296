"""SB3's ``DummyVecEnv`` and ``VecNormalize`` without their per-step copies: the same bits.

A PPO rollout on Hopper-v5 spends about a seventh of its time outside the env and the policy, in
three things SB3 does every env step:

* ``DummyVecEnv`` deep-copies its observation buffer and every info dict (a Hopper info holds
  six numpy floats, each copied through ``copy._reconstruct``);
* ``VecNormalize`` deep-copies the observation before normalizing it (which makes a new array
  anyway), and
* updates its running statistics with ``np.mean`` and ``np.var`` over a batch of one row (one
  env), two reductions with their checks for one row whose mean is itself and whose variance
  is ``(x - x)²``.

The classes here do the same arithmetic in the same order without those copies and
reductions. What they return, the statistics they keep and the pickles they write are SB3's to
the bit (``tests/test_vec_fast.py`` steps both side by side, with -0.0, inf and NaN in the
stream): a ``vecnormalize.pkl`` they save unpickles as SB3's own ``VecNormalize``.

``enabled`` (module attribute) switches the factory back to SB3's classes; the tests use it to
keep SB3's path as the reference.
"""

from __future__ import annotations

import copyreg
from copy import deepcopy
from typing import Any

import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from stable_baselines3.common.vec_env.util import dict_to_obs

#: the factory builds these classes when True, SB3's when False (the reference path)
enabled = True

# values a deep copy returns equal and unshared: copying them through `deepcopy` buys nothing
_IMMUTABLE = (bool, int, float, complex, str, bytes, type(None), np.bool_, np.number)


def copy_info(info: dict[str, Any], memo: dict[int, Any]) -> dict[str, Any]:
    """What ``deepcopy(info)`` gives (with the shared `memo` of the list it is in): a new dict,
    immutable values kept, every other value deep-copied."""
    return {k: v if isinstance(v, _IMMUTABLE) else deepcopy(v, memo) for k, v in info.items()}


class LeanDummyVecEnv(DummyVecEnv):
    """``DummyVecEnv`` whose ``step_wait`` and ``reset`` copy the observation buffer with
    ``ndarray.copy`` and the infos with `copy_info` instead of ``deepcopy``: equal results, new
    objects, nothing shared with the next step."""

    def step_wait(self):
        for env_idx in range(self.num_envs):
            obs, self.buf_rews[env_idx], terminated, truncated, self.buf_infos[env_idx] = self.envs[env_idx].step(  # type: ignore[assignment]
                self.actions[env_idx]
            )
            self.buf_dones[env_idx] = terminated or truncated
            self.buf_infos[env_idx]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[env_idx]:
                self.buf_infos[env_idx]["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
        memo: dict[int, Any] = {}
        infos = [copy_info(i, memo) for i in self.buf_infos]
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), infos

    def _obs_from_buf(self):
        buf = self.buf_obs
        return dict_to_obs(self.observation_space, type(buf)((k, v.copy()) for k, v in buf.items()))


def one_row_moments(arr: np.ndarray) -> tuple[Any, Any]:
    """``(np.mean(arr, axis=0), np.var(arr, axis=0))`` of a one-row float `arr` ``[1, ...]``,
    in their dtype and type, as numpy forms them: a sum from 0 (so -0.0 becomes 0.0) over a
    count of 1, for the row and for its squared deviation ``(x - mean)²`` (0, or NaN where x
    is not finite)."""
    mean = (arr[0] + 0.0) / 1.0
    d = arr[0] - mean
    return mean, (d * d + 0.0) / 1.0


def update_stats(rms: RunningMeanStd, arr: np.ndarray) -> None:
    """``rms.update(arr)``, with `one_row_moments` for a float batch of one row."""
    if arr.shape[:1] == (1,) and arr.dtype in (np.float64, np.float32):
        mean, var = one_row_moments(arr)
        rms.update_from_moments(mean, var, 1)
    else:
        rms.update(arr)


class LeanVecNormalize(VecNormalize):
    """``VecNormalize`` whose ``step_wait`` updates its statistics with `update_stats` and
    normalizes array observations without copying them first. It pickles as SB3's
    ``VecNormalize`` (see `__reduce_ex__`), so a saved file loads without acoe."""

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        assert isinstance(obs, np.ndarray | dict)
        self.old_obs = obs
        self.old_reward = rewards
        if self.training and self.norm_obs:
            if isinstance(obs, dict) and isinstance(self.obs_rms, dict):
                for key in self.obs_rms.keys():
                    update_stats(self.obs_rms[key], obs[key])
            else:
                assert isinstance(self.obs_rms, RunningMeanStd)
                update_stats(self.obs_rms, obs)  # type: ignore[arg-type]
        obs = self.normalize_obs(obs)
        if self.training:
            self.returns = self.returns * self.gamma + rewards
            update_stats(self.ret_rms, self.returns)
        rewards = self.normalize_reward(rewards)
        for idx, done in enumerate(dones):
            if done and "terminal_observation" in infos[idx]:
                infos[idx]["terminal_observation"] = self.normalize_obs(infos[idx]["terminal_observation"])
        self.returns[dones] = 0
        return obs, rewards, dones, infos

    def normalize_obs(self, obs):
        if self.norm_obs and isinstance(obs, np.ndarray) and isinstance(self.obs_rms, RunningMeanStd):
            return self._normalize_obs(obs, self.obs_rms).astype(np.float32)  # a new array: `obs` is untouched
        return super().normalize_obs(obs)

    def __reduce_ex__(self, protocol):
        # rebuilt as SB3's class from SB3's own state (what `VecNormalize.__getstate__` keeps)
        return copyreg._reconstructor, (VecNormalize, object, None), self.__getstate__()


def vec_classes() -> tuple[type[DummyVecEnv], type[VecNormalize]]:
    """(DummyVecEnv class, VecNormalize class) to build: the lean ones, or SB3's where `enabled`
    is off."""
    return (LeanDummyVecEnv, LeanVecNormalize) if enabled else (DummyVecEnv, VecNormalize)
