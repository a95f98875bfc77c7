"""Settings read back from a file: a frozen config's fields from a JSON object, each value
checked against the type of its field's default, with a one-line error that names the field
and the value (``plan.json: parameters.planner.physics.timestep_s: 'fast' is not a positive
number``) instead of a silent default."""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import MISSING, fields
from typing import Any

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
