"""The plan as one self-contained web page: the structure in 3-D, coloured by course, and a
slider that steps through the placements (``drystack view``).

The page needs no network and no install to open: three.js (MIT licence, vendored from its npm
package by ``scripts/vendor-three.sh`` into ``vendor/three/``), the viewer's script and the
stones' meshes are in the file, gzip-compressed and base64-encoded, and unpacked by the browser
(``DecompressionStream``) into modules it imports from ``blob:`` URLs. Each stone's mesh is
decimated to at most ``max_faces`` triangles and its world coordinates rounded to 0.1 mm,
which keeps a 12-stone wall's page near 1 MB.

The URL's fragment ``#step=N`` opens the page at placement N (0: the bare ground, ``last``: the
whole structure); moving the slider updates it.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
from importlib import resources
from pathlib import Path

import numpy as np

from drystack.errors import DrystackError
from drystack.fileio import atomic_write_text, json_ready
from drystack.plan import Plan
from drystack.render import COURSE_COLOURS
from drystack.stones import Stone

MAX_FACES = 1500
"""Triangles a stone's mesh is decimated to, at most."""
QUANTUM_M = 1e-4
"""Vertex coordinates are stored as integer multiples of this."""
THREE_FILES = ("three.core.js", "three.module.js", "OrbitControls.js", "LICENSE", "VERSION")


def three_dir() -> Path:
    """The vendored three.js files.

    Raises:
        DrystackError: they are not there (``make setup`` vendors them).
    """
    folder = Path(str(resources.files(__package__).joinpath("vendor", "three")))
    missing = [n for n in THREE_FILES if not (folder / n).is_file()]
    if missing:
        raise DrystackError(
            f"drystack view needs three.js, which is not vendored yet ({folder / missing[0]} "
            "is missing): run make setup (or scripts/vendor-three.sh)"
        )
    return folder


def decimated(stone: Stone, max_faces: int = MAX_FACES) -> tuple[np.ndarray, np.ndarray]:
    """The stone's surface with at most ``max_faces`` triangles: (n, 3) float vertices in its
    frame, m, and (m, 3) int faces."""
    v, f = np.asarray(stone.vertices, dtype=float), np.asarray(stone.faces, dtype=np.int64)
    if len(f) <= max_faces:
        return v, f
    import fast_simplification

    v, f = fast_simplification.simplify(v, f, target_reduction=1.0 - max_faces / len(f))
    return np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64)


def page_data(plan: Plan, title: str, max_faces: int = MAX_FACES) -> dict:
    """What the page shows, JSON-ready: per placement the stone's mesh in the world (integer
    multiples of :data:`QUANTUM_M`), its course, role and the filter's set sizes."""
    steps = []
    for k, step in enumerate(plan.steps):
        v, f = decimated(plan.stones[step.stone], max_faces)
        world = step.pose.apply(v)
        steps.append(
            {
                "n": k + 1,
                "stone": step.stone,
                "course": step.course,
                "role": step.role,
                "filter_sizes": dict(step.filter_sizes),
                "trial": step.trial,
                "candidates": step.candidates,
                "position_m": [round(float(x), 4) for x in step.pose.position],
                "v": np.rint(world / QUANTUM_M).astype(np.int64).ravel().tolist(),
                "f": f.astype(np.int64).ravel().tolist(),
            }
        )
    m = plan.metrics or {}
    return json_ready(
        {
            "title": title,
            "target": plan.target,
            "quantum_m": QUANTUM_M,
            "colours": COURSE_COLOURS,
            "stones_per_course": plan.stones_per_course(),
            "height_m": m.get("height_m"),
            "steps": steps,
        }
    )


def _packed(text: str) -> str:
    # mtime=0: the same plan gives the same page, byte for byte
    return base64.b64encode(gzip.compress(text.encode("utf-8"), 9, mtime=0)).decode("ascii")


def page_html(plan: Plan, title: str = "drystack plan", max_faces: int = MAX_FACES) -> str:
    """The page (see the module's docstring) as one string."""
    three = three_dir()
    here = resources.files(__package__)
    template = here.joinpath("page.html").read_text(encoding="utf-8")
    payload = {
        "three-core": _packed((three / "three.core.js").read_text(encoding="utf-8")),
        "three-module": _packed((three / "three.module.js").read_text(encoding="utf-8")),
        "three-orbit": _packed((three / "OrbitControls.js").read_text(encoding="utf-8")),
        "viewer": _packed(here.joinpath("viewer.js").read_text(encoding="utf-8")),
        "plan-data": _packed(json.dumps(page_data(plan, title, max_faces), separators=(",", ":"))),
    }
    blocks = "\n".join(
        f'<script type="application/octet-stream" id="{k}">{v}</script>' for k, v in payload.items()
    )
    licence = (three / "LICENSE").read_text(encoding="utf-8").strip()
    version = (three / "VERSION").read_text(encoding="utf-8").strip()
    return (
        template.replace("{{title}}", html.escape(title))
        .replace("{{three_version}}", html.escape(version))
        .replace("{{three_licence}}", html.escape(licence).replace("--", "&#45;&#45;"))
        .replace("{{payload}}", blocks)
    )


def write_page(
    plan: Plan, path: str | Path, title: str = "drystack plan", max_faces: int = MAX_FACES
) -> Path:
    """Write :func:`page_html` of ``plan`` to ``path`` (atomically).

    Raises:
        DrystackError: the plan has no steps, or three.js is not vendored.
    """
    if not plan.steps:
        raise DrystackError(f"{title}: the plan has no steps (nothing to show)")
    return atomic_write_text(path, page_html(plan, title, max_faces))
