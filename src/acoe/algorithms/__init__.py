"""Trainable methods: the registry (`registry`), the hooked learners (`base`) and one module per
method. Importing this package is cheap; the method modules load on first registry use."""

from __future__ import annotations

from .registry import MethodSpec, get_algo, label, method, methods, planned_methods

__all__ = ["MethodSpec", "get_algo", "label", "method", "methods", "planned_methods", "ALGORITHMS"]


def __getattr__(name: str):
    if name == "ALGORITHMS":  # every registered method by name (kept for callers of the old dict)
        return methods()
    raise AttributeError(name)
