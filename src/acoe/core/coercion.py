"""Typed value coercion for dataclass fields: config files, ``--set`` strings, attack parameters.

`coerce(key, tp, value, where)` turns a YAML value or a command-line string into the field type
`tp` (bool, int, float, str, ``list[T]``, dict) or raises a one-line AcoeError naming `where` and
`key`; `field_types(cls)` gives a dataclass's resolved field types. It depends on yaml only, so
both the configuration layer and the attacks can use it.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import yaml

from .errors import AcoeError


def coerce(key: str, tp: Any, value: Any, where: str) -> Any:
    """Convert `value` (a YAML value or a string from --set) to the field type `tp`."""
    origin = typing.get_origin(tp)
    try:
        if isinstance(value, str) and tp is not str:
            value = yaml.safe_load(value)
        if tp is bool:
            if isinstance(value, bool):
                return value
            raise TypeError
        if tp is int:
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, float) and value.is_integer():
                return int(value)
            if isinstance(value, str):  # "1e6" is a string in YAML 1.1
                f = float(value)
                if f.is_integer():
                    return int(f)
            if isinstance(value, int):
                return value
            raise TypeError
        if tp is float:
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if tp is str:
            return str(value)
        if origin is list:
            (item_tp,) = typing.get_args(tp)
            if not isinstance(value, list):
                raise TypeError
            return [coerce(key, item_tp, v, where) for v in value]
        if tp is dict or origin is dict:
            if not isinstance(value, dict):
                raise TypeError
            return dict(value)
    except (TypeError, ValueError, yaml.YAMLError):
        pass
    name = getattr(tp, "__name__", str(tp))
    raise AcoeError(f"{where}: '{key}' must be {name}, got {value!r}")


def field_types(cls: type) -> dict[str, Any]:
    """{field name: resolved type} of the dataclass `cls`, in field order."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}
