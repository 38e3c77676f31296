"""The evaluation suite for any policy: a `Victim` and an env stand in for an acoe run.

`PolicyAgent(victim, env)` has what `suite.run_suite` reads of an `Agent` (its victim, env id,
threat model and `evaluate`), so any policy is evaluated by the same protocol as `acoe
evaluate`: episode k reset with `envs.episode_seed(seed, k)`, the same attack statistics per
episode, ``worst`` per episode over its members. `env` is a gymnasium id or a zero-argument
factory; the envs give raw observations, which the victim maps to its policy input.
`store_entries` writes the rows to the results database under a caller's name, one run per seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ..core.errors import AcoeError
from ..envs.episodes import AttackedPolicy, EvalResult, episode_seeds, evaluate
from ..envs.factory import EpisodeSeeds
from ..policy.threat import ThreatModel
from .suite import SuiteEntry


def env_factory(env: str | Callable[[], gym.Env]) -> tuple[Callable[[], gym.Env], str]:
    """(factory, env id) of a gymnasium id or a zero-argument factory (id: the env's spec id, or
    the factory's name)."""
    if isinstance(env, str):
        try:
            gym.spec(env)
        except Exception as exc:  # gymnasium's NameNotFound and friends
            raise AcoeError(f"unknown env '{env}': {exc}") from None
        return (lambda: gym.make(env)), env
    if not callable(env):
        raise AcoeError(f"env must be a gymnasium id or a zero-argument factory, got {type(env).__name__}")
    probe = env()
    try:
        spec = getattr(probe, "spec", None)
        env_id = spec.id if spec is not None else getattr(env, "__name__", type(probe).__name__)
    finally:
        probe.close()
    return env, env_id


class _Greedy:
    """The victim's deterministic action on clean inputs."""

    def __init__(self, victim):
        self.victim = victim

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        v = self.victim
        return v.env_actions(v.act(v.to_input(obs)))


class PolicyAgent:
    """A `Victim` over envs from `factory`: the part of `Agent` the evaluation suite reads."""

    run = None  # no run directory behind it

    def __init__(self, victim, factory: Callable[[], gym.Env], env_id: str):
        self._victim, self.factory, self.env_id = victim, factory, env_id
        probe = factory()
        try:
            space = probe.observation_space
        finally:
            probe.close()
        if not isinstance(space, gym.spaces.Box) or tuple(space.shape) != tuple(victim.input.shape):
            raise AcoeError(f"env '{env_id}' observes {space}; the policy reads inputs of shape {victim.input.shape}")

    def victim(self):
        return self._victim

    def threat(self, eps: float, units: str = "policy", dims: Any = None, eps_dim: Any = None) -> ThreatModel:
        return self._victim.threat(eps, units, dims, eps_dim)

    def make_env(self, n_envs: int = 1, seed: int = 0, episodes: int | None = None):
        """SB3 DummyVecEnv of `n_envs` envs; with `episodes`, episode k reset with episode_seed(seed, k)."""
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv

        seeds = episode_seeds(seed, episodes, n_envs) if episodes is not None else [[] for _ in range(n_envs)]

        def thunk(episode_seeds_of_env) -> Callable[[], gym.Env]:
            return lambda: Monitor(EpisodeSeeds(self.factory(), episode_seeds_of_env))

        venv = DummyVecEnv([thunk(s) for s in seeds])
        venv.seed(seed)
        return venv

    def evaluate(
        self, episodes: int, seed: int = 0, n_envs: int = 1, progress=False, attack=None, vec_env: str = "dummy"
    ) -> EvalResult:
        """Play `episodes` episodes, clean or under `attack` (as `Agent.evaluate`; envs in this process)."""
        if episodes < 1:
            raise AcoeError(f"episodes must be positive, got {episodes}")
        if attack is not None:
            attack.check(self._victim)
            policy: Callable[[np.ndarray], np.ndarray] = AttackedPolicy(self._victim, attack)
        else:
            policy = _Greedy(self._victim)
        venv = self.make_env(n_envs, seed, episodes)
        try:
            if attack is not None:
                attack.bind(venv)
            return evaluate(policy, venv, episodes, progress=progress)
        finally:
            venv.close()


def entry_row(entry: SuiteEntry, seed: int) -> dict[str, Any]:
    """One evaluation as a row: what `acoe evaluate` shows and stores (mean ± std of returns,
    mean length, mean action-changed fraction and ‖δ‖∞ where recorded, the episodes' returns)."""
    eps = entry.result.episodes
    extras = eps[0].extras

    def mean_of(key):
        return float(np.mean([e.extras[key] for e in eps])) if key in extras else None

    return {
        "attack": entry.attack,
        "eps": entry.eps,
        "eps_units": entry.eps_units,
        "seed": seed,
        "episodes": len(eps),
        "mean_return": entry.result.mean,
        "std_return": entry.result.std,
        "mean_length": float(entry.result.lengths.mean()),
        "action_changed": mean_of("action_changed"),
        "perturbation_linf": mean_of("perturbation_linf"),
        "returns": entry.result.returns.tolist(),
        "params": entry.params,
    }


def store_entries(db, name: str | None, env_id: str, seed: int, entries: list[SuiteEntry]) -> list[int]:
    """Store `entries` (one seed's evaluations) in results database `db` (a `ResultsDB`) under
    run ``{name}_s{seed}`` (algo `name`, env `env_id`); returns the evaluation ids."""
    if not isinstance(name, str) or not name.strip():
        raise AcoeError("storing results needs a name for the policy (name=...)")
    now = time.time()
    uid = f"{name}_s{seed}"
    meta = {
        "uid": uid,
        "name": uid,
        "env": env_id,
        "algo": name,
        "seed": int(seed),
        "steps": 0,
        "steps_done": 0,
        "status": "external",
        "created_at": now,
        "updated_at": now,
    }
    db.upsert_run(meta, name, {"env": env_id, "algo": name, "seed": int(seed), "external": True})
    return [
        db.add_evaluation(
            uid, e.result.episodes, seed=seed, attack=e.attack, attack_params=e.params, eps=e.eps, eps_units=e.eps_units
        )
        for e in entries
    ]


def as_victim(policy_or_victim, factory: Callable[[], gym.Env], victim_options: dict[str, Any]):
    """`policy_or_victim` itself if it is a `Victim` (then no `victim_options`), else the victim
    `acoe.victim_from` makes of it with `victim_options` over the spaces of an env of `factory`."""
    from ..policy.victim import Victim

    if isinstance(policy_or_victim, Victim):
        if victim_options:
            raise AcoeError(f"victim options ({', '.join(victim_options)}) apply to a policy, not to a Victim")
        return policy_or_victim
    from ..policy.external import victim_from

    probe = factory()
    try:
        return victim_from(policy_or_victim, probe.observation_space, probe.action_space, **victim_options)
    finally:
        probe.close()


def train_adversary(
    policy_or_victim,
    env: str | Callable[[], gym.Env],
    kind: str = "paad",
    steps: int = 100_000,
    out: str | Path = "adversary",
    eps: float = 0.1,
    seed: int = 0,
    units: str = "policy",
    training: dict | None = None,
    progress: bool = False,
    **victim_options,
) -> Path:
    """A learned adversary (`kind`: ``paad``, ``optimal`` or ``rs``) trained against any policy for
    `steps` of its env steps into directory `out`, at radius `eps` in `units`: the attack
    ``KIND:path=OUT`` of `acoe.evaluate_under_attack` and the attack wrappers. `policy_or_victim`
    is a `Victim` or a policy that `acoe.victim_from` wraps with `victim_options`; `env` an env id
    or a factory. Returns `out`."""
    from ..attacks.learned import train_adversary as train

    factory, env_id = env_factory(env)
    victim = as_victim(policy_or_victim, factory, victim_options)
    agent = PolicyAgent(victim, factory, env_id)  # no run directory: the adversary records the env and shapes
    return train(
        agent, kind, int(steps), Path(out), eps=float(eps), seed=seed, progress=progress, units=units, training=training
    )
