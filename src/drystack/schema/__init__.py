"""JSON Schemas of drystack's file formats, shipped with the package, and validation with
one-line errors.

``plan.schema.json`` describes ``drystack.plan/1`` (``plan.json``), ``stones.schema.json``
``drystack.stones/1`` (a stone set's ``stones.json``). :func:`validate` checks a loaded
document and raises a :class:`~drystack.errors.DrystackError` that names the first bad field
in the file's own order, e.g. ``plan.json: steps[1].quat_xyzw: [0, 0, 0] is too short``.
The schemas check form (types, required fields, ranges); what needs more than one field
(a step's stone is in the stone list, a quaternion has unit norm, a mesh file exists and is
unchanged) stays with the loaders. :mod:`drystack.schema.docs` renders the schemas as Markdown
(``python -m drystack.schema > docs/plan-format.md``).
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

from drystack.errors import DrystackError

SCHEMAS = {"drystack.plan/1": "plan.schema.json", "drystack.stones/1": "stones.schema.json"}


@functools.cache
def schema(fmt: str) -> dict:
    """The JSON Schema (a dict) of the format ``fmt`` (``drystack.plan/1``, ``drystack.stones/1``).

    Raises:
        KeyError: drystack ships no schema for ``fmt``.
    """
    text = resources.files(__package__).joinpath(SCHEMAS[fmt]).read_text(encoding="utf-8")
    return json.loads(text)


@functools.cache
def _validator(fmt: str):
    from jsonschema import Draft202012Validator

    s = schema(fmt)
    Draft202012Validator.check_schema(s)
    return Draft202012Validator(s)


def field_name(path) -> str:
    """A JSON path (keys and indices) as one name: ``steps[1].quat_xyzw``; ``(top level)`` for
    the document itself."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _document_order(data: Any, path) -> tuple:
    """A sort key that puts ``path`` where its field stands in the file (keys in their order)."""
    key, node = [], data
    for p in path:
        if isinstance(node, dict):
            key.append(list(node).index(p) if p in node else len(node))
        else:
            key.append(p if isinstance(p, int) else 0)
        try:
            node = node[p]
        except (KeyError, IndexError, TypeError):
            node = None
    return tuple(key)


def _describe(error) -> str:
    if error.validator == "required":
        missing = [k for k in error.validator_value if k not in error.instance]
        return f"missing field '{missing[0]}'" if missing else error.message
    if error.validator == "additionalProperties":
        known = error.schema.get("properties", {})
        unknown = [k for k in error.instance if k not in known]
        return f"unknown field {unknown[0]!r}" if unknown else error.message
    if error.validator == "const":
        return f"must be {error.validator_value!r}, not {error.instance!r}"
    if error.validator == "type":
        kinds = error.validator_value
        kinds = " or ".join(kinds) if isinstance(kinds, list) else kinds
        return f"has the wrong type ({type(error.instance).__name__}; the schema wants {kinds})"
    return error.message


def problems(data: Any, fmt: str) -> list[str]:
    """Every schema violation of ``data`` as ``field: what is wrong``, in the file's order."""
    errors = list(_validator(fmt).iter_errors(data))
    errors.sort(key=lambda e: (_document_order(data, e.absolute_path), e.validator == "required"))
    return [f"{field_name(e.absolute_path)}: {_short(_describe(e))}" for e in errors]


def _short(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())  # one line, whatever the value printed
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate(data: Any, fmt: str, where: str) -> None:
    """Check ``data`` (a loaded JSON document) against the schema of ``fmt``.

    Raises:
        DrystackError: ``where: <first bad field>: <what is wrong> (schema fmt)``, one line.
    """
    found = problems(data, fmt)
    if found:
        more = f"; {len(found) - 1} more" if len(found) > 1 else ""
        raise DrystackError(f"{where}: {found[0]} (schema {fmt}{more})")
