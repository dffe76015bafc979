"""Typed, validated loading of nested mappings (YAML) into frozen dataclasses.

Every section of a vehicle file is a frozen dataclass whose fields carry their
unit and bounds in ``field(metadata=...)``.  :func:`build` turns a mapping into
such a dataclass and raises :class:`SchemaError` naming the file and the dotted
key path for an unknown key, a missing value, a wrong type or a value out of
bounds.  The same machinery validates every section, so a newcomer adds a
parameter by adding one field.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import MISSING, field
from typing import Any


class SchemaError(ValueError):
    """A parameter file is malformed; the message names the file and the key."""


def param(
    default: Any = MISSING,
    *,
    unit: str = "",
    doc: str = "",
    min: float | None = None,
    max: float | None = None,
    gt: float | None = None,
) -> Any:
    """A dataclass field with unit, documentation and bounds for validation.

    ``min``/``max`` are inclusive bounds, ``gt`` an exclusive lower bound.
    """
    meta = {"unit": unit, "doc": doc, "min": min, "max": max, "gt": gt}
    if default is MISSING:
        return field(metadata=meta)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda d=default: type(d)(d), metadata=meta)
    return field(default=default, metadata=meta)


def _where(source: str, path: str) -> str:
    return f"{source}: {path}" if path else source


def _check_number(value: Any, f: dataclasses.Field, source: str, path: str, kind: type) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SchemaError(
            f"{_where(source, path)}: expected a number, got {type(value).__name__} {value!r}"
        )
    if kind is int and not float(value).is_integer():
        raise SchemaError(f"{_where(source, path)}: expected an integer, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise SchemaError(f"{_where(source, path)}: value must be finite, got {value!r}")
    meta = f.metadata
    unit = f" {meta.get('unit')}" if meta.get("unit") else ""
    if meta.get("min") is not None and v < meta["min"]:
        raise SchemaError(f"{_where(source, path)}: {v}{unit} is below the minimum {meta['min']}{unit}")
    if meta.get("max") is not None and v > meta["max"]:
        raise SchemaError(f"{_where(source, path)}: {v}{unit} is above the maximum {meta['max']}{unit}")
    if meta.get("gt") is not None and v <= meta["gt"]:
        raise SchemaError(f"{_where(source, path)}: {v}{unit} must be greater than {meta['gt']}{unit}")
    return int(value) if kind is int else v


def _convert(value: Any, tp: Any, f: dataclasses.Field, source: str, path: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, args[0], f, source, path)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, source, path)
    if tp is float or tp is int:
        return _check_number(value, f, source, path, tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise SchemaError(f"{_where(source, path)}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise SchemaError(f"{_where(source, path)}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise SchemaError(f"{_where(source, path)}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f, source, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise SchemaError(
                f"{_where(source, path)}: expected a list of {len(args)} values, got {len(value)}"
            )
        return tuple(_convert(v, a, f, source, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    raise TypeError(f"schema: unsupported field type {tp!r} at {path}")


def build(cls: type, mapping: Any, source: str = "<mapping>", path: str = "") -> Any:
    """Build the frozen dataclass ``cls`` from ``mapping``, validating every key."""
    if not isinstance(mapping, dict):
        raise SchemaError(f"{_where(source, path or cls.__name__)}: expected a mapping, got {mapping!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        key = f"{path}.{unknown[0]}" if path else str(unknown[0])
        raise SchemaError(f"{_where(source, key)}: unknown key (known keys: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{path}.{name}" if path else name
        if name in mapping:
            kwargs[name] = _convert(mapping[name], hints[name], f, source, key)
        elif f.default is MISSING and f.default_factory is MISSING:  # type: ignore[misc]
            raise SchemaError(f"{_where(source, key)}: missing value")
    obj = cls(**kwargs)
    validate = getattr(obj, "__post_validate__", None)
    if validate is not None:
        validate(source, path)
    return obj


def to_mapping(obj: Any) -> Any:
    """The inverse of :func:`build`: plain dicts, lists and floats for YAML."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, float):
        return float(obj)
    return obj
