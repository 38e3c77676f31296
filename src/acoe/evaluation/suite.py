"""The evaluation protocol: one agent over attack specs × ε, including the `worst` ensemble.

Spec names: any registered attack (``mad:steps=20``), ``none`` (clean), ``worst`` (per-episode
worst of its members, ``worst:members=random+pgd+mad``) and ``all`` (the standard suite:
clean, random, fgsm, pgd, pgd-action, mad and their worst). Without explicit ε, each attack uses the
env's preset entry its class names (`Attack.eps_group`): PGD-family and FGSM at the PGD ε (paper
0.1), MAD, random and worst at the MAD ε (paper 0.15). ε is in `eps_units`: ``policy``
(policy-input units, the default) or ``raw`` (the env's raw observation units; see `acoe.policy.threat`).
`norm` (``linf`` default, ``l2``, ``l1``; policy units only) is the ball every attack perturbs in,
unless an attack spec names its own (``pgd:norm=l2``). `dims` / `eps_dim` (a partial threat, see
`acoe.policy.threat`) restrict every attack whose spec names none to those dimensions
(``pgd:dims=5-10``, ``pgd:eps_dim=...`` override); they are stored in each row's attack params.
Which attacks make the standard suite, and in which order, is the attack classes' `standard`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..attacks import ATTACKS, make_attack, parse_spec
from ..attacks.base import eps_group, standard_suite
from ..core.errors import AcoeError
from ..core.progress import CountProgress
from ..envs.episodes import EvalResult, count_episodes, worst_of
from ..envs.factory import eps_presets
from ..policy.threat import check_eps, check_norm, check_units, make_threat

#: The standard suite's attacks (``all`` is none, these, and their worst), from `Attack.standard`.
STANDARD = standard_suite()


@dataclass
class SuiteEntry:
    """One evaluation of the suite: attack name, its full parameters, ε (in `eps_units`, the radius
    of a `norm` ball) and the episodes."""

    attack: str
    params: dict[str, Any]
    eps: float
    result: EvalResult
    eps_units: str = "policy"
    norm: str = "linf"


def expand(specs: list[str]) -> list[str]:
    """Replace ``all`` by none, the standard suite and ``worst``; keep order, drop duplicates."""
    out: list[str] = []
    for spec in specs:
        for s in ["none", *STANDARD, "worst"] if spec.strip() == "all" else [spec.strip()]:
            if s not in out:
                out.append(s)
    return out


def default_eps(attack: str, env_id: str, preset: str = "paper") -> float:
    """The ε (policy-input units) of attack name `attack` on `env_id` from the env's ε `preset`:
    the entry its class names (`Attack.eps_group`: ``mad`` or ``pgd``; ``pgd`` for other names)."""
    presets = eps_presets(env_id)
    if preset not in presets:
        raise AcoeError(f"no ε preset '{preset}' for {env_id} (available: {', '.join(presets)})")
    return presets[preset][eps_group(attack)]


def _members(params: dict[str, str]) -> list[str]:
    unknown = set(params) - {"members"}
    if unknown:
        raise AcoeError(f"unknown parameter '{sorted(unknown)[0]}' for attack 'worst'; its parameters: members")
    members = [m for m in params.get("members", "+".join(STANDARD)).split("+") if m]
    if not members or "worst" in members:
        raise AcoeError("worst:members= needs a '+'-separated list of other attacks")
    return members


def validate(
    specs: list[str],
    eps: list[float] | None,
    eps_units: str = "policy",
    norm: str = "linf",
    dims: Any = None,
    eps_dim: Any = None,
) -> None:
    """Check every spec, ε, the ε units, the norm and the syntax of a partial threat before any
    episode runs (unknown attack or parameter, bad ε, unknown units or norm, a learned adversary
    trained in other units); names and index ranges are checked against the agent's input by
    `run_suite` (and by ``acoe evaluate`` before any episode)."""
    check_units(eps_units)
    check_norm(norm)
    make_threat(0.1, eps_units).with_norm(norm).restrict(dims, eps_dim)
    if (dims is not None or eps_dim is not None) and norm != "linf":
        raise AcoeError(f"a partial threat (dims, eps_dim) is an L∞ box; not with norm {norm}")
    for e in eps or []:
        check_eps(e)
    if eps_units == "raw" and not eps and any(parse_spec(s)[0] != "none" for s in expand(specs)):
        raise AcoeError("the env ε presets are in policy-input units: give ε explicitly with raw units (--eps)")
    for spec in expand(specs):
        name, params = parse_spec(spec)
        if name == "none":
            continue
        for member in _members(params) if name == "worst" else [spec]:
            make_attack(member, make_threat(0.1, eps_units).with_norm(norm))  # builds (and so checks) it


def run_suite(
    agent,
    specs: list[str],
    eps: list[float] | None,
    episodes: int,
    seed: int = 0,
    n_envs: int = 1,
    eps_preset: str = "paper",
    progress: bool = False,
    eps_units: str = "policy",
    vec_env: str = "dummy",
    reuse: Callable[[str, dict[str, Any], float, str], EvalResult | None] | None = None,
    norm: str = "linf",
    dims: Any = None,
    eps_dim: Any = None,
) -> list[SuiteEntry]:
    """Evaluate `agent` under every spec at every ε (in `eps_units`: ``policy`` or ``raw``, see
    `Agent.threat`); members of `worst` are reported too. `reuse(name, params, ε, units)` may
    return the stored episodes of an evaluation with exactly these settings (and this `seed` and
    `episodes`), which are then taken instead of playing them again: a grid's `worst` cell reads
    its members' finished cells. `norm` is the ball of attacks whose spec names none, `dims` /
    `eps_dim` their partial threat (`Agent.threat`)."""
    validate(specs, eps, eps_units, norm, dims, eps_dim)
    victim = agent.victim()
    done: dict[tuple[str, float], SuiteEntry] = {}
    order: list[tuple[str, float]] = []
    planned = plan(specs, eps, lambda n: default_eps(n, agent.env_id, eps_preset)) if progress else []
    shown = CountProgress(len(planned) * episodes, "episodes", "evaluate") if progress else None

    def run_one(spec: str, e: float) -> SuiteEntry:
        key = (spec, e)
        if key not in done:
            name, _ = parse_spec(spec)
            if shown is not None:  # the episodes of the whole suite, and which evaluation runs now
                at = "" if name == "none" else f" ε {e:g}"
                shown.stage(f"{spec}{at} ({planned.index(key) + 1} of {len(planned)})")
            tick = shown.add if shown is not None else False
            if name == "none":
                # ε 0 is the same point in any units: clean rows are stored in policy units
                stored = reuse("none", {}, 0.0, "policy") if reuse is not None else None
                entry = SuiteEntry(
                    "none", {}, 0.0, stored or agent.evaluate(episodes, seed, n_envs, progress=tick, vec_env=vec_env)
                )
            else:
                attack = make_attack(
                    spec, agent.threat(e, eps_units).restrict(dims, eps_dim).with_norm(norm), seed=seed
                )
                attack.check(victim)
                params = attack.describe()
                stored = reuse(name, params, e, eps_units) if reuse is not None else None
                entry = SuiteEntry(
                    name,
                    params,
                    e,
                    stored or agent.evaluate(episodes, seed, n_envs, progress=tick, attack=attack, vec_env=vec_env),
                    eps_units,
                    attack.threat.norm,
                )
            if stored is not None:  # counted as done, as if played
                count_episodes(episodes)
                if shown is not None:
                    shown.add(episodes)
            done[key] = entry
            order.append(key)
        return done[key]

    for spec in expand(specs):
        name, params = parse_spec(spec)
        for e in [0.0] if name == "none" else (eps or [default_eps(name, agent.env_id, eps_preset)]):
            if name == "worst":
                members = _members(params)
                results = {m: run_one(m, e) for m in members}
                worst = SuiteEntry(
                    "worst",
                    {"members": {m: r.params for m, r in results.items()}},
                    e,
                    worst_of({m: r.result for m, r in results.items()}),
                    eps_units,
                    _common_norm(results.values(), norm),
                )
                done[(spec, e)] = worst
                order.append((spec, e))
            else:
                run_one(spec, e)
    if shown is not None:
        shown.close()
    return [done[k] for k in order]


def own_evaluator(agent) -> Callable[..., list[SuiteEntry]]:
    """The test-time protocol the agent's method registers (`MethodSpec.evaluator`: Protected's
    EXP3 rounds); an error naming the methods that have one where it has none."""
    from ..algorithms import methods

    registered = methods()
    spec = registered.get(agent.config.algo)
    evaluator = spec.test_time_evaluator() if spec is not None else None
    if evaluator is None:
        having = ", ".join(sorted(n for n, m in registered.items() if m.evaluator)) or "none"
        what = f"run {agent.run.path} " if agent.run is not None else ""
        raise AcoeError(
            f"--rounds is a method's own test-time protocol; {what}({agent.config.algo}) has none "
            f"(methods with one: {having})"
        )
    return evaluator


def adapted_suite(
    agent,
    specs: list[str],
    eps: list[float] | None,
    episodes: int,
    rounds: int | None,
    seed: int = 0,
    n_envs: int = 1,
    eps_preset: str = "paper",
    eps_units: str = "policy",
    progress: bool = False,
    lr: float | None = None,
    normalizer: float | None = None,
    norm: str = "linf",
    dims: Any = None,
    eps_dim: Any = None,
    reuse: Callable[[str, dict[str, Any], float, str, int], tuple[EvalResult, dict[str, Any]] | None] | None = None,
) -> list[SuiteEntry]:
    """A policy set's test-time adaptation (`acoe.evaluation.adaptation.adapt`) against every spec at every ε
    (``worst`` per episode over its members' adaptations): `rounds` EXP3 rounds, then `episodes`
    scored episodes. EXP3's lr and return normalizer default to the run's settings (`exp3_lr`,
    `exp3_normalizer`). Each entry's params hold the attack's and an ``adaptation`` record (rounds,
    per-round arms, returns, final weights). `rounds` None: the run's own setting (``rounds``).
    `reuse(name, attack params, ε, units, rounds)` may return a stored adaptation (its scored
    episodes and params) instead of playing it again, as `run_suite`'s does (a grid's `worst`
    cells). Protected's `MethodSpec.evaluator`."""
    from .adaptation import adapt, policy_set

    validate(specs, eps, eps_units, norm, dims, eps_dim)
    policy_set(agent)  # a run without a set is refused before any episode
    hp = agent.config.hp
    rounds = int(rounds if rounds is not None else getattr(hp, "rounds", 1))
    if rounds < 1:
        raise AcoeError(f"--rounds must be at least 1, got {rounds}")
    lr = lr if lr is not None else float(getattr(hp, "exp3_lr", 5.0))
    normalizer = normalizer if normalizer is not None else float(getattr(hp, "exp3_normalizer", 6000.0))
    planned = plan(specs, eps, lambda n: default_eps(n, agent.env_id, eps_preset))
    shown = CountProgress(len(planned) * rounds, "rounds", "adapt") if progress else None
    done: dict[tuple[str, float], SuiteEntry] = {}
    for i, (spec, e) in enumerate(planned):
        name, _ = parse_spec(spec)
        threat = agent.threat(e, eps_units).restrict(dims, eps_dim).with_norm(norm)
        attack = None if name == "none" else make_attack(spec, threat, seed=seed)
        units = "policy" if name == "none" else eps_units
        stored = reuse(name, {} if attack is None else attack.describe(), e, units, rounds) if reuse else None
        if stored is not None:  # the same adaptation, stored by the member's own cell
            result, params = stored
            done[(spec, e)] = SuiteEntry(
                name,
                params,
                0.0 if name == "none" else e,
                result,
                units,
                "linf" if attack is None else attack.threat.norm,
            )
            if shown is not None:
                shown.add(rounds)
            continue
        if shown is not None:
            shown.stage(f"{spec}{'' if name == 'none' else f' ε {e:g}'} ({i + 1} of {len(planned)})")
        run = adapt(
            agent,
            attack,
            rounds,
            episodes=episodes,
            seed=seed,
            lr=lr,
            normalizer=normalizer,
            n_envs=n_envs,
            progress=(lambda t: shown.add(1)) if shown is not None else None,
        )
        params = {} if attack is None else attack.describe()
        params["adaptation"] = {**run.describe(), "exp3_lr": lr, "exp3_normalizer": normalizer}
        done[(spec, e)] = SuiteEntry(
            name,
            params,
            0.0 if name == "none" else e,
            run.result,
            "policy" if name == "none" else eps_units,
            "linf" if attack is None else attack.threat.norm,
        )
    if shown is not None:
        shown.close()
    out = []
    for spec in expand(specs):  # in the order asked; `worst` per episode over its members' adaptations
        name, params = parse_spec(spec)
        for e in [0.0] if name == "none" else (eps or [default_eps(name, agent.env_id, eps_preset)]):
            if name == "worst":
                members = {m: done[(m, e)] for m in _members(params)}
                out += [m for m in members.values() if m not in out]
                out.append(
                    SuiteEntry(
                        "worst",
                        {"members": {m: r.params for m, r in members.items()}},
                        e,
                        worst_of({m: r.result for m, r in members.items()}),
                        eps_units,
                        _common_norm(members.values(), norm),
                    )
                )
            elif done[(spec, e)] not in out:
                out.append(done[(spec, e)])
    return out


def _common_norm(entries, norm: str) -> str:
    """The ball of a `worst` over `entries`: their members' common norm, else the suite's `norm`."""
    norms = {e.norm for e in entries}
    return norms.pop() if len(norms) == 1 else norm


def plan(specs: list[str], eps: list[float] | None, default: Callable[[str], float]) -> list[tuple[str, float]]:
    """The distinct evaluations (spec, ε) `run_suite` runs for `specs`, in order; `default(name)`
    is an attack's preset ε where `eps` is not given."""
    out: list[tuple[str, float]] = []
    for spec in expand(specs):
        name, params = parse_spec(spec)
        for e in [0.0] if name == "none" else (eps or [default(name)]):
            for key in [(m, e) for m in _members(params)] if name == "worst" else [(spec, e)]:
                if key not in out:
                    out.append(key)
    return out


def known_attacks() -> list[str]:
    return ["none", *ATTACKS, "worst", "all"]
