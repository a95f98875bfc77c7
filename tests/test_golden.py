"""A golden plan: the default (mason) planner's one-course wall on 24 generated shale stones,
seed 1, pinned step by step, so that a refactor that changes plans is caught.

A change that is meant to move plans regenerates the file (and says so in its commit):
``DRYSTACK_REGENERATE_GOLDEN=1 python -m pytest tests/test_golden.py``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh
from drystack.targets import Wall
from drystack.walls.mason import MasonConfig, plan_mason_wall

GOLDEN = Path(__file__).parent / "golden" / "mason-wall-1-course.json"


def _steps() -> list[dict]:
    stones = [stone_from_mesh(generate_mesh("shale", 1, i), f"shale-{i:03d}") for i in range(24)]
    plan = plan_mason_wall(stones, Wall(courses=1), MasonConfig(), seed=1)
    return [
        {
            "stone": s.stone,
            "course": s.course,
            "role": s.role,
            "position_m": [float(v) for v in s.pose.position],
            "quaternion_xyzw": [float(v) for v in s.pose.quat_xyzw],
        }
        for s in plan.steps
    ]


def test_the_default_planner_lays_the_golden_course():
    steps = _steps()
    if os.environ.get("DRYSTACK_REGENERATE_GOLDEN"):
        GOLDEN.write_text(json.dumps(steps, indent=1) + "\n")
    golden = json.loads(GOLDEN.read_text())
    assert [(s["stone"], s["course"], s["role"]) for s in steps] == [
        (s["stone"], s["course"], s["role"]) for s in golden
    ]
    assert len(steps) >= 3
    for got, want in zip(steps, golden, strict=True):
        # a micrometre and a microradian: the same plan (bit for bit on one machine), whatever
        # the last bits of another CPU's arithmetic
        np.testing.assert_allclose(got["position_m"], want["position_m"], rtol=0, atol=1e-6)
        np.testing.assert_allclose(
            got["quaternion_xyzw"], want["quaternion_xyzw"], rtol=0, atol=1e-6
        )
