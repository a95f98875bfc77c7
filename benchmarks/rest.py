"""The rest check (issue 8): how many accepted candidates are not at rest, with and without it.

Structures: towers of 0 to K shale stones, planned by the paper's tower filter (seeds 1..N),
rebuilt in a fresh world from the plan and left to settle 1 s. Over each, two stones that are
not in the tower are released over the tower's footprint (Algorithm 1, flat orientations, 6 per
position) under three feasible tests:

- ``paper``: the paper's test alone (speeds under thresholds for 10 steps, not moved more
  than 3 cm / 45 deg), no hold, no limit on how far the structure moves;
- ``paper + hold``: and then at rest for ``hold_steps`` more steps (drift <= 2 mm, rotation
  <= 2 deg): the rest check;
- ``default``: drystack's test (the hold, the structure limits, early exits).

Every accepted pose is then replayed and the world run a further 2 s: a *false accept* is a
pose whose stone then moves more than 2 mm or 2 deg, or moves a stone under it more than 2 mm.
Prints a Markdown table and writes results/rest.{json,md}.

    .venv/bin/python benchmarks/rest.py --towers 6 --height 3
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import print_table, write_result  # noqa: E402

from drystack.feasible import FeasibleConfig, feasible_poses, place  # noqa: E402
from drystack.geometry import rotation_angle, translation_distance  # noqa: E402
from drystack.physics import World  # noqa: E402
from drystack.policies import TowerFilter  # noqa: E402
from drystack.stonegen import generate_mesh  # noqa: E402
from drystack.stones import stone_from_mesh  # noqa: E402
from drystack.targets import Tower  # noqa: E402
from drystack.towers import TowerConfig, plan_tower  # noqa: E402

DRIFT_M = 0.002
ROTATION_DEG = 2.0
AFTER_S = 2.0


def settings(base: FeasibleConfig) -> dict[str, FeasibleConfig]:
    paper = replace(
        base,
        hold_steps=0,
        max_structure_shift_m=float("inf"),
        max_structure_rotation_deg=float("inf"),
        early_exit_factor=float("inf"),
    )
    return {
        "paper": paper,
        "paper + hold": replace(paper, hold_steps=base.hold_steps),
        "default": base,
    }


def false_accept(world: World, stone, fp, config: FeasibleConfig) -> bool:
    """Replay ``fp`` and run the world ``AFTER_S``: whether the stone (or one under it) moves."""
    state = world.save_state()
    try:
        place(world, stone, fp, config)
        body = world.body(stone)
        others = [b for b in world.placed() if b != body]
        before = {b: world.pose(b) for b in others}
        world.step(int(round(AFTER_S / world.config.timestep_s)))
        now = world.pose(body)
        moved = (
            translation_distance(fp.pose, now) > DRIFT_M
            or np.degrees(rotation_angle(fp.pose, now)) > ROTATION_DEG
        )
        return moved or not world.held_still(before, DRIFT_M)
    finally:
        world.restore_state(state)
        world.park(world.body(stone))
        world.remove_state(state)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--towers", type=int, default=6, help="towers (seeds 1..N)")
    ap.add_argument("--height", type=int, default=3, help="structures of 0..HEIGHT stones")
    ap.add_argument("--probes", type=int, default=2, help="stones released over each structure")
    args = ap.parse_args()
    stones = [stone_from_mesh(generate_mesh("shale", 1, i), f"shale-{i:03d}") for i in range(23)]
    tower = Tower(max_stones=args.height)
    base = TowerConfig().feasible
    tests = settings(base)
    stats = {name: {"tried": 0, "accepted": 0, "false": 0, "seconds": 0.0} for name in tests}
    per_structure = []
    for seed in range(1, args.towers + 1):
        plan = plan_tower(stones, tower, TowerFilter(), TowerConfig(), seed=seed)
        used = {s.stone for s in plan.steps}
        spare = [s for s in stones if s.id not in used]
        probes = [spare[i] for i in np.random.default_rng(seed).permutation(len(spare))]
        for k in range(len(plan.steps) + 1):
            with World(TowerConfig().physics) as world:
                for s in stones:
                    world.body(s)
                for st in plan.steps[:k]:
                    world.add_stone(plan.stones[st.stone], st.pose)
                world.step(int(round(1.0 / world.config.timestep_s)))
                top = plan.steps[k - 1].pose.p[:2] if k else None
                region = tower.region(top)
                for j, stone in enumerate(probes[: args.probes]):
                    for name, config in tests.items():
                        rng = np.random.default_rng([seed, k, j])
                        t0 = time.perf_counter()
                        run = feasible_poses(world, stone, region, config, rng)
                        stats[name]["seconds"] += time.perf_counter() - t0
                        bad = int(sum(false_accept(world, stone, fp, config) for fp in run.poses))
                        stats[name]["tried"] += run.tried
                        stats[name]["accepted"] += len(run.poses)
                        stats[name]["false"] += bad
                        per_structure.append(
                            {
                                "seed": seed,
                                "k": k,
                                "stone": stone.id,
                                "test": name,
                                "tried": run.tried,
                                "accepted": len(run.poses),
                                "false": bad,
                            }
                        )
        print(
            f"tower {seed}: {len(plan.steps)} stones, structures 0..{len(plan.steps)} done",
            flush=True,
        )
    header = [
        "feasible test",
        "candidates",
        "accepted",
        "acceptance",
        "false accepts",
        "false-accept rate",
        "ms / candidate",
    ]
    rows = []
    for name, s in stats.items():
        rate = s["false"] / s["accepted"] if s["accepted"] else float("nan")
        rows.append(
            [
                name,
                s["tried"],
                s["accepted"],
                f"{s['accepted'] / s['tried']:.1%}",
                s["false"],
                f"{rate:.1%}",
                f"{1e3 * s['seconds'] / s['tried']:.1f}",
            ]
        )
    table = print_table(
        f"Accepted candidates not at rest {AFTER_S:g} s later (> {DRIFT_M * 1e3:g} mm or "
        f"> {ROTATION_DEG:g} deg), on towers of 0-{args.height} shale stones",
        header,
        rows,
    )
    write_result("rest", {"stats": stats, "structures": per_structure}, table)


if __name__ == "__main__":
    main()
