"""Evaluate or certify a trained run and store the results: what ``acoe evaluate`` and ``acoe
certify`` do once their options are parsed (the commands print `StoredEvaluation` and
`StoredCertification`).

One of three protocols per call: the attack suite (`suite.run_suite`: deterministic actions,
``worst`` from its members' episodes), the method's own test-time protocol where `rounds` is
given (`suite.own_evaluator`: Protected's EXP3 rounds, whose per-round CSV is written beside the
run), or clean episodes with sampled actions (`stochastic`). Every attack
is built and checked against the victim before the first episode (`check_suite`).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import AcoeError
from .adaptation import write_rounds
from .suite import SuiteEntry, default_eps, own_evaluator, plan, run_suite, validate


@dataclass
class StoredEvaluation:
    """The loaded agent, one entry per (attack, ε) and the database ids of their rows."""

    agent: Any
    entries: list[SuiteEntry]
    ids: list[int]
    db_path: Path
    #: per adapted entry, the CSV of its EXP3 rounds in the run folder (`adaptation.write_rounds`)
    rounds_files: list[Path] = field(default_factory=list)


def check_playing(db: str | Path | None, device: str, vec_env: str, episodes: int, n_envs: int) -> None:
    """The options every command that plays evaluation episodes shares, refused in one line."""
    from ..envs.factory import check_vec_env
    from ..runs.config import check_device
    from ..runs.store import check_db_path

    check_db_path(db)
    check_device(device, here=True)
    check_vec_env(vec_env)
    if episodes < 1:
        raise AcoeError(f"--episodes must be positive, got {episodes}")
    if n_envs < 1:
        raise AcoeError(f"--n-envs must be positive, got {n_envs}")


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

    check_playing(db, device, vec_env, episodes, n_envs)
    validate(specs, eps, eps_units, norm, dims, eps_dim)
    if stochastic and specs != ["none"]:
        raise AcoeError("--stochastic applies to clean evaluation only")
    if rounds is not None and stochastic:
        raise AcoeError("--rounds adapts the set's deterministic policies: not with --stochastic")
    if rounds is not None and rounds < 1:
        raise AcoeError(f"--rounds must be at least 1, got {rounds}")
    agent = load(run, device=device)
    check_suite(agent, specs, eps, eps_preset, eps_units, seed, norm, dims, eps_dim)
    if rounds is not None:  # the method's own test-time protocol (Protected: EXP3 rounds)
        entries = own_evaluator(agent)(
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
        where = store.path
    rounds_files = [
        write_rounds(agent.run, e.attack, e.eps, seed, e.params) for e in entries if "adaptation" in e.params
    ]
    return StoredEvaluation(agent, entries, ids, where, rounds_files)


@dataclass
class StoredCertification:
    """The loaded agent, one certification per ε, their database ids and the database (None each
    for a partial threat's, which are not stored: the certifications table keys a row by ε, units
    and bound, and has no column for a mask) and the partial threat's description ({}: full)."""

    agent: Any
    results: list
    ids: list[int | None]
    db_path: Path | None
    partial: dict


def certify_and_store(
    run: str | Path,
    eps: list[float],
    episodes: int = 50,
    seed: int = 0,
    *,
    bound: str = "ibp",
    eps_units: str = "policy",
    norm: str = "linf",
    n_envs: int = 1,
    device: str = "auto",
    progress: bool = False,
    db: str | Path | None = None,
    dims: str | None = None,
    eps_dim: str | None = None,
) -> StoredCertification:
    """Check every option, load `run`, certify it at each ε of `eps` over the states of its clean
    evaluation episodes (`certify.certify`) and store the certifications in `db` (default: $ACOE_DB
    or runs/acoe.db) unless the threat is partial (`dims`/`eps_dim`)."""
    from ..policy.threat import check_norm, check_units, make_threat
    from ..runs.agent import load
    from ..runs.store import ResultsDB
    from .certify import certifier_for, certify, check_eps_list, check_method, record

    check_playing(db, device, "dummy", episodes, n_envs)
    values = check_eps_list(eps)
    check_units(eps_units)
    make_threat(0.0).with_norm(check_norm(norm)).linf_only("acoe certify (interval bounds)")
    check_method(bound)
    agent = load(run, device=device)
    partial = agent.threat(0.0, eps_units).restrict(dims, eps_dim).describe()  # bad dims refused before any episode
    certifier_for(agent, bound)  # an unsupported policy is refused before any episode
    results = certify(
        agent,
        values,
        episodes,
        seed=seed,
        method=bound,
        eps_units=eps_units,
        n_envs=n_envs,
        progress=progress,
        dims=dims,
        eps_dim=eps_dim,
    )
    if partial:
        return StoredCertification(agent, results, [None] * len(results), None, partial)
    with ResultsDB(db) as store:
        ids: list[int | None] = list(record(store, agent, results))
        return StoredCertification(agent, results, ids, store.path, partial)
