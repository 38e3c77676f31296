"""The grid spec's schema: each section a dataclass whose fields say what they accept, and one
validator, `read`, that checks a YAML mapping against it.

A field's metadata holds its `check(value, path) -> parsed value` (`integer`, `eps`, `choice`,
...); `read(Section, data, path)` refuses unknown keys (naming the allowed ones and the nearest),
parses every field present, fills the rest with the defaults, and every error is one line naming
the YAML path of the bad entry (``quick.evaluation.episodes: expected an integer ≥ 1, got 0``).
`GridSection` is the whole spec: its nested sections are read by the same validator (`section`).
What needs more than the value itself (an env or a method the registry knows, an attack spec, a
priority naming a row of the grid) is checked by `spec.parse_spec` on the parsed sections.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..core.errors import AcoeError, suggest

Check = Callable[[Any, str], Any]

#: the grid spec version this acoe reads
SPEC_VERSION = 1


def spec_field(default: Any, check: Check) -> Any:
    """A section field: its default (a callable for a mutable one) and its `check`."""
    if callable(default):
        return field(default_factory=default, metadata={"check": check})
    return field(default=default, metadata={"check": check})


def keys_of(section: type) -> set[str]:
    return {f.name for f in dataclasses.fields(section)}


def unknown(data: dict, allowed: set[str], path: str) -> None:
    for k in data:
        if k not in allowed:
            raise AcoeError(
                f"{path}.{k}: unknown key{suggest(str(k), sorted(allowed))} (allowed: {', '.join(sorted(allowed))})"
            )


def read(section: type, data: Any, path: str, *, renames: dict[str, str] | None = None) -> Any:
    """`data` (a mapping, or None for all defaults) checked against dataclass `section`; YAML
    keys that are not Python names map to fields through `renames` (``from`` → ``source``)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise AcoeError(f"{path}: expected a mapping")
    renames = renames or {}
    by_key = {renames.get(f.name, f.name): f for f in dataclasses.fields(section)}
    unknown(data, set(by_key), path)
    values = {}
    for key, f in by_key.items():
        if key in data:
            values[f.name] = f.metadata["check"](data[key], f"{path}.{key}")
    return section(**values)


# -- checks -----------------------------------------------------------------------------
def integer(minimum: int = 0, maximum: int | None = None) -> Check:
    """An integer ≥ `minimum` (YAML 1.1 reads ``1e6`` as a string: numeric strings are read)."""

    def check(value: Any, path: str) -> int:
        given = value
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                pass
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
            or int(value) != value
            or value < minimum
        ):
            raise AcoeError(f"{path}: expected an integer ≥ {minimum}, got {given!r}")
        if maximum is not None and value > maximum:
            raise AcoeError(f"{path}: expected an integer ≤ {maximum}, got {given!r}")
        return int(value)

    return check


def eps(value: Any, path: str) -> float:
    """A finite non-negative ε (a number, or a numeric string such as YAML 1.1's ``1e-1``)."""
    try:
        e = float(value) if not isinstance(value, bool) else None
    except (TypeError, ValueError):
        e = None
    if e is None or not e >= 0 or not math.isfinite(e):
        raise AcoeError(f"{path}: expected a non-negative number for ε, got {value!r}")
    return e


_eps = eps  # the check, for section bodies that have a field named eps


def optional(check: Check) -> Check:
    """`check`, or None where the value is null."""
    return lambda value, path: None if value is None else check(value, path)


