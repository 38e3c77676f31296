"""Benchmark grid specs: envs × methods × seeds → training cells; attacks × ε → evaluation cells.

A spec is YAML (a shipped preset, ``presets/bench/NAME.yaml``, or a file)::

    version: 1
    name: quick
    mirrors: what table of the paper this reproduces
    envs: [Hopper-v5]                  # or {Hopper-v5: {steps: 300000}} for per-env keys
    methods:                           # display name, algorithm, per-method config overrides
      - {name: PPO, algo: ppo}
      - {name: A3B, algo: a3b-ppo, set: {robust_lambda: 0.2}}
      - {name: Zoo PPO, runs: [runs/zoo-s0, runs/zoo-s1]}   # existing runs (acoe import), one
                                       # per seed in order: evaluated, never trained
      - {name: CARRL, algo: carrl-ppo, from: PPO}   # a decision-time method around the runs of
                                       # a row listed before it: nothing trained again
    seeds: 1                           # a count (seeds 0..n-1) or a list
    steps: 300000                      # training steps (per-env, then per-method `steps` win;
                                       # none given: each algorithm preset's budget)
    set: {}                            # config overrides for every training run
    evaluation: {episodes: 50, seed: 0, n_envs: 10, eps_preset: paper,
                 attacks: [none, random, pgd, mad, worst:members=random+pgd+mad],
                                       # an attack's norm=l2 | l1 perturbs in that ball (policy
                                       # units; linf, the default, keeps the L∞ cells' keys);
                                       # pgd:dims=qvel (or 5-10, vx+vz; eps_dim=m0+m1+...) attacks
                                       # only those dimensions: a cell of its own
                 eps: null,             # null: each attack's preset ε; or a list (an ε sweep)
                 eps_units: policy}     # ε units: policy (policy-input) | raw (the env's own
                                       # observation units; needs explicit eps), or a list of both
    # certify: [0.01, 0.05]            # also certify every run at these ε (in eps_units; acoe
    # certify_bound: ibp               #   certify: ACR or KL-bound columns), ibp | crown-ibp
    # curve: true                      # also evaluate every kept checkpoint of every run clean
                                       #   (a learning curve, `acoe curve`; keep them with
                                       #   set: {checkpoint_every: N, keep_checkpoints: K})
    # priority: [PPO, A3B]             # these rows' training cells start first, seed by seed
                                       #   (seed 0 of each on every env, then seed 1, ...)
    # stages: [[highway-fast-v0, merge-v0], [roundabout-v0, intersection-v0]]
                                       #   a stage's training cells, once ready, start before
                                       #   any of the next stage's (priority applies within a
                                       #   stage); envs no stage names form a last one
    # budget: {targets: {highway-fast-v0: 24.8}, fraction: 0.95}   # the report names the first
                                       #   checkpoint step where the mean curve over seeds
                                       #   reaches fraction × target (needs curve: true)
    adversaries: [{kind: paad, steps: 100000, eps: 0.15, levels: [1, 3, 5]}]   # learned attackers,
                                       # one per victim; `levels`: evaluate saved checkpoint levels;
                                       # `methods: [PPO, …]`: only these rows' victims (default all)
                                       # `set: {lr: 1e-3, normalize_reward: true}`: its PPO's
                                       #   settings (acoe attack train --set)
    columns: [none, mad, pgd]          # the table's attack columns (default: every attack)

Methods the project does not implement yet (the paper's baselines) are accepted and reported
as missing; anything else unknown is refused with the path of the bad entry.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from ..core.errors import AcoeError, suggest
from .schema import (
    METHOD_RENAMES,
    BudgetSection,
    GridSection,
    MethodSection,
    keys_of,
    read,
    unknown,
)

METHOD_KEYS = {METHOD_RENAMES.get(k, k) for k in keys_of(MethodSection)}
WRAP_KEYS = {"name", "algo", "set", "grey", "from"}  # a method `from` another row's runs


@dataclass
class Method:
    name: str
    algo: str
    overrides: dict[str, str] = field(default_factory=dict)
    steps: int | None = None
    missing: bool = False
    #: existing run directories (e.g. from `acoe import`) per env, one per seed in seed order;
    #: such a method trains nothing and its runs are evaluated like the grid's own
    runs: dict[str, list[str]] | None = None
    #: a policy set's test-time EXP3 rounds (Protected; None: the run's own `rounds` setting). An
    #: evaluation setting: rows differing only in it share their training cells.
    rounds: int | None = None
    #: shown greyed and never marked best (the paper greys Protected: it adapts at test time)
    grey: bool = False
    #: the row whose trained runs this decision-time method wraps (`from:`; CARRL around PPO or
    #: DQN), one per seed: its training cells are wraps, nothing is trained again
    source: str | None = None


@dataclass
class Adversary:
    kind: str
    steps: int
    eps: float | None
    seed: int = 0
    levels: list[int] | None = None
    #: the method rows whose victims it attacks (None: every row)
    methods: list[str] | None = None
    #: its PPO's settings (`attacks.learned.AdversaryTraining`, as --set strings; empty: defaults)
    training: dict[str, str] = field(default_factory=dict)

    def attacks(self, method: str) -> bool:
        return self.methods is None or method in self.methods


@dataclass
class GridSpec:
    """A validated grid. `envs` maps env id → its own keys (``steps``, ``set``)."""

    name: str
    mirrors: str
    envs: dict[str, dict[str, Any]]
    methods: list[Method]
    seeds: list[int]
    steps: int | None
    overrides: dict[str, str]
    episodes: int
    eval_seed: int
    n_envs: int
    attacks: list[str]
    eps: list[float] | None
    eps_preset: str
    adversaries: list[Adversary]
    columns: list[str]
    source: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    preset_steps: dict[tuple[str, str], int] = field(default_factory=dict)
    eps_units: list[str] = field(default_factory=lambda: ["policy"])  # evaluation cells per units
    certify: list[float] = field(default_factory=list)  # ε of the certification cells (none: no cells)
    certify_bound: str = "ibp"  # their bound method (acoe.evaluation.certify)
    curve: bool = False  # a learning-curve cell per run: every kept checkpoint evaluated clean
    budget: dict[str, float] = field(default_factory=dict)  # env → the clean return its curves should reach
    budget_fraction: float = 0.95  # the share of that return that counts as reached
    priority: list[str] = field(default_factory=list)  # methods whose training cells go first, seed by seed
    stages: list[list[str]] = field(default_factory=list)  # env groups trained one after another

    def stage_of(self, env: str) -> int:
        """The index of the stage `env` trains in (envs no stage names: after the last one)."""
        return next((i for i, group in enumerate(self.stages) if env in group), len(self.stages))

    def steps_for(self, env: str, method: Method) -> int:
        given = method.steps or self.envs[env].get("steps") or self.steps
        return int(given) if given else self.preset_steps[(env, method.name)]

    def overrides_for(self, env: str, method: Method) -> dict[str, str]:
        """A training cell's --set: the grid's, the env's, then the method's own. A method `from`
        another row's runs takes only its own keys of the first two (the rest trained that row)."""
        given = {**self.overrides, **_as_set(self.envs[env].get("set", {}), f"envs.{env}.set"), **method.overrides}
        if method.source is None:
            return given
        from ..runs.training import wrap_keys

        own = wrap_keys(method.algo, self.method(method.source).algo)
        return {k: v for k, v in given.items() if k in own}

    def method(self, name: str) -> Method:
        return next(m for m in self.methods if m.name == name)


