"""Two per-update costs a learner can skip without changing a bit of what it learns.

* ``torch.distributions`` checks every distribution's arguments and every sample's support
  (about 0.1 ms an env step for PPO's Gaussian): the checks raise on bad values and compute
  nothing. Inside `lean_learning` they are off; `check_finite` stands in for the one they
  catch in practice, a policy whose parameters went NaN or infinite.
* ``torch.optim.Adam`` on CPU updates one parameter tensor at a time unless told ``foreach``;
  its foreach form runs the same element-wise operations, in the same order, on every tensor
  (``tests/test_vec_fast.py`` trains both ways and compares the parameters bit for bit).

``enabled`` (module attribute) turns both off; the tests use it for the reference path.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch.distributions import Distribution

from .errors import AcoeError

#: `lean_learning` skips the checks and uses Adam's foreach form when True
enabled = True


def adam_optimizers(model: Any) -> list[torch.optim.Adam]:
    """The Adam optimizers a learner holds: its policy's and those its parts set as attributes
    (critics, regret and belief networks, adversaries)."""
    found: dict[int, torch.optim.Adam] = {}
    policy = getattr(model, "policy", None)
    holders = [model, *getattr(model, "parts", ())] + ([policy] if policy is not None else [])
    for holder in holders:
        for value in getattr(holder, "__dict__", {}).values():
            if isinstance(value, torch.optim.Adam):
                found[id(value)] = value
    return list(found.values())


@contextmanager
def lean_learning(model: Any) -> Iterator[None]:
    """Within the block: Adam's foreach form on `model`'s optimizers (kept in their state, so a
    saved checkpoint carries it) and ``torch.distributions`` argument checks off (restored after)."""
    if not enabled:
        yield
        return
    for opt in adam_optimizers(model):
        for group in opt.param_groups:
            group["foreach"] = True
    previous = Distribution._validate_args
    Distribution.set_default_validate_args(False)
    try:
        yield
    finally:
        Distribution.set_default_validate_args(previous)


def check_finite(module: torch.nn.Module, where: str) -> None:
    """Raise a one-line error if a parameter of `module` is NaN or infinite (`where`: when)."""
    params = list(module.parameters())
    if params and not bool(torch.stack([torch.isfinite(p).all() for p in params]).all()):
        bad = next(name for name, p in module.named_parameters() if not bool(torch.isfinite(p).all()))
        raise AcoeError(
            f"training diverged {where}: parameter {bad} is NaN or infinite "
            "(a smaller learning rate, or gradient clipping, usually keeps it finite)"
        )