def boolean(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise AcoeError(f"{path}: expected true or false, got {value!r}")
    return value


def choice(*allowed: str, message: str | None = None) -> Check:
    """One of `allowed` (`message` formats the refusal from the value: default ``use a or b``)."""

    def check(value: Any, path: str) -> str:
        if str(value) not in allowed:
            text = message.format(value=value) if message else f"use {' or '.join(allowed)}, got '{value}'"
            raise AcoeError(f"{path}: {text}")
        return str(value)

    return check


def listed(item: Check, what: str, *, empty: bool = False, unique: bool = False, null: bool = False) -> Check:
    """A list of `item`s (`what` names them in the refusal); `empty` allows [], `null` reads null
    as [], `unique` drops repeats keeping the first."""

    def check(value: Any, path: str) -> list:
        if value is None and null:
            return []
        if not isinstance(value, list) or (not value and not empty):
            raise AcoeError(f"{path}: expected a list of {what}")
        out = [item(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return list(dict.fromkeys(out)) if unique else out

    return check


def text(value: Any, path: str) -> str:
    if isinstance(value, dict | list):
        raise AcoeError(f"{path}: expected a string, got {value!r}")
    return str(value)


# -- sections -----------------------------------------------------------------------------
def _levels(value: Any, path: str) -> list[int]:
    if not isinstance(value, list) or not value:
        raise AcoeError(f"{path}: expected a list of attacker levels 1..5")
    levels = [integer(1)(k, f"{path}[{j}]") for j, k in enumerate(value)]
    if max(levels) > 5:
        raise AcoeError(f"{path}: attacker levels run from 1 to 5")
    return levels


def _names(value: Any, path: str) -> list[str]:
    if not isinstance(value, list) or not value:
        raise AcoeError(f"{path}: expected a list of the grid's method names")
    return [str(v) for v in value]


def _mapping(value: Any, path: str) -> dict:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise AcoeError(f"{path}: expected a mapping")
    return dict(value)


@dataclass
class EvaluationSection:
    """``evaluation:``: episodes and seed of every evaluation cell, its attacks and ε."""

    episodes: int = spec_field(50, integer(1))
    seed: int = spec_field(0, integer(0))
    n_envs: int = spec_field(1, integer(1))
    attacks: list = spec_field(lambda: ["none", "random", "pgd", "mad"], listed(text, "attack specs"))
    eps: list | None = spec_field(None, optional(listed(_eps, "ε or null")))
    eps_preset: str = spec_field("paper", choice("paper", "peers"))
    eps_units: Any = spec_field("policy", lambda value, path: value)  # policy | raw | a list: `spec._eps_units`
    certify: list = spec_field(list, listed(_eps, "ε", empty=True, unique=True, null=True))
    certify_bound: str = spec_field("ibp", choice("ibp", "crown-ibp"))
    curve: bool = spec_field(False, boolean)


@dataclass
class AdversarySection:
    """``adversaries: [...]``: a learned attacker per victim."""

    kind: str = spec_field(
        None, choice("optimal", "paad", "rs", message="unknown adversary '{value}' (use optimal, paad, rs)")
    )
    steps: int = spec_field(100_000, integer(1))
    eps: float | None = spec_field(None, optional(_eps))
    seed: int = spec_field(0, integer(0))
    levels: list | None = spec_field(None, optional(_levels))
    methods: list | None = spec_field(None, optional(_names))
    set: dict = spec_field(dict, _mapping)


@dataclass
class BudgetSection:
    """``budget:``: the clean return each env's learning curves should reach, and the share of it."""

    targets: dict = spec_field(dict, _mapping)
    fraction: float = spec_field(0.95, lambda value, path: _fraction(value, path))


def _fraction(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 1:
        raise AcoeError(f"{path}: expected a number in (0, 1], got {value!r}")
    return float(value)


@dataclass
class MethodSection:
    """``methods: [...]``, one row: what it trains (``algo``, its ``set`` and ``steps``) or which
    finished ``runs`` stand for it, its name, test-time ``rounds``, ``grey`` and ``from`` (the
    row whose runs a decision-time method wraps; the field `source`)."""

    name: str | None = spec_field(None, optional(text))
    algo: str | None = spec_field(None, optional(text))
    set: Any = spec_field(None, lambda value, path: value)  # config overrides: `spec._as_set`
    steps: int | None = spec_field(None, optional(integer(1)))
    runs: Any = spec_field(None, lambda value, path: value)  # run directories: `spec._existing_method`
    rounds: int | None = spec_field(None, optional(integer(1)))
    grey: bool = spec_field(False, boolean)
    source: str | None = spec_field(None, optional(text))


#: YAML keys of `MethodSection` that are not its field names
METHOD_RENAMES = {"source": "from"}


@dataclass
class EnvSection:
    """``envs: {ENV: {...}}``, one env's own keys: its training ``steps`` and config ``set``."""

    steps: int | None = spec_field(None, optional(integer(1)))
    set: Any = spec_field(None, lambda value, path: value)  # config overrides: `spec._as_set`


def section(kind: type) -> Check:
    """A nested section read by `read` (null: all its defaults)."""
    return lambda value, path: read(kind, value, path)


def _envs(value: Any, path: str) -> dict[str, EnvSection]:
    """``envs``: a list of env ids or a mapping id → `EnvSection`; the ids are resolved later."""
    if isinstance(value, list):
        value = {e: None for e in value}
    if not isinstance(value, dict) or not value:
        raise AcoeError(f"{path}: list at least one environment")
    return {str(env): read(EnvSection, keys, f"{path}[{i}]") for i, (env, keys) in enumerate(value.items())}


def _methods(value: Any, path: str) -> list[dict]:
    if not isinstance(value, list) or not value:
        raise AcoeError(f"{path}: list at least one method")
    return value  # each row (an algo name, a `MethodSection` or `runs`) is read by `spec.parse_spec`


def _seeds(value: Any, path: str) -> list[int]:
    """``seeds``: a count n (seeds 0..n−1) or a non-empty list of distinct seeds."""
    if isinstance(value, list):
        seeds = [integer(0)(s, f"{path}[{i}]") for i, s in enumerate(value)]
    else:
        seeds = list(range(integer(1)(value, path)))
    if not seeds or len(set(seeds)) != len(seeds):
        raise AcoeError(f"{path}: need at least one seed, without repeats")
    return seeds


def _adversary(value: Any, path: str) -> AdversarySection:
    if not isinstance(value, dict) or "kind" not in value:
        raise AcoeError(f"{path}: expected a mapping with 'kind'")
    return read(AdversarySection, value, path)


def _version(value: Any, path: str) -> int:
    if value != SPEC_VERSION:
        raise AcoeError(f"{path}: this acoe reads grid spec version {SPEC_VERSION}, got {value}")
    return SPEC_VERSION


@dataclass
class GridSection:
    """A whole grid spec (``spec.py``'s module docstring shows every key)."""

    version: int = spec_field(SPEC_VERSION, _version)
    name: str | None = spec_field(None, optional(text))
    mirrors: str = spec_field("", text)
    notes: Any = spec_field(None, lambda value, path: value)  # free text for readers
    envs: dict = spec_field(None, _envs)
    methods: list = spec_field(None, _methods)  # rows: `MethodSection`, or `runs`, read by `spec.parse_spec`
    seeds: list = spec_field(lambda: [0], _seeds)
    steps: int | None = spec_field(None, optional(integer(1)))
    set: Any = spec_field(None, lambda value, path: value)  # config overrides: `spec._as_set`
    evaluation: EvaluationSection = spec_field(EvaluationSection, section(EvaluationSection))
    adversaries: list = spec_field(list, listed(_adversary, "learned adversaries", empty=True, null=True))
    columns: list | None = spec_field(None, optional(listed(text, "attack names", empty=True)))
    budget: BudgetSection | None = spec_field(None, optional(section(BudgetSection)))
    priority: list = spec_field(list, listed(text, "the grid's method names", empty=True, null=True))
    stages: list = spec_field(
        list, listed(listed(text, "env ids"), "lists of the grid's env ids", empty=True, null=True)
    )
