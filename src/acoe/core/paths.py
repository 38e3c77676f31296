"""Stored paths: written relative to a base folder, resolved against it on read.

The results database stores the paths it names relative to the folder holding it (its results
folder); run.json and adversary.json store the paths they name relative to their own directory.
A results folder copied or cloned elsewhere therefore still finds its own run directories.

Paths from older files are absolute. They are used as they are where they exist; where they do
not, the longest trailing part of them (``bench/grid/run`` of ``/old/place/results/bench/grid/run``)
that exists under the base folder (or, for `search_up`, under one of its ancestors) is taken: the
same layout, moved.
"""

from __future__ import annotations

import os
from pathlib import Path, PurePosixPath


def stored(path: str | Path, base: str | Path, inside_only: bool = True) -> str:
    """`path` as it is written down: relative to `base` (POSIX separators) where it lies in
    `base` — or anywhere, with `inside_only` False — else its absolute form."""
    target, base = Path(path).resolve(), Path(base).resolve()
    if inside_only and not target.is_relative_to(base):
        return str(target)
    return PurePosixPath(Path(os.path.relpath(target, base))).as_posix()


def moved(path: str | Path, bases: list[Path]) -> Path | None:
    """Where absolute `path` lies now under one of `bases`: the longest trailing part of it that
    exists there (nearer bases first for a part of the same length); None if none does."""
    parts = Path(path).parts[1:]  # without the root
    for n in range(len(parts), 0, -1):
        tail = Path(*parts[len(parts) - n :])
        for base in bases:
            if (base / tail).exists():
                return base / tail
    return None


def resolve(value: str | Path, base: str | Path, search_up: bool = False) -> Path:
    """The path a stored `value` names: relative ones against `base`; absolute ones as they
    are where they exist, else where the same layout exists under `base` (and, with
    `search_up`, under its ancestors), else as they are (a path that does not exist)."""
    p = Path(value)
    base = Path(base).resolve()
    if not p.is_absolute():
        return Path(os.path.normpath(base / p))
    if p.exists():
        return p
    found = moved(p, [base, *base.parents] if search_up else [base])
    return found if found is not None else p


def relocated(value: str, base: str | Path) -> str:
    """A stored `value` rewritten relative to `base` where it can be: an absolute path inside
    `base`, or one whose layout exists under `base` (the copy that travels with it, preferred to
    the absolute path even where that still exists); other values unchanged."""
    p = Path(value)
    if not p.is_absolute():
        return value
    base = Path(base).resolve()
    if p.is_relative_to(base):
        return stored(p, base)
    found = moved(p, [base])
    return stored(found, base) if found is not None else value


def relocate_all(values: list[str], base: str | Path) -> dict[str, str]:
    """`relocated` of each of `values`, and then also the absolute values not found under `base`
    that lie under a folder the found ones came from (the results folder they were written in,
    e.g. a cell's run directory not made yet): {value: stored value}."""
    base = Path(base).resolve()
    out = {v: relocated(v, base) for v in set(values)}
    old_roots = set()
    for v, new in out.items():
        if Path(v).is_absolute() and not Path(new).is_absolute() and not Path(v).is_relative_to(base):
            old_roots.add(Path(v).parents[len(Path(new).parts) - 1])
    for v, new in out.items():
        if Path(new).is_absolute():
            root = next((r for r in sorted(old_roots, key=lambda r: -len(r.parts)) if Path(v).is_relative_to(r)), None)
            if root is not None:
                out[v] = PurePosixPath(Path(v).relative_to(root)).as_posix()
    return out
