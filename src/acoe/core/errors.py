"""The one exception type the CLI turns into a one-line error message, and checks that raise it."""

from __future__ import annotations

import difflib
import os
from collections.abc import Iterable
from pathlib import Path


class AcoeError(Exception):
    """A user-facing error: bad input, missing or corrupt run, impossible combination."""


class AcoeWarning(UserWarning):
    """A user-facing warning: the work goes on, but its numbers may not be what the user expects
    (the CLI prints it as one line ``warning: ...``)."""


def suggest(name: str, choices: Iterable[str], n: int = 3) -> str:
    """' (did you mean: a, b?)' for the closest of `choices`, or '' when none is close."""
    choices = list(choices)
    close = difflib.get_close_matches(name, choices, n=n, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in choices}
        close = [lowered[c] for c in difflib.get_close_matches(name.lower(), list(lowered), n=n, cutoff=0.5)]
    return f" (did you mean: {', '.join(close)}?)" if close else ""


def check_creatable(path, what: str) -> None:
    """Refuse (one line) a path that cannot be created: its nearest existing ancestor is a file,
    or a folder this user cannot write into. Touches nothing."""
    p = Path(path).absolute()
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise AcoeError(f"{what} {path} cannot be created: {parent} is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise AcoeError(f"{what} {path} cannot be created: {parent} is not writable")
            return
