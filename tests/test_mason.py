"""The mason's wall planner, its course layout and the wall-quality figures."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest
import trimesh

from drystack.geometry import Pose
from drystack.plan import Plan, Step, load_plan, save_plan
from drystack.stones import stone_from_mesh
from drystack.targets import Wall
from drystack.verify import verify
from drystack.walls.layout import Bed, LayoutConfig, joint_miss, layout, lays
from drystack.walls.quality import openings, placed_stones, quality, tilt_margin_deg


def box(x: float, y: float, z: float, name: str):
    return stone_from_mesh(trimesh.creation.box((x, y, z)), name)


def test_a_box_lies_flat_as_a_stretcher_and_as_a_header():
    stone = box(0.08, 0.05, 0.03, "b")
    found = lays(stone)
    assert found, "a box has flat lays"
    for lay in found:
        assert lay.height_m == pytest.approx(0.03, abs=1e-3)
        assert lay.top_flat == pytest.approx(1.0, abs=0.05)
        if lay.header:
            assert (lay.length_m, lay.width_m) == pytest.approx((0.05, 0.08), abs=1e-3)
        else:
            assert (lay.length_m, lay.width_m) == pytest.approx((0.08, 0.05), abs=1e-3)


def flat_bed(x0=-0.02, x1=0.4):
    return Bed(x0, 0.002, np.zeros(int((x1 - x0) / 0.002)))


def test_a_layout_closes_the_course_with_stones_laid_once():
    stones = [box(0.06 + 0.005 * k, 0.05, 0.03, f"b{k}") for k in range(8)]
    items = [lay for s in stones for lay in lays(s)]
    out = layout(items, 0.0, 0.32, flat_bed(), 0.03, [], LayoutConfig(), joint_at_start=False)
    ids = [s.lay.stone.id for s in out.slots]
    assert len(ids) == len(set(ids))
    assert out.slots[0].x_lo_m == pytest.approx(0.0)
    assert out.opening_m <= LayoutConfig().close_under_m
    for a, b in zip(out.slots, out.slots[1:]):
        assert b.x_lo_m == pytest.approx(a.x_hi_m + LayoutConfig().joint_m)


def test_a_layout_breaks_joint_with_the_course_below():
    stones = [box(0.05 + 0.004 * k, 0.05, 0.03, f"b{k}") for k in range(12)]
    items = [lay for s in stones for lay in lays(s)]
    below = [(0.079, 0.081), (0.159, 0.161), (0.239, 0.241)]
    out = layout(items, 0.0, 0.32, flat_bed(), 0.03, below, LayoutConfig(), joint_at_start=False)
    inner = [s.x_hi_m for s in out.slots[:-1]]
    assert inner and np.all(joint_miss(np.array(inner), below, 0.02) == 0.0)


def test_a_layout_prefers_stones_that_fill_their_bed_to_the_line():
    thin = [box(0.08, 0.05, 0.02, f"t{k}") for k in range(4)]
    thick = [box(0.08, 0.05, 0.04, f"k{k}") for k in range(4)]
    items = [lay for s in thin + thick for lay in lays(s)]
    out = layout(items, 0.0, 0.16, flat_bed(), 0.04, [], LayoutConfig(), joint_at_start=False)
    assert out.slots and all(s.lay.stone.id.startswith("k") for s in out.slots)


def boxes_plan(spans, height=0.03, width=0.06):
    """A one-course plan of boxes lying at ``spans`` (x intervals) on the ground."""
    stones, steps = {}, []
    for k, (lo, hi) in enumerate(spans):
        s = box(hi - lo, width, height, f"b{k}")
        stones[s.id] = s
        steps.append(Step(s.id, Pose((0.5 * (lo + hi), 0.0, 0.5 * height), (0, 0, 0, 1)), 0))
    wall = Wall(length_m=0.32, thickness_m=0.07, courses=1)
    return Plan(wall.to_json(), stones, steps, 0), wall


def test_the_quality_figures_of_a_course_of_boxes():
    plan, wall = boxes_plan([(0.0, 0.1), (0.12, 0.2), (0.2, 0.3)])
    q = quality(plan, wall)
    assert q["stones_per_course"] == [3] and q["complete"]
    volume = (0.1 + 0.08 + 0.1) * 0.06 * 0.03
    assert q["filling_ratio"] == pytest.approx(volume / (0.32 * 0.07 * 0.03), rel=1e-3)
    assert q["widest_opening_m"] == pytest.approx(0.02, abs=1e-4)
    assert q["levelness_m"] == pytest.approx(0.0, abs=1e-6)
    spans = openings(wall, placed_stones(plan))
    assert spans == pytest.approx([0.0, 0.02, 0.0, 0.02], abs=1e-4)


def test_the_tilt_margin_of_a_slender_block_is_where_it_tips():
    # a 2 x 2 x 10 cm block tips over its edge at atan(1 / 5) = 11.3 deg
    s = box(0.02, 0.02, 0.10, "tall")  # its frame's x along its length: stood up on end
    up = (0.0, float(np.sin(np.pi / 4)), 0.0, float(np.cos(np.pi / 4)))
    plan = Plan(Wall().to_json(), {"tall": s}, [Step("tall", Pose((0.1, 0, 0.05), up))], 0)
    margin = tilt_margin_deg(plan, resolution_deg=0.5)
    assert 8.0 <= margin <= 11.5


@pytest.fixture(scope="module")
def small_wall(tmp_path_factory):
    from drystack.plan import stage_stones
    from drystack.stonegen import generate_mesh
    from drystack.walls.mason import plan_mason_wall

    folder = tmp_path_factory.mktemp("mason")
    stones = [stone_from_mesh(generate_mesh("block", 4, i), f"block-{i:03d}") for i in range(10)]
    stones = stage_stones(stones, folder)
    wall = Wall(length_m=0.2, courses=2)
    plan = plan_mason_wall(stones, wall, seed=2)
    return plan, wall, stones, folder


def test_a_mason_wall_has_its_courses_and_stands_rebuilt_from_its_file(small_wall):
    plan, wall, _, folder = small_wall
    assert [n >= 2 for n in plan.stones_per_course()] == [True, True]
    loaded = load_plan(save_plan(plan, folder / "plan.json"))
    assert verify(loaded, 5.0, 0.01).passed
    first = [s for s in plan.steps if s.course == 0]
    assert first[0].role == "corner" and first[1].role == "corner"
    # the stones lie inside the wall's length (a corner may stand out by a few mm)
    for p in placed_stones(plan):
        assert wall.x0_m - 0.005 <= p.x_range[0] and p.x_range[1] <= wall.x1_m + 0.005


def test_the_same_seed_plans_the_same_mason_wall(small_wall):
    from drystack.walls.mason import plan_mason_wall

    plan, wall, stones, _ = small_wall
    again = plan_mason_wall(stones, wall, seed=2)
    assert [s.to_json() for s in again.steps] == [s.to_json() for s in plan.steps]


def test_drystack_wall_lists_its_variants_and_refuses_an_unknown_one(capsys):
    from drystack.cli import main

    assert main(["wall", "--list-variants"]) == 0
    listed = capsys.readouterr().out
    assert "paper" in listed and "mason" in listed and "greedy" in listed
    assert main(["wall", "--variant", "telepathy", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert "unknown wall variant 'telepathy'" in err and "Traceback" not in err


def test_drystack_wall_refuses_an_out_that_is_a_file(tmp_path, capsys):
    from drystack.cli import main

    f = tmp_path / "plan.txt"
    f.write_text("not a folder")
    assert main(["wall", "--generate", "shale:8", "--out", str(f)]) == 2
    assert "is a file" in capsys.readouterr().err
    assert f.read_text() == "not a folder"


def test_drystack_verify_json_reports_the_wall_quality(small_wall, tmp_path, capsys):
    from drystack.cli import main

    plan, *_ = small_wall
    path = save_plan(plan, tmp_path / "plan.json")
    assert main(["verify", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    q = out["quality"]
    assert q["stones_per_course"] == plan.stones_per_course()
    assert q["tilt_margin_deg"] > 0 and 0 < q["filling_ratio"] < 1


def test_drystack_wall_refuses_a_greedy_setting_without_its_variant(tmp_path, capsys):
    import json

    from drystack.cli import main

    out, config = tmp_path / "w", tmp_path / "greedy.json"
    config.write_text(json.dumps({"support": {"method": "contacts"}}))
    args = ["wall", "--generate", "shale:8", "--config", str(config), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown field 'support'" in err and "--variant greedy" in err and "\n" not in err
    assert not out.exists()


def test_drystack_wall_reads_the_mason_settings_from_a_file(tmp_path, capsys, monkeypatch):
    import json

    import drystack.walls.mason as mason
    from drystack.cli import main
    from drystack.walls.mason import MasonConfig

    seen = []

    class Stop(Exception):
        pass

    def capture(stones, wall, config, **kwargs):
        seen.append((wall, config))
        raise Stop

    monkeypatch.setattr(mason, "plan_mason_wall", capture)
    record = MasonConfig().to_json()  # as a mason plan records it, "planner": "mason" in it
    record["choices"] = 4
    record["layout"] = {"beam": 12}
    record["settle"] = {"reseed": False, "screen_factor": 1}  # retired, off: as old plans have
    config = tmp_path / "mason.json"
    config.write_text(json.dumps(record | {"wall": {"length_m": 0.4}}))
    with pytest.raises(Stop):
        main(["wall", "--generate", "shale:8", "--config", str(config), "--out", str(tmp_path)])
    wall, got = seen[-1]
    assert got.choices == 4 and got.layout.beam == 12 and got.layout.joint_m == 0.002
    assert got.settle == MasonConfig().settle and wall.length_m == 0.4
    assert main(["wall", "--variant", "greedy", "--config", str(config), "--out", "x"]) == 2
    assert "settings of the mason planner" in capsys.readouterr().err


def test_the_mason_settings_at_another_engine_rate_last_as_long():
    from drystack.walls.mason import MasonConfig

    base = MasonConfig()
    fast = base.at_rate(480.0)
    assert fast.physics.timestep_s == pytest.approx(1 / 480)
    assert fast.settle.hold_steps == 2 * base.settle.hold_steps
    assert fast.stand_s == base.stand_s and fast.to_json()["physics"]["timestep_s"] == 1 / 480


def test_a_stone_is_released_over_the_middle_of_the_stones_below():
    from drystack.physics import World
    from drystack.targets import PlacedStone
    from drystack.walls.mason import MasonConfig, MasonPlanner

    stones = [box(0.1, 0.05, 0.03, f"b{i}") for i in range(8)]
    planner = MasonPlanner(stones, Wall(length_m=0.2, courses=2), MasonConfig(), seed=0)
    planner.placed = {}
    with World(planner.config.physics) as world:
        planner.world = world
        # course 1: one box 4 mm off the wall's middle line, one 20 mm off the other way
        for i, (x, y) in enumerate([(0.05, 0.004), (0.15, -0.02)]):
            body = world.body(stones[i])
            pose = Pose.from_arrays([x, y, 0.015], [0, 0, 0, 1])
            world.set_pose(body, pose)
            planner.placed[body] = PlacedStone.at(body, stones[i], pose, 0, "middle")
        planner.course_now = 0
        assert planner._bed_middle(0.0, 0.1) == 0.0  # the first course: the ground
        planner.course_now = 1
        assert planner._bed_middle(0.0, 0.1) == pytest.approx(0.004)
        # the second box lies too far off the line: the release stops 10 mm from it
        assert planner._bed_middle(0.1, 0.2) == pytest.approx(-0.01)
        # over both, 3 cm on the first and 2 cm on the second: weighted by what lies under
        middle = (0.03 * 0.004 + 0.02 * -0.02) / 0.05
        assert planner._bed_middle(0.07, 0.12) == pytest.approx(middle)


def test_a_placement_where_no_stone_stands_is_tried_again_farther_in():
    """Where no release of a placement stays, the same layout's stone is released once more,
    every release ``second_try_m`` farther in from the wall's end; one placement is recorded,
    and its layouts are searched once."""
    from drystack.walls.layout import Layout, Slot
    from drystack.walls.mason import MasonConfig, MasonPlanner

    class Recorder(MasonPlanner):
        def _layouts(self, start, end, side):
            self.searched += 1
            lay = lays(self.stones[0])[0]
            slots = (Slot(lay, 0.0, 0.1, 0.0), Slot(lay, 0.102, 0.202, 0.0))
            return [Layout(slots, start, end, 0.0, 0.0)]

        def _release(self, lay, xs, course, side, start, end, record):
            self.released.append(list(xs))
            return []  # nothing stays

    stones = [box(0.1, 0.05, 0.03, f"b{i}") for i in range(8)]
    for second, releases in ((MasonConfig().second_try_m, 2), (0.0, 1)):
        planner = Recorder(stones, Wall(courses=2), MasonConfig(second_try_m=second), seed=0)
        planner.placements, planner.released, planner.searched = [], [], 0
        assert planner._place(0, "corner", 0.0, 0.32, "left") is None
        assert len(planner.released) == releases and planner.searched == 1
        assert len(planner.placements) == 1
        lay = lays(stones[0])[0]
        first = [-lay.x_lo_m + inset for inset in MasonConfig().insets_m]
        assert planner.released[0] == pytest.approx(first)
        if releases == 2:
            assert planner.released[1] == pytest.approx([x + second for x in first])


@dataclass(frozen=True)
class _NoMiddle:
    """A commit check that refuses every stone whose CoM lies in the wall's middle third."""

    name: str = "middle"

    def failure(self, context) -> str | None:
        x = context.world.pose(context.body).p[0]
        return self.name if 0.07 < x < 0.13 else None


