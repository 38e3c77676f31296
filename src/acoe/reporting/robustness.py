"""`evaluate_under_attack`: the attack suite on any policy, with run-level statistics.

Each seed is one run: the suite (`evaluation.suite.run_suite` over an
`evaluation.external.PolicyAgent`) plays `episodes` episodes per attack and ε with that seed;
a run's score is its mean return. With several seeds, each (attack, ε) also gets the IQM of the
run scores, its stratified-bootstrap interval (from `stats.MIN_RUNS` runs on) and the
evaluation-noise interval (`stats.eval_noise_ci`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym

from ..attacks import make_attack, parse_spec
from ..core.errors import AcoeError
from ..evaluation.external import PolicyAgent, as_victim, entry_row, env_factory, store_entries
from ..evaluation.suite import default_eps, plan, run_suite, validate
from . import stats


def run_level(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (attack, ε, units) over the seeds of `rows`: runs, IQM of run scores, its bootstrap
    interval (None below `stats.MIN_RUNS` runs) and the evaluation-noise interval."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["attack"], r["eps"], r["eps_units"]), []).append(r)
    out = []
    for (attack, eps, units), rs in groups.items():
        scores = [r["mean_return"] for r in rs]
        out.append(
            {
                "attack": attack,
                "eps": eps,
                "eps_units": units,
                "runs": len(rs),
                "iqm": stats.iqm(scores),
                "iqm_ci": stats.stratified_bootstrap_ci([scores]) if len(rs) >= stats.MIN_RUNS else None,
                "eval_noise_ci": stats.eval_noise_ci([r["returns"] for r in rs]),
            }
        )
    return out


def check_attacks(agent: PolicyAgent, specs: list[str], eps: list[float] | None, eps_units: str) -> None:
    """Build every attack the suite will run (members of ``worst`` too) and check it against the
    victim, so that an attack the victim cannot take is refused before any episode."""
    for spec, e in plan(specs, eps, lambda n: default_eps(n, agent.env_id)):
        if parse_spec(spec)[0] != "none":
            make_attack(spec, agent.threat(e, eps_units)).check(agent.victim())


def evaluate_under_attack(
    policy_or_victim: Any,
    env: str | Callable[[], gym.Env],
    attacks: Sequence[str] = ("none", "mad", "worst"),
    episodes: int = 10,
    seeds: Sequence[int] = (0,),
    db: Any = None,
    name: str | None = None,
    eps: float | Sequence[float] | None = None,
    eps_units: str = "policy",
    n_envs: int = 1,
    **victim_options: Any,
) -> dict[str, Any]:
    """The attack suite on a policy: ``{"rows": [...], "runs": [...]}``.

    `policy_or_victim`: a `Victim` (`acoe.victim_from`) or a policy that `victim_from` wraps with
    `victim_options` (kind=, squash=, value=, normalizer=, sigma=). `attacks`: suite specs
    (``mad:steps=20``, ``worst``, ``all``). `eps`: ε (in `eps_units`), one or several; default the
    env's preset per attack. Rows are those `acoe evaluate` stores (see `entry_row`), one per
    seed × attack × ε; ``runs`` holds `run_level` statistics when several seeds are given. With
    `db` (a path or a `ResultsDB`) and `name`, each seed's rows are stored as run ``{name}_s{seed}``.
    """
    factory, env_id = env_factory(env)
    victim = as_victim(policy_or_victim, factory, victim_options)
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise AcoeError("seeds must name at least one seed")
    eps_values = None if eps is None else [float(e) for e in ([eps] if isinstance(eps, (int, float)) else eps)]
    specs = list(attacks)
    validate(specs, eps_values, eps_units)
    if (db is None) != (name is None):
        raise AcoeError("storing results needs both db= and name=")
    agent = PolicyAgent(victim, factory, env_id)
    check_attacks(agent, specs, eps_values, eps_units)
    per_seed = [
        (s, run_suite(agent, specs, eps_values, episodes, seed=s, n_envs=n_envs, eps_units=eps_units)) for s in seeds
    ]
    rows = [entry_row(e, s) for s, entries in per_seed for e in entries]
    if db is not None:
        from ..runs.store import ResultsDB

        store = db if isinstance(db, ResultsDB) else ResultsDB(db)
        try:
            i = 0
            for s, entries in per_seed:  # rows are in the same order, seed by seed
                for eid in store_entries(store, name, env_id, s, entries):
                    rows[i]["evaluation_id"] = eid
                    i += 1
        finally:
            if store is not db:
                store.close()
    return {"rows": rows, "runs": run_level(rows) if len(seeds) > 1 else []}
