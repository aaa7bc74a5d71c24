"""Typed, frozen, validated parameter sets built from ROS-style flat parameter dicts.

Every component's parameters are a frozen dataclass whose fields carry their documentation, unit and
allowed range in ``metadata`` (see :func:`param`). The same description serves three users:

* offline tools build the dataclass from a params YAML file (:func:`from_params`);
* the ROS nodes declare one parameter per field with a descriptor made from it (type, range, text);
* validation at construction, with messages that name the field and the value.

Vector fields are tuples of floats; nested parameter sets are dataclass fields and map to dotted
names (``gains.kd_diag``), which is how ROS flattens nested dicts in a params file.
"""
from __future__ import annotations

import dataclasses
import math
import re
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A parameter is missing, unknown, of the wrong type, or out of its range."""


def param(doc: str, unit: str = "", *, lo: float | None = None, hi: float | None = None,
          lo_open: bool = False, hi_open: bool = False, choices: tuple[str, ...] | None = None):
    """A dataclass field described for validation and for ROS parameter descriptors.

    ``lo``/``hi`` bound every element of the value (inclusive unless ``*_open``).
    """
    return dataclasses.field(metadata={
        "doc": doc, "unit": unit, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open,
        "choices": choices,
    })


def _fail(where: str, value: Any, why: str) -> typing.NoReturn:
    raise ConfigError(f"{where} = {value!r}: {why}")


def _check_scalar(where: str, x: Any, meta: Mapping[str, Any], full: Any) -> None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        _fail(where, full, f"must be a number, got {type(x).__name__}")
    if not math.isfinite(x):
        _fail(where, full, "must be finite")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (x <= lo if meta.get("lo_open") else x < lo):
        _fail(where, full, f"must be {'>' if meta.get('lo_open') else '>='} {lo}")
    if hi is not None and (x >= hi if meta.get("hi_open") else x > hi):
        _fail(where, full, f"must be {'<' if meta.get('hi_open') else '<='} {hi}")


class Validated:
    """Mixin for frozen dataclasses: checks every field against its ``param`` metadata on creation.

    Subclasses add cross-field checks in ``_validate`` and report with :meth:`_fail`.
    """

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            where = f"{type(self).__name__}.{f.name}"
            hint = hints[f.name]
            if dataclasses.is_dataclass(hint):
                if not isinstance(value, hint):
                    _fail(where, value, f"must be a {hint.__name__}")
                continue
            origin = typing.get_origin(hint)
            if origin is tuple:
                args = typing.get_args(hint)
                n = None if (len(args) == 2 and args[1] is Ellipsis) else len(args)
                if not isinstance(value, tuple):
                    _fail(where, value, "must be a tuple")
                if n is not None and len(value) != n:
                    _fail(where, value, f"must have {n} elements, has {len(value)}")
                for x in value:
                    _check_scalar(where, x, f.metadata, value)
            elif hint is str:
                if not isinstance(value, str):
                    _fail(where, value, "must be a string")
                choices = f.metadata.get("choices")
                if choices and value not in choices:
                    _fail(where, value, f"must be one of {', '.join(choices)}")
            elif hint is bool:
                if not isinstance(value, bool):
                    _fail(where, value, "must be true or false")
            elif hint is int:
                if isinstance(value, bool) or not isinstance(value, int):
                    _fail(where, value, "must be an integer")
                _check_scalar(where, value, f.metadata, value)
            elif hint is float:
                _check_scalar(where, value, f.metadata, value)
        self._validate()

    def _validate(self) -> None:
        """Cross-field checks; override."""

    def _fail(self, field_name: str, why: str) -> typing.NoReturn:
        _fail(f"{type(self).__name__}.{field_name}", getattr(self, field_name), why)


def _coerce(where: str, hint: Any, raw: Any) -> Any:
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(raw, (list, tuple)):
            _fail(where, raw, "must be a list of numbers")
        return tuple(float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in raw)
    if hint is float and isinstance(raw, int) and not isinstance(raw, bool):
        return float(raw)
    return raw


def from_params(cls: type[T], params: Mapping[str, Any], prefix: str = "", *,
                source: str = "parameters", strict: bool = True) -> T:
    """Build ``cls`` from a flat dict of dotted parameter names.

    ``prefix`` selects a namespace (``"gains."``). A key inside the namespace of a nested parameter
    set that is not one of its fields is always an error, so that a misspelt gain is never silently
    ignored; with ``strict``, so is any other key under ``prefix`` (use ``strict=False`` to read a
    part of a node's section, e.g. the vehicle out of the simulator's parameters).
    """
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    missing = []
    for f in dataclasses.fields(cls):
        key = prefix + f.name
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = from_params(hint, params, key + ".", source=source, strict=True)
            continue
        if key not in params:
            missing.append(key)
            continue
        kwargs[f.name] = _coerce(f"{source}: {key}", hint, params[key])
    unknown: list[str] = []
    if strict:
        known = set(param_names(cls, prefix))
        unknown = sorted(k for k in params if k.startswith(prefix) and k not in known)
    if missing or unknown:
        parts = ([f"unknown parameter(s): {', '.join(unknown)}"] if unknown else []) + \
                ([f"missing parameter(s): {', '.join(missing)}"] if missing else [])
        raise ConfigError(f"{source}: {'; '.join(parts)}")
    try:
        return cls(**kwargs)
    except ConfigError as e:
        msg = str(e)
        if msg.startswith(source):
            raise
        m = re.match(r"^\w+\.(\w+) = ", msg)       # "Class.field = value: why" -> name the parameter
        raise ConfigError(f"{source}: {prefix}{m.group(1) + ': ' if m else ''}{msg}") from None


def param_names(cls: type, prefix: str = "") -> list[str]:
    """All dotted parameter names of ``cls``, nested sets included."""
    hints = typing.get_type_hints(cls)
    names: list[str] = []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            names += param_names(hints[f.name], prefix + f.name + ".")
        else:
            names.append(prefix + f.name)
    return names


def param_specs(cls: type, prefix: str = "") -> list[tuple[str, Any, Mapping[str, Any]]]:
    """(dotted name, type hint, metadata) for each leaf field: what a node needs to declare them."""
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, Any, Mapping[str, Any]]] = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out += param_specs(hint, prefix + f.name + ".")
        else:
            out.append((prefix + f.name, hint, f.metadata))
    return out


def to_params(obj: Any, prefix: str = "") -> dict[str, Any]:
    """The flat dict that :func:`from_params` would turn back into ``obj``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out.update(to_params(value, prefix + f.name + "."))
        else:
            out[prefix + f.name] = list(value) if isinstance(value, tuple) else value
    return out