def test_a_course_laid_again_asks_the_engine_nothing_twice_and_plans_the_same(monkeypatch):
    """A course left short is laid again from the same structure (and the course below it,
    for another bed): its releases and commit checks there are answered from what the engine
    said the first time, and the plan is the one the engine, asked every time, gives."""
    from drystack.walls import mason

    class Forget(dict):
        def __setitem__(self, key, value):
            pass

    class Forgotten(dict):
        def setdefault(self, key, default=None):
            return Forget(), Forget()

    class Forgetful(mason.MasonPlanner):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self._memo = Forgotten()

    sent: list = []
    real = mason.evaluate_starts

    def counted(world, stone, starts, *args, **kwargs):
        sent.append((world.snapshot(), tuple(starts)))
        return real(world, stone, starts, *args, **kwargs)

    monkeypatch.setattr(mason, "evaluate_starts", counted)
    stones = [box(0.05 + 0.01 * (i % 4), 0.05, 0.03 + 0.002 * i, f"b{i}") for i in range(10)]
    wall = Wall(length_m=0.2, courses=2)
    config = mason.MasonConfig(choices=2)
    asked, plans = [], []
    for cls in (mason.MasonPlanner, Forgetful):
        sent.clear()
        plans.append(cls(stones, wall, config, seed=1, checks=[_NoMiddle()]).plan())
        asked.append(list(sent))
    assert plans[0].metrics["course_retries"], "the courses are short and laid again"
    assert len(set(asked[0])) == len(asked[0]), "nothing asked twice"
    assert len(asked[1]) > len(asked[0]), "asked every time, the engine is asked again"
    assert [s.to_json() for s in plans[0].steps] == [s.to_json() for s in plans[1].steps]
    assert plans[0].steps, "the corners are laid"