def adapts(algo: str) -> bool:
    """Whether `algo` registers its own test-time protocol (`MethodSpec.evaluator`: Protected's
    EXP3 rounds), which its evaluation cells call with the row's `rounds`."""
    from ..algorithms import methods

    spec = methods().get(algo)
    return spec is not None and spec.evaluator is not None


def _adapting() -> str:
    from ..algorithms import methods

    return ", ".join(sorted(n for n, m in methods().items() if m.evaluator)) or "none"


def preset_names() -> list[str]:
    root = resources.files("acoe") / "presets" / "bench"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def preset_summaries() -> list[tuple[str, str]]:
    """(name, what it mirrors) for every shipped preset."""
    return [(n, str(_read_yaml_text(_preset_text(n), n).get("mirrors", ""))) for n in preset_names()]


def _preset_text(name: str) -> str:
    return (resources.files("acoe") / "presets" / "bench" / f"{name}.yaml").read_text()


def _read_yaml_text(text: str, where: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise AcoeError(f"{where}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise AcoeError(f"{where}: a grid spec must be a mapping")
    return data


def load_spec(
    name_or_path: str | Path, seeds: int | None = None, steps: int | None = None, episodes: int | None = None
) -> GridSpec:
    """A shipped preset by name, or a YAML file; `seeds`/`steps`/`episodes` override the spec's."""
    text_name = str(name_or_path)
    if text_name in preset_names():
        data, where = _read_yaml_text(_preset_text(text_name), f"preset {text_name}"), f"preset {text_name}"
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise AcoeError(
                f"no preset or spec file '{text_name}'{suggest(text_name, preset_names())} "
                f"(presets: {', '.join(preset_names())})"
            )
        data, where = _read_yaml_text(path.read_text(), str(path)), str(path)
    if seeds is not None:
        data["seeds"] = seeds
    if steps is not None:
        data["steps"] = steps
        for env_keys in (data.get("envs") or {}).values() if isinstance(data.get("envs"), dict) else []:
            if isinstance(env_keys, dict):
                env_keys.pop("steps", None)
        for m in data.get("methods") or []:
            if isinstance(m, dict):
                m.pop("steps", None)
    if episodes is not None:
        data.setdefault("evaluation", {})["episodes"] = episodes
    spec = parse_spec(data, where)
    spec.source = where
    return spec


def _as_set(value: Any, path: str) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise AcoeError(f"{path}: expected a mapping of config keys")
    return {
        str(k): (json.dumps(v) if isinstance(v, list | dict) else str(v).lower() if isinstance(v, bool) else str(v))
        for k, v in value.items()
    }


def _eps_units(value: Any, path: str) -> list[str]:
    """`evaluation.eps_units`: one units name or a non-empty list of distinct ones."""
    from ..policy.threat import check_units

    values = value if isinstance(value, list) else [value]
    if not values or len(set(map(str, values))) != len(values):
        raise AcoeError(f"{path}: expected policy, raw or a list of them without repeats")
    try:
        return [check_units(v) for v in values]
    except AcoeError as exc:
        raise AcoeError(f"{path}: {exc}") from None


def _existing_method(m: dict[str, Any], path: str, envs: list[str], before: list[Method]) -> Method:
    """A method of existing run directories: ``runs: [DIR, ...]`` (a one-env grid) or
    ``runs: {ENV: [DIR, ...]}``; each must be a finished run of that env, all of one algorithm."""
    from ..runs.rundir import RunDir

    unknown(m, {"name", "runs"}, path)
    raw = m["runs"]
    if isinstance(raw, list):
        if len(envs) != 1:
            raise AcoeError(f"{path}.runs: a grid of several envs needs runs per env ({{ENV: [DIR, ...]}})")
        raw = {envs[0]: raw}
    if not isinstance(raw, dict) or not raw:
        raise AcoeError(f"{path}.runs: expected a list of run directories or a mapping env → list")
    runs: dict[str, list[str]] = {}
    algos = set()
    for env, dirs in raw.items():
        if env not in envs:
            raise AcoeError(f"{path}.runs.{env}: not one of the grid's envs ({', '.join(envs)})")
        if not isinstance(dirs, list) or not dirs:
            raise AcoeError(f"{path}.runs.{env}: expected a non-empty list of run directories")
        runs[env] = []
        for j, d in enumerate(dirs):
            try:
                run = RunDir.open(Path(str(d)))
            except AcoeError as exc:
                raise AcoeError(f"{path}.runs.{env}[{j}]: {exc}") from None
            if not run.finished:
                raise AcoeError(f"{path}.runs.{env}[{j}]: run {d} is not finished")
            if run.config.env != env:
                raise AcoeError(f"{path}.runs.{env}[{j}]: run {d} is a {run.config.env} run, not {env}")
            algos.add(run.config.algo)
            runs[env].append(str(Path(str(d)).resolve()))
    if len(algos) != 1:
        raise AcoeError(f"{path}.runs: runs of one method must share an algorithm, got {', '.join(sorted(algos))}")
    method = Method(name=str(m.get("name") or next(iter(algos))), algo=next(iter(algos)), runs=runs)
    if any(method.name == o.name for o in before):
        raise AcoeError(f"{path}.name: method name '{method.name}' is used twice")
    return method


def _check_source(method: Method, before: list[Method], path: str) -> None:
    """`from:` names an earlier row whose algorithm `method.algo` wraps; `set` only its own keys."""
    from ..algorithms import get_algo
    from ..runs.training import wrap_keys

    spec = get_algo(method.algo)
    if not spec.wraps:
        raise AcoeError(
            f"{path}.from: {method.algo} trains its own networks; only a decision-time method "
            f"wraps another row's runs (e.g. carrl, carrl-ppo)"
        )
    assert method.source is not None  # a method with `from:`
    names = [o.name for o in before]
    source = next((o for o in before if o.name == method.source), None)
    if source is None:
        raise AcoeError(
            f"{path}.from: no method '{method.source}' listed before this one{suggest(method.source, names)}"
        )
    if source.runs is not None or source.missing:
        raise AcoeError(
            f"{path}.from: '{source.name}' is not trained by this grid; wrap existing runs with "
            f"`acoe train --algo {method.algo} --from RUN` and list those under runs:"
        )
    if source.algo not in spec.wraps:
        raise AcoeError(
            f"{path}.from: {method.algo} wraps runs of {', '.join(spec.wraps)}, but '{source.name}' is {source.algo}"
        )
    own = wrap_keys(method.algo, source.algo)
    bad = sorted(set(method.overrides) - own)
    if bad:
        raise AcoeError(
            f"{path}.set: a method from another row's runs keeps their settings; set only "
            f"{method.algo}'s own keys ({', '.join(sorted(own))}), not {', '.join(bad)}"
        )


def _check_dims(attack: str, envs: list[str]) -> None:
    """Refuse a partial threat's feature name (``pgd:dims=qvel``) that an env of the grid does not
    name (`envs.feature_names`); index ranges are checked against the policy input at evaluation."""
    from ..attacks.base import parse_spec as parse_attack
    from ..envs.factory import feature_names
    from ..policy.threat import parse_dims

    dims = parse_attack(attack)[1].get("dims")
    if dims is None:
        return
    names = [t.strip() for t in dims.replace("+", ",").split(",") if t.strip() and not t.strip()[0].isdigit()]
    for env in envs:
        features = feature_names(env)
        if names and features is None:
            raise AcoeError(f"dims '{names[0]}': {env} names no features; give indices")
        if features is not None:
            parse_dims(dims, None, features)


def _method_row(m: Any, path: str, envs: list[str], before: list[Method]) -> Method:
    """One row of ``methods``: an algo name, a `MethodSection` mapping, or existing ``runs``."""
    from ..algorithms import methods as registered
    from ..algorithms import planned_methods

    if isinstance(m, str):
        m = {"algo": m}
    if not isinstance(m, dict) or ("algo" not in m and "runs" not in m):
        raise AcoeError(f"{path}: expected a mapping with at least 'algo' (or 'runs')")
    unknown(m, METHOD_KEYS, path)
    if "from" in m:
        unknown(m, WRAP_KEYS, path)
    if "runs" in m:
        return _existing_method(m, path, envs, before)
    row = read(MethodSection, m, path, renames=METHOD_RENAMES)
    algo = str(row.algo)
    implemented, planned = registered(), planned_methods()
    known = list(implemented) + list(planned)
    if algo not in known:
        raise AcoeError(f"{path}.algo: unknown method '{algo}'{suggest(algo, known)}")
    default_name = planned[algo].label if algo in planned else algo
    method = Method(
        name=row.name or default_name,
        algo=algo,
        overrides=_as_set(row.set, f"{path}.set"),
        steps=row.steps,
        missing=algo not in implemented,
        rounds=row.rounds,
        grey=row.grey,
        source=row.source,
    )
    if method.source is not None and not method.missing:
        _check_source(method, before, path)
    if method.rounds is not None and algo in implemented and not adapts(algo):
        raise AcoeError(
            f"{path}.rounds: only a method with its own test-time protocol adapts at test time ({_adapting()}), "
            f"not {algo}"
        )
    if any(method.name == o.name for o in before):
        raise AcoeError(f"{path}.name: method name '{method.name}' is used twice")
    return method


def parse_spec(data: dict[str, Any], where: str = "spec") -> GridSpec:
    """Validate a spec mapping; every error names the path of the bad entry."""
    from ..attacks.base import linf_default
    from ..envs.factory import env_info
    from ..evaluation.suite import expand, validate

    top: GridSection = read(GridSection, data, where)
    name = top.name or Path(where).stem
    if top.envs is None:
        raise AcoeError(f"{where}.envs: list at least one environment")
    envs: dict[str, dict[str, Any]] = {}
    for i, (env, keys) in enumerate(top.envs.items()):
        try:
            env_id = env_info(env).id
        except AcoeError as exc:
            raise AcoeError(f"{where}.envs[{i}]: {exc}") from None
        envs[env_id] = {k: v for k, v in vars(keys).items() if v is not None}

    methods: list[Method] = []
    if top.methods is None:
        raise AcoeError(f"{where}.methods: list at least one method")
    for i, m in enumerate(top.methods):
        methods.append(_method_row(m, f"{where}.methods[{i}]", list(envs), methods))

    seeds = top.seeds
    for i, m in enumerate(methods):
        for env, dirs in (m.runs or {}).items():
            if len(dirs) > len(seeds):
                raise AcoeError(
                    f"{where}.methods[{i}].runs.{env}: {len(dirs)} runs for {len(seeds)} seeds "
                    f"(the runs stand for the seeds in order)"
                )
    steps = top.steps
    overrides = _as_set(top.set, f"{where}.set")

    ev = top.evaluation
    attacks = expand([linf_default(a) for a in ev.attacks])
    eps = ev.eps
    eps_units = _eps_units(ev.eps_units, f"{where}.evaluation.eps_units")
    for i, a in enumerate(attacks):
        try:
            for units in eps_units:
                validate([a], eps, units)
            _check_dims(a, list(envs))
        except AcoeError as exc:
            raise AcoeError(f"{where}.evaluation.attacks[{i}]: {exc}") from None
    certify, certify_bound = ev.certify, ev.certify_bound
    curve = ev.curve
    budget, fraction = _budget(top.budget, list(envs), curve, where)
    priority = top.priority
    names = [m.name for m in methods]
    for i, p in enumerate(priority):
        if p not in names:
            raise AcoeError(f"{where}.priority[{i}]: the grid has no method '{p}'{suggest(p, names)}")
    if len(set(priority)) < len(priority):
        raise AcoeError(f"{where}.priority: a method is named twice")
    named: list[str] = []
    for i, group in enumerate(top.stages):
        for j, env in enumerate(group):
            if env not in envs:
                raise AcoeError(f"{where}.stages[{i}][{j}]: the grid has no env '{env}'{suggest(env, list(envs))}")
            if env in named:
                raise AcoeError(f"{where}.stages[{i}][{j}]: env '{env}' is in an earlier stage")
            named.append(env)
    eps_preset = ev.eps_preset

    from ..attacks.learned import adversary_training

    adversaries = []
    for i, adv in enumerate(top.adversaries):
        path = f"{where}.adversaries[{i}]"
        names = [m.name for m in methods]
        for j, target in enumerate(adv.methods or []):
            if target not in names:
                raise AcoeError(f"{path}.methods[{j}]: the grid has no method '{target}'{suggest(str(target), names)}")
        training = _as_set(adv.set, f"{path}.set")
        try:
            adversary_training(adv.kind, training)
        except AcoeError as e:
            raise AcoeError(f"{path}.set: {e}") from None
        adversaries.append(Adversary(adv.kind, adv.steps, adv.eps, adv.seed, adv.levels, adv.methods, training))

    names = [a.split(":", 1)[0] for a in attacks] + [a.kind for a in adversaries]
    columns = top.columns or list(dict.fromkeys(names))
    for i, c in enumerate(columns):
        if c not in names:
            raise AcoeError(f"{where}.columns[{i}]: '{c}' is not one of the grid's attacks ({', '.join(names)})")

    spec = GridSpec(
        name=name,
        mirrors=top.mirrors,
        envs=envs,
        methods=methods,
        seeds=seeds,
        steps=steps,
        overrides=overrides,
        episodes=ev.episodes,
        eval_seed=ev.seed,
        n_envs=ev.n_envs,
        attacks=attacks,
        eps=eps,
        eps_preset=eps_preset,
        adversaries=adversaries,
        columns=columns,
        raw=data,
        eps_units=eps_units,
        certify=certify,
        certify_bound=certify_bound,
        curve=curve,
        budget=budget,
        budget_fraction=fraction,
        priority=list(priority),
        stages=[list(g) for g in top.stages],
    )
    _check_combinations(spec, where)
    return spec


def _budget(budget: BudgetSection | None, envs: list[str], curve: bool, where: str) -> tuple[dict[str, float], float]:
    """The `budget` entry: ({env: target return}, fraction); ({}, 0.95) when absent."""
    if budget is None:
        return {}, 0.95
    if not budget.targets:
        raise AcoeError(f"{where}.budget: expected {{targets: {{ENV: clean return, ...}}, fraction: 0.95}}")
    if not curve:
        raise AcoeError(f"{where}.budget: a budget is read from learning curves: set evaluation.curve: true")
    targets = {}
    for env, value in budget.targets.items():
        if env not in envs:
            raise AcoeError(f"{where}.budget.targets.{env}: not one of the grid's envs ({', '.join(envs)})")
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
            raise AcoeError(f"{where}.budget.targets.{env}: expected a positive return, got {value!r}")
        targets[str(env)] = float(value)
    return targets, budget.fraction


def _check_combinations(spec: GridSpec, where: str) -> None:
    """Refuse impossible env × method pairs (and bad overrides) before any work starts."""
    from ..algorithms import get_algo
    from ..envs.factory import env_spaces
    from ..runs.config import resolve_config

    for env in spec.envs:
        _, action_space = env_spaces(env)
        kind = type(action_space).__name__
        for i, m in enumerate(spec.methods):
            if m.missing or m.runs is not None:
                continue
            algo = get_algo(m.algo)
            if kind not in algo.action_spaces:
                raise AcoeError(
                    f"{where}.methods[{i}]: {m.algo} needs a {' or '.join(algo.action_spaces)} "
                    f"action space, but {env} has {kind} actions"
                )
            if m.source is not None:  # trains nothing: only its own keys to check
                try:
                    resolve_config(env, m.algo, overrides=spec.overrides_for(env, m))
                except AcoeError as exc:
                    raise AcoeError(f"{where}.methods[{i}] on {env}: {exc}") from None
                continue
            given = m.steps or spec.envs[env].get("steps") or spec.steps
            try:
                cfg = resolve_config(env, m.algo, overrides=spec.overrides_for(env, m), extra={"steps": given})
            except AcoeError as exc:
                raise AcoeError(f"{where}.methods[{i}] on {env}: {exc}") from None
            spec.preset_steps[(env, m.name)] = cfg.steps
