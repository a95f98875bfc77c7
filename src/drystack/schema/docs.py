"""The shipped JSON Schemas as Markdown (``docs/plan-format.md``): for each object of a format,
a table of its fields with their type, whether they are required, the values allowed (constants,
enums, bounds, lengths, patterns) and the schema's description (meaning and units).

Regenerate the page with ``python -m drystack.schema > docs/plan-format.md``; a test checks that
the committed page is what :func:`render_document` writes now, so it cannot drift from the schemas.
"""

from __future__ import annotations

import json

from drystack.schema import SCHEMAS, schema

COMMAND = "python -m drystack.schema > docs/plan-format.md"
FILES = {"drystack.plan/1": "plan.json", "drystack.stones/1": "stones.json"}
_BOUNDS = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}
_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", type(None): "null"}


def _resolve(node: dict, root: dict) -> dict:
    """``node`` with its local ``$ref`` merged in; the node's own keys (its description) win."""
    while "$ref" in node:
        target = root
        for part in node["$ref"].removeprefix("#/").split("/"):
            target = target[part]
        node = {**target, **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _type(node: dict, root: dict) -> str:
    """``string``, ``number[3]`` (exactly three), ``object[]``, ``string or null``, ..."""
    node = _resolve(node, root)
    if "const" in node:
        return _JSON_TYPES.get(type(node["const"]), "any")
    kind = node.get("type", "any")
    if kind == "array":
        n = node.get("minItems")
        size = n if n is not None and n == node.get("maxItems") else ""
        return f"{_type(node.get('items', {}), root)}[{size}]"
    return " or ".join(kind) if isinstance(kind, list) else kind


def _values(node: dict, root: dict) -> str:
    """The values a field may take, e.g. ``> 0``, ``"m"``, ``each >= -1.001, <= 1.001``."""
    node = _resolve(node, root)
    out = []
    if "const" in node:
        out.append(f"`{json.dumps(node['const'])}`")
    if "enum" in node:
        out.append("one of " + ", ".join(f"`{json.dumps(v)}`" for v in node["enum"]))
    out += [f"{sign} {node[k]:g}" for k, sign in _BOUNDS.items() if k in node]
    if node.get("minLength") == 1:
        out.append("non-empty")
    elif "minLength" in node:
        out.append(f"at least {node['minLength']} characters")
    if "maxLength" in node:
        out.append(f"at most {node['maxLength']} characters")
    if "pattern" in node:
        out.append(f"matches `{node['pattern']}`")
    if node.get("type") == "array":
        n, m = node.get("minItems"), node.get("maxItems")
        if n is not None and n != m:
            out.append(f"at least {n} item{'s' * (n != 1)}")
        if m is not None and n != m:
            out.append(f"at most {m} item{'s' * (m != 1)}")
        each = _values(node.get("items", {}), root)
        if each:
            out.append(f"each {each}")
    extra = node.get("additionalProperties")
    if isinstance(extra, dict):
        each = _values(extra, root)
        out.append(f"values: {_type(extra, root)}" + (f" {each}" if each else ""))
    return ", ".join(out)


def _objects(node: dict, path: str, root: dict, out: list) -> list[tuple[str, dict]]:
    """``(path, schema)`` of every object with listed fields at or under ``node``, in file order;
    an array's items are at ``path[]``."""
    node = _resolve(node, root)
    if node.get("type") == "array":
        return _objects(node.get("items", {}), f"{path}[]", root, out)
    if "properties" in node:
        out.append((path, node))
        for key, sub in node["properties"].items():
            _objects(sub, f"{path}.{key}" if path else key, root, out)
    return out


def _row(*cells: str) -> str:
    return "| " + " | ".join(" ".join(c.split()).replace("|", "\\|") for c in cells) + " |"


def render_markdown(fmt: str) -> str:
    """The schema of ``fmt`` (``drystack.plan/1``, ``drystack.stones/1``) as a Markdown section:
    its description, then per object (the top level, ``units``, ``steps[]``, ...) a table of
    field path, type, required, allowed values and description.

    Raises:
        KeyError: drystack ships no schema for ``fmt``.
    """
    root = schema(fmt)
    lines = [f"## `{fmt}` ({FILES.get(fmt, 'a file')})", "", root.get("description", ""), ""]
    for path, obj in _objects(root, "", root, []):
        required = set(obj.get("required", []))
        lines += [f"### `{path}`" if path else "### The top level", ""]
        if path and obj.get("description"):
            lines += [obj["description"], ""]
        lines += [_row("Field", "Type", "Required", "Values", "Description")]
        lines += [_row("---", "---", "---", "---", "---")]
        for key, sub in obj["properties"].items():
            node = _resolve(sub, root)
            field = f"{path}.{key}" if path else key
            values, kind = _values(node, root), _type(node, root)
            need = "yes" if key in required else "no"
            lines.append(_row(f"`{field}`", kind, need, values, node.get("description", "")))
        lines.append("")
    return "\n".join(lines)


def render_document() -> str:
    """``docs/plan-format.md``: a one-line header naming the command, then every shipped schema."""
    head = [
        f"<!-- Generated from src/drystack/schema/*.schema.json by `{COMMAND}`; do not edit. -->",
        "",
        "# drystack file formats",
        "",
        "The fields of drystack's plan files and stone-set manifests, as their JSON Schemas",
        "(shipped in `src/drystack/schema/`) define them; they allow fields they do not list.",
        "Required fields of an optional object are required when the object is present.",
        "",
    ]
    return "\n".join(head + [render_markdown(fmt) for fmt in SCHEMAS]).rstrip("\n") + "\n"