@dataclass(frozen=True)
class _NoLeftEnd:
    """A commit check that refuses every stone whose CoM lies within 60 mm of the wall's left
    end."""

    name: str = "left end"

    def failure(self, context) -> str | None:
        return self.name if context.world.pose(context.body).p[0] < 0.06 else None


def test_a_course_whose_left_corner_does_not_stand_is_laid_from_its_right_end():
    """Where no corner stone stands at the left end, the course is laid from the right corner
    back toward the left end, each stone against its right-hand neighbour, and the shortfall
    names the left end."""
    from drystack.walls.mason import MasonConfig, MasonPlanner

    stones = [box(0.05 + 0.004 * (i % 3), 0.05, 0.03, f"b{i}") for i in range(8)]
    wall = Wall(length_m=0.2, courses=1)
    plan = MasonPlanner(stones, wall, MasonConfig(choices=2), seed=1, checks=[_NoLeftEnd()]).plan()
    roles = [s.role for s in plan.steps]
    spans = [s.features["x_range_m"] for s in plan.steps]
    assert roles[0] == "corner" and len(roles) >= 2, "the right corner and a stone beside it"
    assert spans[0][1] > wall.x1_m - 0.02, "the first stone is the right corner"
    for right, left in zip(spans, spans[1:]):
        assert left[1] <= right[0], "each stone lies left of the one before"
    assert any("left end" in m for m in plan.metrics["shortfalls"])


