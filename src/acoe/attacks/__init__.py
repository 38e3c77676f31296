"""Attacks on the policy input, all under one `ThreatModel`; see `base.Attack`."""

from . import critical, gradient, learned, timed  # noqa: F401  (registers their attacks)
from .base import ATTACKS, CATALOG, Attack, attack_label, make_attack, parse_spec

__all__ = ["ATTACKS", "CATALOG", "Attack", "attack_label", "make_attack", "parse_spec"]
