"""Where the evaluation suite lived: it is `acoe.evaluation_suite` now (an evaluation protocol,
not an attack); these names are re-exported from there for imports not yet switched."""

from ..evaluation_suite import STANDARD, SuiteEntry, default_eps, expand, known_attacks, plan, run_suite, validate

__all__ = ["STANDARD", "SuiteEntry", "default_eps", "expand", "known_attacks", "plan", "run_suite", "validate"]