@dataclass(frozen=True)
class _NoLeftMiddle:
    """A commit check that refuses every stone whose CoM lies 60-125 mm along the wall."""

    name: str = "left middle"

    def failure(self, context) -> str | None:
        return self.name if 0.06 < context.world.pose(context.body).p[0] < 0.125 else None


def test_a_course_goes_on_from_the_gaps_other_end_where_a_middle_stone_does_not_stand():
    """Where no middle stone stands against its left-hand neighbour, the course goes on from
    the gap's other end: the next stone is laid against the right corner."""
    from drystack.walls.mason import MasonConfig, MasonPlanner

    stones = [box(0.05 + 0.003 * (i % 3), 0.05, 0.03, f"b{i}") for i in range(8)]
    wall = Wall(length_m=0.26, courses=1)
    config = MasonConfig(choices=2, course_retries=0)
    plan = MasonPlanner(stones, wall, config, seed=1, checks=[_NoLeftMiddle()]).plan()
    corners = [s.features["x_range_m"] for s in plan.steps if s.role == "corner"]
    middles = [s.features["x_range_m"] for s in plan.steps if s.role == "middle"]
    assert len(corners) == 2 and middles, "both corners, and a middle stone after all"
    right = max(corners, key=lambda span: span[0])
    assert any(right[0] - m[1] < 0.01 for m in middles), "laid against the right corner"
    refused = [s for s in plan.steps if 0.06 < s.pose.p[0] < 0.125]
    assert not refused, "none where the check refuses stones"


