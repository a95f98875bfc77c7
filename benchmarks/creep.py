"""Creep benchmark (issue 7): how far stones held by static friction drift in the engine, with
and without Bullet's friction anchors (:attr:`drystack.physics.PhysicsConfig.friction_anchor`).

Two measures, each anchored against not, in the same run:

- a 5 cm box on a plank tilted 10 / 20 / 30 deg, friction 0.4 and 0.8: how far it moves in its
  first second (settling, or sliding where the friction is below the slope's tangent) and in
  the nine seconds after (creep, where it sticks);
- a planned wall rebuilt from its plan (``--plan``; default the long wall of 120 blocks that
  ``benchmarks/speed.py --only-long-wall --long-wall-kind block`` plans with its setting
  ``<G5>, frozen, reseated``, planned here if it is not in results/speed-runs/), its first
  ``--courses`` courses with nothing added: the most any stone moves standing 2 s, and 8 s,
  and under the planner's commit tilt test (3 deg toward +x, +y, -x, -y, 0.5 s each, from the
  state after the 2 s).

    python benchmarks/creep.py [--plan PLAN] [--courses 5]

Prints Markdown tables and writes results/creep.json and results/creep.md.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh
from common import print_table, write_result

from drystack.argtypes import positive_int
from drystack.geometry import Pose, translation_distance
from drystack.physics import PhysicsConfig, World
from drystack.plan import load_plan
from drystack.planner import PlannerConfig, tilt_test
from drystack.stones import stone_from_mesh
from drystack.verify import planned_physics, rebuild

DIRECTION_NAMES = ("+x", "+y", "-x", "-y")
"""The directions of :func:`drystack.planner.tilt_test`'s tilts, in its order."""


def box_on_slope(deg: float, mu: float, anchor: bool) -> tuple[float, float]:
    """How far (m) a 5 cm box released on a plank tilted ``deg`` moves in 1 s, then in 9 s."""
    plank = stone_from_mesh(trimesh.creation.box([0.4, 0.2, 0.02]), "plank").with_physics(
        friction=mu
    )
    box = stone_from_mesh(trimesh.creation.box([0.05, 0.05, 0.05]), "box").with_physics(friction=mu)
    with World(PhysicsConfig(friction_anchor=anchor)) as w:
        q = trimesh.transformations.quaternion_from_euler(0, np.radians(deg), 0)[[1, 2, 3, 0]]
        tilt = Pose.from_arrays((0, 0, 0.1), q)
        w.add_stone(plank, tilt, static=True)
        start = Pose.from_arrays(tilt.p + tilt.rotation.apply([0, 0, 1]) * 0.0365, tilt.quat_xyzw)
        b = w.add_stone(box, start)
        steps = int(round(1.0 / w.config.timestep_s))
        w.step(steps)
        at_1s = w.pose(b)
        w.step(9 * steps)
        return translation_distance(start, at_1s), translation_distance(at_1s, w.pose(b))


def wall_creep(plan, courses: int, anchor: bool) -> dict:
    """The first ``courses`` courses of ``plan`` rebuilt (at its engine settings, anchors
    ``anchor``): the most any stone moves standing 2 s and 8 s, and in each tilt."""
    plan.steps[:] = [s for s in plan.steps if s.course < courses]
    physics = replace(planned_physics(plan), friction_anchor=anchor)
    with World(physics) as w:
        bodies = list(rebuild(w, plan).values())
        dt = physics.timestep_s
        start = {b: w.pose(b) for b in bodies}
        w.step(int(round(2.0 / dt)))
        stand_2s = max(w.moves(start).values())
        tilts = []
        config = replace(PlannerConfig(), physics=physics)  # the commit's tilt test
        tilt_test(w, bodies, lambda k, at: tilts.append(max(w.moves(at).values())) or True, config)
        w.step(int(round(6.0 / dt)))  # from the state after the 2 s, as the tilt test leaves it
        stand_8s = max(w.moves(start).values())
    return {
        "stones": len(bodies),
        "stand_2s_m": stand_2s,
        "stand_8s_m": stand_8s,
        "tilt_m": tilts,
    }


def default_plan() -> Path:
    """The long block wall's plan of speed.py's ``<G5>, frozen, reseated``, planned if it is
    not kept."""
    import speed

    from drystack.targets import Wall

    setting = (
        "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
        "reseated"
    )
    wall = Wall(length_m=1.0, courses=6)
    folder = speed.run_folder(setting, 1, wall, 480, speed.RUNS, "block")
    if not (folder / "plan.json").exists():
        speed.plan_one(setting, 1, wall, 120, 480, speed.RUNS, "block")
    return folder / "plan.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan", type=Path, help="a plan file (default: the long block wall)")
    ap.add_argument("--courses", type=positive_int, default=5, help="its first courses")
    args = ap.parse_args()
    t0 = time.perf_counter()
    slope_rows, slope = [], []
    for deg in (10.0, 20.0, 30.0):
        for mu in (0.4, 0.8):
            moved = {a: box_on_slope(deg, mu, a) for a in (False, True)}
            slope.append(
                {"slope_deg": deg, "friction": mu}
                | {
                    ("anchored" if a else "free"): {"first_s_m": m[0], "next_9s_m": m[1]}
                    for a, m in moved.items()
                }
            )
            slope_rows.append(
                [
                    f"{deg:g}",
                    f"{mu:g}",
                    "slides" if mu < np.tan(np.radians(deg)) else "sticks",
                    *(f"{moved[a][k] * 1e3:.3f}" for a in (False, True) for k in (0, 1)),
                ]
            )
    tables = [
        print_table(
            "A 5 cm box on a tilted plank (mm)",
            [
                "slope deg",
                "friction",
                "by friction",
                "1st s",
                "next 9 s",
                "1st s, anchored",
                "next 9 s, anchored",
            ],
            slope_rows,
        )
    ]
    path = args.plan or default_plan()
    plan = load_plan(path)
    walls = {a: wall_creep(load_plan(path), args.courses, a) for a in (False, True)}
    tables.append(
        print_table(
            f"A wall's first {args.courses} courses ({walls[False]['stones']} stones of "
            f"{plan.steps[0].stone.split('-')[0]}) rebuilt with nothing added: the most a stone "
            "moves (mm)",
            ["friction anchors", "stand 2 s", "stand 8 s", *(f"tilt {d}" for d in DIRECTION_NAMES)],
            [
                [
                    "on" if a else "off",
                    f"{w['stand_2s_m'] * 1e3:.2f}",
                    f"{w['stand_8s_m'] * 1e3:.2f}",
                    *(f"{t * 1e3:.2f}" for t in w["tilt_m"]),
                ]
                for a, w in walls.items()
            ],
        )
    )
    payload = {
        "slope": slope,
        "wall": {"plan": str(path), "courses": args.courses}
        | {("anchored" if a else "free"): w for a, w in walls.items()},
        "seconds": time.perf_counter() - t0,
    }
    out = write_result("creep", payload, "\n\n".join(tables))
    print(f"\nwrote {out} ({payload['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
