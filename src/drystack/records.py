"""Settings read back from a file: a frozen config's fields from a JSON object, each value
checked against the type of its field's default, with a one-line error that names the field
and the value (``plan.json: parameters.planner.physics.timestep_s: 'fast' is not a positive
number``) instead of a silent default."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields, is_dataclass, replace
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


SETTINGS_FORMAT = 2
"""The version of the settings record a plan writes (its ``parameters.planner.format``): 2,
only the fields that differ from the settings class's defaults (:func:`to_record`); a record
without ``format`` (written before 2026-12-25) holds every field."""


def to_record(config, base=None) -> dict:
    """The fields of ``config`` (a frozen dataclass of settings) that differ from ``base``'s
    (default: its class's defaults), as JSON values: a field that is itself settings by its own
    fields that differ (left out where none do), a tuple as a list. Read back over the same
    defaults by :func:`from_json`."""
    if base is None:
        base = type(config)()
    out = {}
    for f in fields(config):
        value, default = getattr(config, f.name), getattr(base, f.name)
        if is_dataclass(value) and type(value) is type(default):
            nested = to_record(value, default)
            if nested:
                out[f.name] = nested
        elif value != default or type(value) is not type(default):
            out[f.name] = _json_value(value)
    return out


def check_format(value: Any, where: str) -> None:
    """A settings record's ``format`` (None: written before formats, every field recorded)
    that this drystack reads; a one-line error for another."""
    if value is not None and (_integer(value) is None or not 1 <= value <= SETTINGS_FORMAT):
        raise DrystackError(
            f"{where}: {shown(value)} is not a settings format this drystack reads "
            f"(1 to {SETTINGS_FORMAT}; a newer drystack wrote it?)"
        )


def _json_value(value: Any) -> Any:
    if isinstance(value, float) and math.isinf(value):  # JSON has no infinity
        return "inf" if value > 0 else "-inf"
    if is_dataclass(value):
        return {f.name: _json_value(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, (tuple, list)):
        return [_json_value(v) for v in value]
    return value


def config_from_record(cls, record: Any, where: str, **checks):
    """``cls``'s defaults with the fields ``record`` sets, read by :func:`from_json` (the one
    reader of recorded settings), ``checks`` (``positive``, ``non_negative``, ``choices``)
    added to the class's own :attr:`LIMITS`."""
    return from_json(cls, record, where, {cls: checks} if checks else None)


RETIRED_TAG = "lab-2026-12"
"""The git tag that holds the settings retired in issue 43, with their code and measurements."""


def from_json(
    base,
    record: Any,
    where: str,
    checks: Mapping[type, Mapping[str, Any]] | None = None,
):
    """``base`` (a frozen dataclass of settings, or such a class: its defaults) with the fields
    ``record`` (a JSON object) sets; the fields it leaves out keep ``base``'s values. This is
    the one reader of recorded settings (a plan's ``parameters``, ``--config``). A field that
    is itself settings (a dataclass) is read the same way over ``base``'s value, so that a
    record may set one field of it; a value is checked against its field's type (bool, int,
    float, str, ``X | None``, a tuple of those, a nested dataclass), a number must be finite,
    and the class's ``LIMITS`` and ``checks`` (by class: ``positive``, ``non_negative`` and
    ``choices``) add limits; a field its ``LIMITS`` name ``unbounded`` may be ``"inf"`` or
    ``"-inf"``.

    A field the class has retired (its ``RETIRED``: name -> the value that turned it off, e.g.
    :attr:`drystack.planner.PlannerConfig.RETIRED`) is accepted at that value, as records
    written before hold it, and ignored.

    Raises:
        DrystackError: one line naming the first bad field by its path: ``where.key: unknown
            field``, a retired field set on, a value not of its field's type or outside its
            limits, or the class's own check (a ValueError of its ``__post_init__``).
    """
    if isinstance(base, type):
        base = base()
    cls = type(base)
    if not isinstance(record, Mapping):
        raise DrystackError(f"{where}: {shown(record)} is not an object")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    retired = getattr(cls, "RETIRED", {})
    limits = _limits(cls, checks)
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
        if key in limits.get("unbounded", ()) and _infinite(value) is not None:
            changes[key] = _infinite(value)
            continue
        changes[key] = _typed(hints[key], value, name, getattr(base, key), checks)
        _limit(key, changes[key], value, name, limits)
    try:
        return replace(base, **changes)
    except (TypeError, ValueError) as e:
        raise DrystackError(f"{where}: {e}") from None


settings_from_json = from_json
"""The name :func:`from_json` had."""


def _limits(cls, checks: Mapping[type, Mapping[str, Any]] | None) -> dict:
    """The class's own ``LIMITS`` with those ``checks`` gives it."""
    own = dict(getattr(cls, "LIMITS", {}))
    for kind, value in (checks or {}).get(cls, {}).items():
        if kind == "choices":
            own["choices"] = {**own.get("choices", {}), **value}
        else:
            own[kind] = (*own.get(kind, ()), *value)
    return own


def _infinite(value: Any) -> float | None:
    """An infinite value as a record holds it (``"inf"``, ``"-inf"``, or JSON's non-standard
    ``Infinity``, which Python reads as a float), else None."""
    if isinstance(value, float) and math.isinf(value):
        return value
    return {"inf": math.inf, "-inf": -math.inf}.get(value) if isinstance(value, str) else None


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
    """``v`` read as a value of type ``hint`` (see :func:`from_json`)."""
    origin, args = get_origin(hint), get_args(hint)
    if is_dataclass(hint):
        base = current if isinstance(current, hint) else hint()
        return from_json(base, v, name, checks)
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