class _FirstBedRefused:
    """A commit check refusing every stone of the second course laid on the first bed the
    first course left (as a course that does not close on its bed)."""

    name = "first bed"

    def __init__(self):
        self.first: frozenset | None = None

    def failure(self, context) -> str | None:
        if context.world.pose(context.body).p[2] < 0.03:  # a stone of the first course
            return None
        bed = frozenset(
            (p.stone_id, tuple(np.round(p.com, 4)))
            for p in context.placed.values()
            if p.course == 0
        )
        if self.first is None:
            self.first = bed
        return self.name if bed == self.first else None


def test_a_course_that_does_not_close_on_its_bed_is_laid_on_another():
    """A course left short after its retries: the course below is laid again, differently,
    and the course on the bed that one leaves."""
    from drystack.walls.mason import MasonConfig, MasonPlanner

    stones = [box(0.05 + 0.003 * (i % 3), 0.05, 0.03, f"b{i}") for i in range(12)]
    wall = Wall(length_m=0.2, courses=2)
    check = _FirstBedRefused()
    plan = MasonPlanner(
        stones, wall, MasonConfig(choices=2, course_retries=0), seed=1, checks=[check]
    ).plan()
    second = [s for s in plan.steps if s.course == 1]
    assert second, "the second course is laid, on a bed the first course left another time"
    first = frozenset((s.stone, tuple(np.round(s.pose.p, 4))) for s in plan.steps if s.course == 0)
    assert check.first is not None and first != check.first, "on another bed"
    assert any(r.get("relay") for r in plan.metrics["course_retries"])
