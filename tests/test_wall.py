"""The wall planner end to end, on a short one-course wall (a few seconds per plan)."""

import json

import numpy as np
import pytest

from drystack.errors import DrystackError
from drystack.feasible import FeasibleConfig
from drystack.plan import load_plan, save_plan
from drystack.planner import PlannerConfig, plan_wall
from drystack.targets import Wall
from drystack.verify import verify

WALL = Wall(length_m=0.2, thickness_m=0.07, courses=1)
CONFIG = PlannerConfig(
    feasible=FeasibleConfig(sampler="flat", orientations_per_position=3), max_trials=3
)


@pytest.fixture(scope="module")
def one_course(shale_stones):
    return plan_wall(shale_stones, WALL, config=CONFIG, seed=4)


def test_a_course_starts_with_corner_stones_at_its_ends(one_course):
    steps = one_course.steps
    assert len(steps) >= 2
    assert [s.role for s in steps[:2]] == ["corner", "corner"]
    left, right = steps[0].pose.position[0], steps[1].pose.position[0]
    assert left < WALL.x0_m + 0.07 and right > WALL.x1_m - 0.07
    assert all(s.course == 0 for s in steps)
    for s in steps:
        x, y, _ = s.pose.position
        assert WALL.x0_m <= x <= WALL.x1_m and abs(y) <= WALL.thickness_m / 2
        assert s.filter_sizes["X_F"] >= s.filter_sizes["X_F5"] >= 1
        assert s.features["touches_ground"]


def test_the_planned_course_stands_when_rebuilt_from_its_file(one_course, tmp_path):
    plan = load_plan(save_plan(one_course, tmp_path / "plan.json"))
    assert verify(plan, seconds=2.0).passed


def test_the_same_seed_gives_the_same_plan(one_course, shale_stones, tmp_path):
    again = plan_wall(shale_stones, WALL, config=CONFIG, seed=4)
    a = json.loads(save_plan(one_course, tmp_path / "a" / "plan.json").read_text())
    b = json.loads(save_plan(again, tmp_path / "b" / "plan.json").read_text())
    for d in (a, b):
        d["metrics"].pop("planning_seconds")
        d["metrics"].pop("seconds_per_stone")
    assert a == b


def test_too_few_stones_is_a_clear_error(shale_stones):
    with pytest.raises(DrystackError, match="too few stones"):
        plan_wall(shale_stones[:3], Wall(courses=2), config=CONFIG)


def test_wall_inward_direction_points_to_the_interior():
    w = Wall(length_m=0.3)
    assert np.allclose(w.inward((0.02, 0.0, 0.0), "corner"), [1, 0])
    assert np.allclose(w.inward((0.28, 0.0, 0.0), "corner"), [-1, 0])
    assert np.allclose(w.inward((0.15, 0.01, 0.0), "middle"), [0, -1])
    assert np.allclose(w.inward((0.15, 0.0, 0.0), "middle"), [0, 0])
