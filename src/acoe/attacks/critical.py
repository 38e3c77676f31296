"""Critical-Point attack (Sun et al. 2020): look ahead, attack where it costs the most.

At each step (every `stride` steps) and for each env not already under attack, the attack
clones the simulator, plays `depth` steps twice — once with the victim acting on clean inputs,
once with the inner myopic attack (`inner`) applied to the first `window` of them — restores
the simulator, and takes the difference of the two returns as the predicted damage. Where the
damage exceeds `threshold` (reward units) it attacks the next `window` real steps, within a
per-episode `budget` of attacked steps. The search depth is the strength knob; depth 0 is no
attack. The inner attack shares the threat model (ε, its units and per-dimension radius).

Simulator clones: MuJoCo (qpos, qvel, act, time) and any env whose state deep-copies (classic
control, highway-env). Atari (frame-stack and emulator state) has none here and is refused.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..core.errors import AcoeError
from .base import Attack, is_myopic, make_attack, register


@dataclass
class CriticalParams:
    depth: int = 5  # lookahead steps (strength knob)
    window: int = 3  # consecutive steps attacked once triggered
    threshold: float = 0.0  # minimum predicted return loss to attack
    budget: int = 1_000_000  # attacked steps per episode, at most
    stride: int = 1  # consider triggering every `stride` steps
    inner: str = "pgd"  # the myopic attack used on attacked steps

    def validate(self) -> None:
        for key in ("depth", "budget"):
            if getattr(self, key) < 0:
                raise AcoeError(f"{key} must be non-negative, got {getattr(self, key)}")
        for key in ("window", "stride"):
            if getattr(self, key) < 1:
                raise AcoeError(f"{key} must be at least 1, got {getattr(self, key)}")
        if not is_myopic(self.inner):
            raise AcoeError(f"inner attack must be myopic, got '{self.inner}'")


class Snapshot:
    """Save and restore one env's simulator state (MuJoCo or deep-copyable)."""

    def __init__(self, env):
        self.env = env.unwrapped
        self.mujoco = hasattr(self.env, "data") and hasattr(self.env, "set_state")
        if not self.mujoco and hasattr(self.env, "ale"):
            raise AcoeError("attack 'critical' needs a simulator clone; Atari envs have none here")

    def save(self):
        e = self.env
        if self.mujoco:
            return e.data.qpos.copy(), e.data.qvel.copy(), e.data.act.copy(), float(e.data.time)
        return copy.deepcopy({k: v for k, v in e.__dict__.items() if k not in ("spec",)})

    def restore(self, snap) -> None:
        e = self.env
        if self.mujoco:
            qpos, qvel, act, t = snap
            e.set_state(qpos, qvel)
            e.data.act[:] = act
            e.data.time = t
        else:
            e.__dict__.update(copy.deepcopy(snap))


@register
class Critical(Attack):
    name = "critical"
    label = "Critical"
    kind = "critical-state"
    myopic = False
    Params = CriticalParams
    summary = "Critical-Point: simulate ahead, attack the steps whose perturbation lowers future return most"

    def __init__(self, threat, seed: int = 0, **params):
        super().__init__(threat, seed=seed, **params)
        self.inner = make_attack(self.params.inner, threat, seed=seed)
        self.snapshots: list[Snapshot] | None = None
        self.normalize: Callable[[Any], Any] | None = None

    def check(self, victim) -> None:
        super().check(victim)
        self.inner.check(victim)

    def bind(self, venv) -> None:
        """Get access to the evaluation envs (and their frozen normalization)."""
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        base = venv
        while not isinstance(base, DummyVecEnv):
            if not hasattr(base, "venv"):
                raise AcoeError("attack 'critical' needs DummyVecEnv evaluation envs")
            base = base.venv
        self.snapshots = [Snapshot(env) for env in base.envs]
        self.normalize = venv.normalize_obs if isinstance(venv, VecNormalize) else (lambda o: o)
        n = len(self.snapshots)
        self.window_left = np.zeros(n, dtype=np.int64)
        self.used = np.zeros(n, dtype=np.int64)
        self.t = np.zeros(n, dtype=np.int64)

    def _rollout(self, victim, x: torch.Tensor, rows: np.ndarray, attacked: bool) -> np.ndarray:
        """Return of `depth` simulated steps from the current states of env `rows`."""
        assert self.snapshots is not None and self.normalize is not None  # set by bind
        total = np.zeros(len(rows))
        alive = np.ones(len(rows), dtype=bool)
        for k in range(self.params.depth):
            x_in = self.inner(victim, x) if attacked and k < self.params.window else x
            actions = victim.env_actions(victim.act(x_in))
            obs = []
            for j, i in enumerate(rows):
                env = self.snapshots[i].env
                if alive[j]:
                    o, r, term, trunc, _ = env.step(actions[j])
                    total[j] += r
                    alive[j] = not (term or trunc)
                    obs.append(o)
                else:
                    obs.append(np.zeros_like(obs[-1]) if obs else np.zeros(x.shape[1:], np.float32))
            x = victim.to_input(self.normalize(np.stack(obs).astype(np.float32)))
            if not alive.any():
                break
        return total

    def damage(self, victim, x: torch.Tensor, rows: np.ndarray) -> np.ndarray:
        """Predicted return loss of attacking now, per env in `rows` (simulators restored)."""
        assert self.snapshots is not None  # set by bind
        snaps = [self.snapshots[i].save() for i in rows]
        clean = self._rollout(victim, x, rows, attacked=False)
        for i, s in zip(rows, snaps):
            self.snapshots[i].restore(s)
        attacked = self._rollout(victim, x, rows, attacked=True)
        for i, s in zip(rows, snaps):
            self.snapshots[i].restore(s)
        return clean - attacked

    def run(self, victim, x):
        if self.snapshots is None:
            raise AcoeError("attack 'critical' must be bound to its evaluation envs (use agent.evaluate)")
        p = self.params
        if p.depth == 0:
            return x
        n = len(x)
        idle = (self.window_left[:n] == 0) & (self.t[:n] % p.stride == 0) & (self.used[:n] < p.budget)
        rows = np.flatnonzero(idle)
        if len(rows):
            trigger = self.damage(victim, x[rows], rows) > p.threshold
            self.window_left[rows[trigger]] = p.window
        self.t[:n] += 1
        active = (self.window_left[:n] > 0) & (self.used[:n] < p.budget)
        self.window_left[:n] = np.maximum(self.window_left[:n] - 1, 0)
        if not active.any():
            return x
        self.used[:n] += active
        idx = torch.as_tensor(np.flatnonzero(active), device=x.device)
        out = x.clone()
        out[idx] = self.inner(victim, x[idx])
        return out

    def end_episode(self, env_index: int):
        attacked = int(self.used[env_index]) if self.snapshots is not None else 0
        if self.snapshots is not None:
            self.used[env_index] = self.window_left[env_index] = self.t[env_index] = 0
        return {"attacked_steps": attacked}
