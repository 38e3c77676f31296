"""Evaluate a trained run and store every episode: what ``acoe evaluate`` does once its options
are parsed (the command prints `StoredEvaluation`).

One of three protocols per call: the attack suite (`suite.run_suite`: deterministic actions,
``worst`` from its members' episodes), a policy set's test-time adaptation (`suite.adapted_suite`,
Protected's EXP3 `rounds`), or clean episodes with sampled actions (`stochastic`). Every attack
is built and checked against the victim before the first episode (`check_suite`).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.errors import AcoeError
from .suite import SuiteEntry, adapted_suite, default_eps, plan, run_suite


@dataclass
class StoredEvaluation:
    """The loaded agent, one entry per (attack, ε) and the database ids of their rows."""

    agent: Any
    entries: list[SuiteEntry]
    ids: list[int]
    db_path: Path


def check_suite(
    agent,
    specs: list[str],
    eps: list[float] | None,
    eps_preset: str,
    eps_units: str,
    seed: int,
    norm: str = "linf",
    dims: str | None = None,
    eps_dim: str | None = None,
) -> None:
    """Build every attack of the suite once and check it fits the victim, before any episode."""
    from ..attacks.base import make_attack, parse_spec
    from ..envs.factory import eps_presets

    presets = eps_presets(agent.env_id)
    if eps_preset not in presets:
        raise AcoeError(f"no ε preset '{eps_preset}' for {agent.env_id} (available: {', '.join(presets)})")
    victim = agent.victim()
    for spec, e in plan(specs, eps, lambda name: default_eps(name, agent.env_id, eps_preset)):
        if parse_spec(spec)[0] != "none":
            threat = agent.threat(e, eps_units).restrict(dims, eps_dim).with_norm(norm)
            make_attack(spec, threat, seed=seed).check(victim)


def evaluate_and_store(
    run: str | Path,
    specs: list[str],
    eps: list[float] | None,
    episodes: int,
    seed: int = 0,
    *,
    eps_units: str = "policy",
    eps_preset: str = "paper",
    norm: str = "linf",
    n_envs: int = 1,
    vec_env: str = "dummy",
    stochastic: bool = False,
    rounds: int | None = None,
    device: str = "auto",
    progress: bool = True,
    db: str | Path | None = None,
    dims: str | None = None,
    eps_dim: str | None = None,
) -> StoredEvaluation:
    """Load `run`, check the suite, play it (see the module docstring) and record every entry's
    episodes in the results database `db` (default: $ACOE_DB or runs/acoe.db). `dims` and
    `eps_dim` make the threat partial (`ThreatModel.restrict`: attacked dimensions, ε per dimension)."""
    from ..runs.agent import load
    from ..runs.store import ResultsDB

    agent = load(run, device=device)
    check_suite(agent, specs, eps, eps_preset, eps_units, seed, norm, dims, eps_dim)
    if rounds is not None:
        from .adaptation import policy_set

        policy_set(agent)  # a run without a set is refused before any episode
        entries = adapted_suite(
            agent,
            specs,
            eps,
            episodes,
            rounds,
            seed=seed,
            n_envs=n_envs,
            eps_preset=eps_preset,
            eps_units=eps_units,
            progress=progress,
            norm=norm,
            dims=dims,
            eps_dim=eps_dim,
        )
    elif stochastic:
        result = agent.evaluate(
            episodes, seed, n_envs, deterministic=False, progress=progress and sys.stderr.isatty(), vec_env=vec_env
        )
        entries = [SuiteEntry("none", {}, 0.0, result)]
    else:
        entries = run_suite(
            agent,
            specs,
            eps,
            episodes,
            seed=seed,
            n_envs=n_envs,
            eps_preset=eps_preset,
            progress=progress,
            eps_units=eps_units,
            vec_env=vec_env,
            norm=norm,
            dims=dims,
            eps_dim=eps_dim,
        )
    assert agent.run is not None  # loaded from a run folder
    with ResultsDB(db) as store:
        store.upsert_run(agent.run.meta, agent.run.path, agent.config.to_dict())
        ids = [
            store.add_evaluation(
                agent.run.uid,
                e.result.episodes,
                seed=seed,
                deterministic=not stochastic,
                attack=e.attack,
                attack_params=e.params,
                eps=e.eps,
                eps_units=e.eps_units,
                norm=e.norm,
            )
            for e in entries
        ]
        return StoredEvaluation(agent, entries, ids, store.path)
