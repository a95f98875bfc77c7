"""docs/plan-format.md is the shipped schemas rendered (issue 44, "the docs render it"): the
committed page equals what the renderer writes now, and it lists every required field."""

import io
import runpy
import sys
from pathlib import Path

from drystack.schema import schema
from drystack.schema.docs import COMMAND, render_document, render_markdown

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "plan-format.md"


def required_fields(node: dict, root: dict, path: str = "") -> list[str]:
    """Every required field's path (``steps[].quat_xyzw``), walked here independently of the
    renderer: local ``$ref`` followed, an array's items at ``path[]``."""
    while "$ref" in node:
        node = root["$defs"][node["$ref"].removeprefix("#/$defs/")]
    if node.get("type") == "array":
        return required_fields(node.get("items", {}), root, f"{path}[]")
    found = []
    for key, sub in node.get("properties", {}).items():
        field = f"{path}.{key}" if path else key
        if key in node.get("required", []):
            found.append(field)
        found += required_fields(sub, root, field)
    return found


def test_the_committed_page_is_what_the_renderer_writes():
    text = PAGE.read_text(encoding="utf-8")
    assert text == render_document(), f"docs/plan-format.md is stale: run `{COMMAND}`"
    assert text.splitlines()[0].startswith("<!-- Generated") and COMMAND in text.splitlines()[0]


def test_the_module_prints_the_page(monkeypatch):
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8")
    monkeypatch.setattr(sys, "stdout", out)
    runpy.run_module("drystack.schema", run_name="__main__")
    out.flush()
    assert out.buffer.getvalue().decode("utf-8") == PAGE.read_text(encoding="utf-8")


def test_every_required_field_of_the_plan_schema_is_in_the_page():
    text = PAGE.read_text(encoding="utf-8")
    start = text.index("## `drystack.plan/1`")
    text = text[start : text.index("\n## ", start)]  # the plan's section (stones[] is in both)
    fields = required_fields(schema("drystack.plan/1"), schema("drystack.plan/1"))
    assert {"format", "target.type", "stones[].mass_kg", "steps[].quat_xyzw"} <= set(fields)
    rows = {line.split(" | ")[0].removeprefix("| "): line for line in text.splitlines()}
    for field in fields:
        row = rows.get(f"`{field}`")
        assert row is not None, f"{field} is not in docs/plan-format.md"
        assert row.split(" | ")[2] == "yes", row


def test_a_row_shows_type_bounds_and_units():
    page = render_markdown("drystack.plan/1")
    assert "| `stones[].inertia_kg_m2` | number[3] | yes | each > 0 | Principal moments" in page
    assert "| `steps[].quat_xyzw` | number[4] | yes | each >= -1.001, <= 1.001 |" in page
    assert "kg m^2" in page and "### `steps[]`" in page
    assert "| `stones[].mass` | number | no | > 0 | Mass, kg" in render_markdown(
        "drystack.stones/1"
    )
