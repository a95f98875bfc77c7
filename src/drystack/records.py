"""Settings read back from a file: a frozen config's fields from a JSON object, each value
checked against the type of its field's default, with a one-line error that names the field
and the value (``plan.json: parameters.planner.physics.timestep_s: 'fast' is not a positive
number``) instead of a silent default."""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import MISSING, fields, is_dataclass, replace
from types import UnionType
from typing import Any, Union, get_args, get_origin, get_type_hints

from drystack.errors import DrystackError


def shown(value: Any, limit: int = 40) -> str:
    """``value`` as an error message shows it: its repr on one line, at most ``limit`` long."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _integer(v: Any) -> int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, float) and math.isfinite(v) and v.is_integer():
        return int(v)
    return None


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    try:
        v = float(v)
    except OverflowError:  # an integer beyond a float
        return None
    return v if math.isfinite(v) else None


def record_fields(
    cls,
    record: Any,
    where: str,
    *,
    positive: Collection[str] = (),
    non_negative: Collection[str] = (),
    choices: Mapping[str, Collection[str]] | None = None,
) -> dict:
    """The keyword arguments of ``cls`` (a dataclass whose fields have plain defaults) that
    ``record`` sets, each of the type of its field's default (bool, int, float or str; an int
    field also takes a whole float such as ``120.0``, a float field an int).

    A field the record leaves out is left out (``cls`` gives it its default). Fields named in ``positive`` must be > 0, in
    ``non_negative`` >= 0, in ``choices`` one of the strings given; a number must be finite.

    Raises:
        DrystackError: ``where.field: value is not ...``, one line, for the first bad value,
            ``where: unknown field 'key'`` for a key that is no field of ``cls``, or
            ``where: value is not an object`` where ``record`` is not a JSON object.
    """
    if not isinstance(record, Mapping):
        raise DrystackError(f"{where}: {shown(record)} is not an object")
    known = {f.name for f in fields(cls)}
    unknown = [k for k in record if k not in known]
    if unknown:
        raise DrystackError(f"{where}: unknown field {shown(unknown[0])}")
    choices = choices or {}
    out = {}
    for f in fields(cls):
        if f.name not in record or f.default is MISSING:
            continue
        v, name, default = record[f.name], f"{where}.{f.name}", f.default
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise DrystackError(f"{name}: {shown(v)} is not true or false")
            value = v
        elif isinstance(default, int):
            value = _integer(v)
            if f.name in positive and (value is None or value < 1):
                raise DrystackError(f"{name}: {shown(v)} is not a positive integer")
            if f.name in non_negative and (value is None or value < 0):
                raise DrystackError(f"{name}: {shown(v)} is not an integer >= 0")
            if value is None:
                raise DrystackError(f"{name}: {shown(v)} is not an integer")
        elif isinstance(default, float):
            value = _number(v)
            if f.name in positive and (value is None or value <= 0):
                raise DrystackError(f"{name}: {shown(v)} is not a positive number")
            if f.name in non_negative and (value is None or value < 0):
                raise DrystackError(f"{name}: {shown(v)} is not a number >= 0")
            if value is None:
                raise DrystackError(f"{name}: {shown(v)} is not a finite number")
        elif isinstance(default, str):
            if f.name in choices and v not in choices[f.name]:
                raise DrystackError(
                    f"{name}: {shown(v)} is not one of {', '.join(choices[f.name])}"
                )
            if not isinstance(v, str):
                raise DrystackError(f"{name}: {shown(v)} is not a string")
            value = v
        else:
            value = v
        out[f.name] = value
    return out


def config_from_record(cls, record: Any, where: str, **checks):
    """``cls(**record_fields(cls, record, where, **checks))``; a ValueError of ``cls``'s own
    checks becomes a one-line DrystackError that names ``where``."""
    kwargs = record_fields(cls, record, where, **checks)
    try:
        return cls(**kwargs)
    except ValueError as e:
        raise DrystackError(f"{where}: {e}") from None


RETIRED_TAG = "lab-2026-12"
"""The git tag that holds the settings retired in issue 43, with their code and measurements."""


def settings_from_json(
    base,
    record: Any,
    where: str,
    checks: Mapping[type, Mapping[str, Any]] | None = None,
):
    """``base`` (a frozen dataclass of settings) with the fields ``record`` (a JSON object)
    sets; the fields it leaves out keep ``base``'s values. A field that is itself settings (a
    dataclass) is read the same way over ``base``'s value, so that a record may set one field
    of it; a value is checked against its field's type (bool, int, float, str, ``X | None``, a
    tuple of those, a nested dataclass), a number must be finite, and ``checks`` (by class: the
    ``positive``, ``non_negative`` and ``choices`` of :func:`record_fields`) add limits.

    A field the class has retired (its ``RETIRED``: name -> the value that turned it off, e.g.
    :attr:`drystack.planner.PlannerConfig.RETIRED`) is accepted at that value, as records
    written before hold it, and ignored.

    Raises:
        DrystackError: one line naming the first bad field: ``where.key: unknown field``, a
            retired field set on, a value not of its field's type or outside its limits, or
            the class's own check (a ValueError of its ``__post_init__``).
    """
    cls = type(base)
    if not isinstance(record, Mapping):
        raise DrystackError(f"{where}: {shown(record)} is not an object")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    retired = getattr(cls, "RETIRED", {})
    limits = (checks or {}).get(cls, {})
    changes = {}
    for key, value in record.items():
        name = f"{where}.{key}"
        if key not in names:
            if key in retired:
                if _same(value, retired[key]):
                    continue
                raise DrystackError(
                    f"{name}: {shown(value)}: this option was retired (it is in git tag "
                    f"{RETIRED_TAG}); only {shown(retired[key])}, off, is read"
                )
            raise DrystackError(f"{where}: unknown field {shown(key)}")
        changes[key] = _typed(hints[key], value, name, getattr(base, key), checks)
        _limit(key, changes[key], value, name, limits)
    try:
        return replace(base, **changes)
    except (TypeError, ValueError) as e:
        raise DrystackError(f"{where}: {e}") from None


def _same(value: Any, off: Any) -> bool:
    """Whether a recorded ``value`` is ``off`` (a number equal to it, not a bool for a number)."""
    if isinstance(off, bool) or off is None:
        return value is off
    return _number(value) is not None and not isinstance(value, bool) and value == off


def _limit(key: str, value: Any, raw: Any, name: str, limits: Mapping[str, Any]) -> None:
    if key in limits.get("positive", ()) and not (value is None or value > 0):
        raise DrystackError(f"{name}: {shown(raw)} is not positive")
    if key in limits.get("non_negative", ()) and not (value is None or value >= 0):
        raise DrystackError(f"{name}: {shown(raw)} is not >= 0")
    allowed = limits.get("choices", {}).get(key)
    if allowed is not None and value not in allowed:
        raise DrystackError(f"{name}: {shown(raw)} is not one of {', '.join(allowed)}")


def _typed(hint: Any, v: Any, name: str, current: Any, checks) -> Any:
    """``v`` read as a value of type ``hint`` (see :func:`settings_from_json`)."""
    origin, args = get_origin(hint), get_args(hint)
    if is_dataclass(hint):
        base = current if isinstance(current, hint) else hint()
        return settings_from_json(base, v, name, checks)
    if origin in (Union, UnionType):
        if v is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{name}: no reader for {hint}")
        return _typed(inner[0], v, name, current, checks)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            raise DrystackError(f"{name}: {shown(v)} is not a list")
        if len(args) == 2 and args[1] is Ellipsis:
            kinds = [args[0]] * len(v)
        elif len(args) == len(v):
            kinds = list(args)
        else:
            raise DrystackError(f"{name}: {shown(v)} is not a list of {len(args)}")
        return tuple(
            _typed(t, x, f"{name}[{i}]", None, checks) for i, (t, x) in enumerate(zip(kinds, v))
        )
    if hint is bool:
        if not isinstance(v, bool):
            raise DrystackError(f"{name}: {shown(v)} is not true or false")
        return v
    if hint is int:
        value = _integer(v)
        if value is None:
            raise DrystackError(f"{name}: {shown(v)} is not an integer")
        return value
    if hint is float:
        value = _number(v)
        if value is None:
            raise DrystackError(f"{name}: {shown(v)} is not a finite number")
        return value
    if hint is str:
        if not isinstance(v, str):
            raise DrystackError(f"{name}: {shown(v)} is not a string")
        return v
    raise TypeError(f"{name}: no reader for {hint}")
