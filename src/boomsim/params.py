"""Declared, validated parameters.

Every physical parameter of boomsim is a field of a frozen dataclass declared with `param(...)`: a unit, a
closed or open range and a one-line description (Drake's named vectors and Hopsan's
`addInputVariable(name, description, unit, default)` are the models). `build(cls, table, where)` turns a
TOML table into such a record, rejecting unknown keys, missing keys, wrong types and out-of-range values with
one-line `InputError`s that name the field and the allowed range.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from typing import Any, Mapping

from boomsim.errors import InputError

_MISSING = dataclasses.MISSING


def param(unit: str, lo: float | None = None, hi: float | None = None, *, doc: str,
          default: Any = _MISSING, lo_open: bool = False, hi_open: bool = False,
          choices: tuple | None = None, length: int | None = None, increasing: bool = False) -> Any:
    """Declare a parameter field: unit, allowed range [lo, hi] (open ends with lo_open/hi_open), description.
    A `tuple[float, ...]` field (a table) takes `length` numbers, each in the range, `increasing` if asked."""
    meta = dict(unit=unit, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, doc=doc, choices=choices,
                length=length, increasing=increasing)
    if default is _MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def describe_range(meta: Mapping[str, Any]) -> str:
    """Human text for a field's allowed values, e.g. 'a number in (0, 1e10] Pa'."""
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if (lo is None or meta.get("lo_open")) else "["
    right = ")" if (hi is None or meta.get("hi_open")) else "]"
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    unit = meta.get("unit") or ""
    return f"a number in {left}{lo_s}, {hi_s}{right}" + (f" {unit}" if unit and unit != "1" else "")


def check_value(value: Any, meta: Mapping[str, Any], where: str, typ: Any = float) -> Any:
    """Validate one value against a field's declared type and range; return it converted."""
    if meta.get("choices"):
        if value not in meta["choices"]:
            raise InputError(where, f"got {value!r}; allowed: {describe_range(meta)}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise InputError(where, f"got {value!r}; allowed: true or false")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise InputError(where, f"got {value!r}; allowed: a string")
        return value
    if typ is tuple:
        n = meta.get("length")
        what = f"a list of {n} numbers, each {describe_range(meta)}" + (", increasing" if meta.get("increasing") else "")
        if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
            raise InputError(where, f"got {value!r}; allowed: {what}")
        items = tuple(check_value(v, {**meta, "length": None}, f"{where}[{k}]") for k, v in enumerate(value))
        if meta.get("increasing") and any(b <= a for a, b in zip(items, items[1:])):
            raise InputError(where, f"got {value!r}; allowed: {what}")
        return items
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(where, f"got {value!r}; allowed: {describe_range(meta)}")
    if typ is int:
        return _check_int(value, meta, where)
    x = float(value)
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = not math.isfinite(x)
    if lo is not None:
        bad |= x <= lo if meta.get("lo_open") else x < lo
    if hi is not None:
        bad |= x >= hi if meta.get("hi_open") else x > hi
    if bad:
        raise InputError(where, f"got {value!r}; allowed: {describe_range(meta)}")
    return x


def _check_int(value: int | float, meta: Mapping[str, Any], where: str) -> int:
    """Whole numbers are compared exactly: a seed of 2**62 + 1 is not 2**62 (a float cannot tell them)."""
    if isinstance(value, float):
        if not math.isfinite(value) or not value.is_integer():
            raise InputError(where, f"got {value!r}; allowed: a whole number, {describe_range(meta)}")
        value = int(value)
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value <= lo if meta.get("lo_open") else value < lo)) or \
          (hi is not None and (value >= hi if meta.get("hi_open") else value > hi))
    if bad:
        raise InputError(where, f"got {value!r}; allowed: a whole number in [{lo}, {hi}]")
    return value


@functools.cache
def _type_hints(cls: type) -> dict:
    # resolving the string annotations is most of a scenario's validation (600 runs of a sweep: 9 of 27 s)
    return typing.get_type_hints(cls)


@functools.cache
def _plan(cls: type) -> tuple[frozenset, tuple]:
    """The field names of `cls`, and per field: (name, type, check kind (None: a nested dataclass), metadata,
    required), worked out once per class."""
    hints = _type_hints(cls)
    plan = []
    for f in dataclasses.fields(cls):
        typ = hints[f.name]
        kind = None if dataclasses.is_dataclass(typ) else (
            tuple if typing.get_origin(typ) is tuple else (typ if typ in (int, bool, str) else float))
        plan.append((f.name, typ, kind, f.metadata, f.default is _MISSING and f.default_factory is _MISSING))
    return frozenset(f.name for f in dataclasses.fields(cls)), tuple(plan)


def build(cls: type, table: Mapping[str, Any] | None, where: str, **fixed: Any) -> Any:
    """Build the dataclass `cls` from a TOML table, validating every field (see module doc)."""
    if table is None:
        table = {}
    if not isinstance(table, Mapping):
        raise InputError(where, f"expected a table, got {table!r}")
    names, plan = _plan(cls)
    for key in table:
        if key not in names or key in fixed:
            allowed = ", ".join(sorted(names - set(fixed)))
            raise InputError(f"{where}.{key}" if where else key, f"unknown field; allowed fields: {allowed}")
    values = dict(fixed)
    for name, typ, kind, meta, required in plan:
        if name in fixed:
            continue
        if name not in table:
            if required:
                sub = f"{where}.{name}" if where else name
                raise InputError(sub, f"missing; required: {describe_range(meta)}")
            continue
        sub = f"{where}.{name}" if where else name
        if kind is None:
            values[name] = build(typ, table[name], sub)
        else:
            values[name] = check_value(table[name], meta, sub, kind)
    try:
        obj = cls(**values)
    except InputError:
        raise
    check = getattr(obj, "check", None)
    if check is not None:
        check(where)
    return obj


def table_doc(cls: type) -> list[tuple[str, str, str, str]]:
    """(name, unit, allowed range, description) per field: for README tables and `--help` text."""
    return [(f.name, f.metadata.get("unit", ""), describe_range(f.metadata), f.metadata.get("doc", ""))
            for f in dataclasses.fields(cls)]
