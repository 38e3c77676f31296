"""Evaluation: run a policy (clean or attacked) for a number of episodes, record each one.

Episodes are numbered env-major (env 0 plays episodes 0..t0−1, env 1 the next t1, ...), and
episode k is reset with `envs.episode_seed(seed, k)`, so episode k starts from the same state
whatever the number of parallel envs or the attack: attacked and clean runs, and the members
of the `worst` ensemble, are compared episode by episode.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from .factory import episode_seed


@dataclass
class Episode:
    """One finished episode: undiscounted return (env reward units), length in steps."""

    ret: float
    length: int
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class EvalResult:
    """The episodes of one evaluation, in episode-index order."""

    episodes: list[Episode]

    @property
    def returns(self) -> np.ndarray:
        return np.array([e.ret for e in self.episodes], dtype=np.float64)

    @property
    def lengths(self) -> np.ndarray:
        return np.array([e.length for e in self.episodes], dtype=np.int64)

    @property
    def mean(self) -> float:
        return float(self.returns.mean())

    @property
    def std(self) -> float:
        """Population standard deviation over episodes (ddof 0)."""
        return float(self.returns.std())


def split_episodes(episodes: int, n_envs: int) -> list[int]:
    """How many episodes each env plays: env i gets (episodes + i) // n_envs."""
    return [(episodes + i) // n_envs for i in range(n_envs)]


def episode_seeds(seed: int, episodes: int, n_envs: int) -> list[list[int]]:
    """Per env, the reset seeds of its episodes (env-major numbering)."""
    out, start = [], 0
    for count in split_episodes(episodes, n_envs):
        out.append([episode_seed(seed, k) for k in range(start, start + count)])
        start += count
    return out


_EPISODE_HOOKS: list[Callable[[int], None]] = []


@contextmanager
def counting_episodes(hook: Callable[[int], None]) -> Iterator[None]:
    """Within the block, every `evaluate` in this process calls ``hook(n)`` after each env step,
    n being the episodes it finished (and kept) in that step, often 0."""
    _EPISODE_HOOKS.append(hook)
    try:
        yield
    finally:
        _EPISODE_HOOKS.remove(hook)


def count_episodes(n: int) -> None:
    """Tell the `counting_episodes` hooks of `n` episodes taken from storage instead of played."""
    for hook in list(_EPISODE_HOOKS):
        hook(n)


def evaluate(
    policy: Callable[[np.ndarray], np.ndarray],
    venv,
    episodes: int,
    progress: bool | Callable[[int], None] = False,
    observe: Callable[[np.ndarray, np.ndarray], None] | None = None,
) -> EvalResult:
    """Run `policy` (batch of observations → batch of actions) until `episodes` episodes end.

    A policy with an ``end_episode(i) -> dict`` method is told when env i's episode ends; the
    dict becomes that episode's extras. Returns come from the env's own rewards: evaluation
    envs neither clip nor normalize them. `progress`: True for a tqdm bar of this evaluation, or
    a callable told after each env step how many episodes it finished (see `counting_episodes`).
    `observe(obs, active)`, where given, is called before each env step with the observations
    the policy is about to read ``[n_envs, *obs]`` and a bool mask ``[n_envs]`` of the envs whose
    current episode is one of the `episodes` kept (an env past its share plays on unrecorded).
    """
    if episodes < 1:
        raise ValueError("episodes must be positive")
    n = venv.num_envs
    targets = np.array(split_episodes(episodes, n))
    counts = np.zeros(n, dtype=np.int64)
    ret = np.zeros(n, dtype=np.float64)
    length = np.zeros(n, dtype=np.int64)
    done_by_env: list[list[Episode]] = [[] for _ in range(n)]
    end_episode = getattr(policy, "end_episode", None)
    bar = None
    hooks = list(_EPISODE_HOOKS) + ([progress] if callable(progress) else [])
    if progress and not callable(progress):
        from tqdm import tqdm

        bar = tqdm(total=episodes, unit="ep", desc="evaluate", leave=False)
    obs = venv.reset()
    while np.any(counts < targets):
        if observe is not None:
            observe(obs, counts < targets)
        obs, rewards, dones, _ = venv.step(policy(obs))
        ret += rewards
        length += 1
        kept = 0
        for i in np.flatnonzero(dones):
            extras = end_episode(int(i)) if end_episode is not None else {}
            if counts[i] < targets[i]:
                done_by_env[i].append(Episode(float(ret[i]), int(length[i]), extras))
                kept += 1
                if bar is not None:
                    bar.update(1)
            counts[i] += 1
        ret[dones] = 0.0
        length[dones] = 0
        for hook in hooks:
            hook(kept)
    if bar is not None:
        bar.close()
    return EvalResult([e for env_eps in done_by_env for e in env_eps])


class AttackedPolicy:
    """The victim acting on attacked inputs; keeps per-episode attack statistics.

    Extras per episode: ``action_changed`` (fraction of steps whose deterministic action
    differs from the clean one; for continuous actions, by more than 1e-6 in any coordinate),
    ``action_shift`` (mean L2 distance between attacked and clean actions) and
    ``perturbation_linf`` (mean ‖x̃ − x‖∞, policy-input units).
    """

    def __init__(self, victim, attack):
        self.victim = victim
        self.attack = attack
        self._acc: np.ndarray | None = None  # per env: Σ changed, Σ shift, Σ ‖δ‖∞, steps

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        v = self.victim
        x = v.to_input(obs)
        if v.recurrent:
            v.begin(len(x))
        x_adv = self.attack(v, x)
        a_clean, a_adv = v.act(x), v.act(x_adv)
        if v.recurrent:  # an LSTM victim reads, and remembers, the attacked input
            v.advance(x_adv)
        if a_adv.dim() > 1:
            diff = (a_adv - a_clean).float()
            changed = (diff.abs() > 1e-6).any(-1).float()
            shift = diff.norm(dim=-1)
        else:
            changed = (a_adv != a_clean).float()
            shift = changed
        pert = (x_adv - x).abs().flatten(1).max(1).values
        step = torch.stack([changed, shift, pert, torch.ones_like(pert)], 1).double().cpu().numpy()
        self._acc = step if self._acc is None else self._acc + step
        return v.env_actions(a_adv)

    def end_episode(self, i: int) -> dict[str, float]:
        extras = self.attack.end_episode(i)
        if self.victim.recurrent:
            self.victim.reset_row(i)
        s = self._acc[i].copy() if self._acc is not None else np.zeros(4)
        if self._acc is not None:
            self._acc[i] = 0.0
        n = max(s[3], 1.0)
        return {"action_changed": s[0] / n, "action_shift": s[1] / n, "perturbation_linf": s[2] / n, **extras}


def worst_of(results: Mapping[str, EvalResult]) -> EvalResult:
    """Per-episode worst case over member evaluations of the same episodes.

    Episode k of the result is the member episode k with the lowest return (ties: the first
    member listed); its extras name the winning attack and every member's return.
    """
    names = list(results)
    n = {len(r.episodes) for r in results.values()}
    if len(n) != 1:
        raise ValueError("worst_of needs evaluations with the same number of episodes")
    table = np.stack([results[m].returns for m in names])  # [members, episodes]
    winners = table.argmin(0)
    episodes = []
    for k, w in enumerate(winners):
        src = results[names[w]].episodes[k]
        extras = {
            **src.extras,
            "winner": names[w],
            "member_returns": {m: float(table[j, k]) for j, m in enumerate(names)},
        }
        episodes.append(Episode(src.ret, src.length, extras))
    return EvalResult(episodes)
