"""What PPO's rollout buffer does not keep, recorded for the parts that need it.

`StepRecorder` wraps the training VecEnv and keeps each rollout's raw step rewards ``[T][E]``,
episode ends, truncations and the (normalized) terminal observations of truncated episodes;
`next_observations` gives the observation after each rollout step ``[T, E, *obs]`` from them, and
`rollout_tensors` the rollout's transitions as flat tensors for the critics that learn on them.
One recorder serves every part of a method (a part reuses the one already wrapped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnvWrapper

from .cacoe.blocks import training_victim


class StepRecorder(VecEnvWrapper):
    """Records what PPO's rollout buffer does not keep: raw step rewards, episode ends,
    truncations and the (normalized) terminal observations of truncated episodes."""

    def __init__(self, venv):
        super().__init__(venv)
        self.clear()

    def clear(self) -> None:
        self.rewards: list[np.ndarray] = []
        self.dones: list[np.ndarray] = []
        self.truncated: list[np.ndarray] = []
        self.terminal: dict[tuple[int, int], np.ndarray] = {}

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        t = len(self.rewards)
        trunc = np.array([bool(d and info.get("TimeLimit.truncated", False)) for d, info in zip(dones, infos)])
        for i in np.flatnonzero(trunc):
            self.terminal[(t, int(i))] = infos[i]["terminal_observation"]
        self.rewards.append(np.asarray(rewards, dtype=np.float64).copy())
        self.dones.append(np.asarray(dones, dtype=bool).copy())
        self.truncated.append(trunc)
        return obs, rewards, dones, infos


def next_observations(algo, recorder: StepRecorder) -> np.ndarray:
    """The observation after each rollout step ``[T, E, *obs]``: the next one in the buffer, the
    truncated episode's own last one (from `recorder`), or (at the rollout's end) PPO's `_last_obs`."""
    obs = algo.rollout_buffer.observations
    nxt = np.concatenate([obs[1:], np.asarray(algo._last_obs, dtype=obs.dtype)[None]], 0)
    for (t, i), o in recorder.terminal.items():
        nxt[t, i] = o
    return nxt


@dataclass
class RolloutTensors:
    """A rollout's N = T·E transitions (t-major rows) as float32 policy inputs and tensors on the
    learner's device: `x`, `x_next` ``[N, *obs]``, `acts` ``[N, A]`` float or ``[N]`` long (discrete),
    `rewards` ``[N]`` (the recorded step rewards) and `not_terminal` ``[N]`` (0 where an episode
    terminated, 1 at truncations and where it goes on)."""

    x: torch.Tensor
    x_next: torch.Tensor
    acts: torch.Tensor
    rewards: torch.Tensor
    not_terminal: torch.Tensor
    T: int
    E: int

    @property
    def n(self) -> int:
        return self.T * self.E


def rollout_tensors(algo, recorder: StepRecorder) -> RolloutTensors:
    """The rollout of `algo`'s buffer with `recorder`'s rewards and episode ends (`RolloutTensors`)."""
    from gymnasium import spaces

    buf = algo.rollout_buffer
    T, E = buf.buffer_size, buf.n_envs
    shape = algo.observation_space.shape
    victim = training_victim(algo)
    x = victim.to_input(buf.observations.reshape(T * E, *shape)).float()
    x_next = victim.to_input(next_observations(algo, recorder).reshape(T * E, *shape)).float()
    acts = torch.as_tensor(buf.actions.reshape(T * E, -1), device=algo.device).float()
    if isinstance(algo.action_space, spaces.Discrete):
        acts = acts.view(-1).long()
    rewards = torch.as_tensor(np.stack(recorder.rewards), dtype=torch.float32, device=algo.device).view(T * E)
    done = np.stack(recorder.dones) & ~np.stack(recorder.truncated)
    not_terminal = torch.as_tensor(~done, dtype=torch.float32, device=algo.device).view(T * E)
    return RolloutTensors(x, x_next, acts, rewards, not_terminal, T, E)
