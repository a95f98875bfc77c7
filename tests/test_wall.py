"""The wall planner end to end, on a short one-course wall (a few seconds per plan)."""

import json
from dataclasses import dataclass, replace

import numpy as np
import pytest

from drystack.commit import wall_checks
from drystack.errors import DrystackError
from drystack.feasible import FeasibleConfig
from drystack.plan import load_plan, save_plan
from drystack.planner import PlannerConfig, plan_wall
from drystack.policies import Decision, Policy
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
    # laid tight (the default): released with their outer ends within 5 mm of the wall's ends
    ends = [s.pose.apply(np.vstack(one_course.stones[s.stone].parts))[:, 0] for s in steps[:2]]
    assert abs(ends[0].min() - WALL.x0_m) < 0.01 and abs(ends[1].max() - WALL.x1_m) < 0.01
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


class _RefuseAll(Policy):
    """Chooses nothing: every trial of every placement fails, so trials run until a limit."""

    name = "refuse-all"

    def choose(self, candidates, context, rng):
        return Decision(None, {"X_F": len(candidates)})


def test_the_planner_stops_at_a_course_it_could_lay_no_stone_of(shale_stones):
    from dataclasses import replace

    config = replace(CONFIG, max_trials=1)
    plan = plan_wall(shale_stones, replace(WALL, courses=3), _RefuseAll(), config, seed=4)
    assert plan.steps == [] and plan.stones_per_course() == []
    assert {r["course"] for r in plan.metrics["placements"]} == {0}


def test_a_candidate_budget_stops_a_placement_after_the_trial_that_spends_it(shale_stones):
    from dataclasses import replace

    def trials(budget):
        config = replace(CONFIG, max_candidates_per_placement=budget)
        plan = plan_wall(shale_stones, WALL, _RefuseAll(), config, seed=4)
        return [(len(r["trials"]), r["budget_exhausted"]) for r in plan.metrics["placements"]]

    assert trials(None) and all(t == (CONFIG.max_trials, False) for t in trials(None))
    # each trial releases more than one candidate: a budget of 1 allows exactly one trial
    assert trials(1) and all(t == (1, True) for t in trials(1))


def test_a_placement_gives_up_after_as_many_stones_in_a_row_without_a_pose(
    shale_stones, monkeypatch
):
    from dataclasses import replace

    from drystack.planner import WallPlanner

    real = WallPlanner._candidates

    def first_only(self, stone, poses, course, role):
        # the first stone of each placement finds its poses, the others none
        found = real(self, stone, poses, course, role)
        return found if not self.records[-1].trials else []

    monkeypatch.setattr(WallPlanner, "_candidates", first_only)

    def trials(k):
        config = replace(CONFIG, max_trials=5, max_empty_trials=k)
        plan = plan_wall(shale_stones, WALL, _RefuseAll(), config, seed=4)
        return [(len(r["trials"]), r.get("gave_up", False)) for r in plan.metrics["placements"]]

    assert trials(None) and all(t == (5, False) for t in trials(None))
    # one stone with poses, then two without: the placement stops before the fourth
    assert trials(2) and all(t == (3, True) for t in trials(2))
    assert "max_empty_trials" not in PlannerConfig().to_json()


def test_a_wall_of_candidates_settled_on_a_frozen_structure_stands_rebuilt(shale_stones):
    frozen = replace(CONFIG.feasible, dynamics="frozen")
    wall = replace(WALL, courses=2)
    plan = plan_wall(shale_stones, wall, config=replace(CONFIG, feasible=frozen), seed=4)
    assert plan.parameters["planner"]["feasible"]["dynamics"] == "frozen"
    assert len(plan.stones_per_course()) == 2  # the second course's stones were committed
    # this short wall (seed 4) stands rebuilt; taller ones may not (docs/speed.md, "A frozen structure")
    assert verify(plan, seconds=2.0).passed


def test_commits_judged_against_the_structures_own_motion_still_stand(shale_stones):
    from drystack.planner import WallPlanner

    seen, allowed = [], []

    class Recording(WallPlanner):
        def _commit(self, stone, chosen, course):
            seen.append((frozenset(self.placed), self._bare_motion().all()))
            return super()._commit(stone, chosen, course)

    @dataclass(frozen=True)
    class Allowed:
        """A check that records the stand's and the tilts' allowances and holds."""

        name = "allowed"

        def failure(self, context):
            allowed.extend((set(context.bodies), context.allowed(k)) for k in range(5))

    config = replace(CONFIG, commit_baseline=True)
    checks = [Allowed(), *wall_checks(config)]
    plan = Recording(shale_stones, replace(WALL, courses=2), None, config, 4, checks=checks).plan()
    assert plan.parameters["planner"]["commit_baseline"] is True
    assert len(plan.stones_per_course()) == 2
    assert verify(plan, seconds=2.0).passed
    # the structure's own motion: the stand test and each of the four tilts, for every placed
    # stone (none before the first), small where the structure stands
    assert len(seen) >= len(plan.steps) and not seen[0][0] and seen[0][1] == [{}] * 5
    for placed, bare in seen:
        assert len(bare) == 5 and all(set(d) == placed for d in bare)
        assert all(0.0 <= m < config.commit_tolerance_m for d in bare for m in d.values())
    assert any(m > 0.0 for _, bare in seen for d in bare for m in d.values())
    # the stand and tilt tests allowed every stone, the new one too, its measure
    assert allowed and all(a is not None and set(a) == bodies for bodies, a in allowed)
    assert "commit_baseline" not in PlannerConfig().to_json()  # off: plans as before


def test_a_wall_planned_with_friction_anchors_is_verified_with_them(
    shale_stones, tmp_path, monkeypatch
):
    from drystack.physics import PhysicsConfig, World
    from drystack.verify import planned_physics

    worlds = []
    init = World.__init__

    def spy(self, config=PhysicsConfig(), ground=True):
        worlds.append(config)
        init(self, config, ground)

    monkeypatch.setattr(World, "__init__", spy)
    config = replace(CONFIG, physics=PhysicsConfig(friction_anchor=True))
    plan = load_plan(
        save_plan(plan_wall(shale_stones, WALL, config=config, seed=4), tmp_path / "p.json")
    )
    assert plan.steps and worlds and all(c.friction_anchor for c in worlds)
    assert plan.parameters["planner"]["physics"]["friction_anchor"] is True
    assert planned_physics(plan) == config.physics
    assert verify(plan, seconds=2.0, physics=planned_physics(plan)).passed


def test_a_failed_commit_check_is_recorded_by_name(shale_stones):
    from dataclasses import replace

    # on a 60 deg tilt every stone slides off the ground: each chosen pose fails the tilt check
    config = replace(CONFIG, tilt_test_deg=60.0, max_trials=1, max_commits=2)
    plan = plan_wall(shale_stones, WALL, config=config, seed=4)
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and any(t["unstable"] for t in trials)
    for t in trials:
        assert t["failed_checks"] == ({"tilt": t["unstable"]} if t["unstable"] else {})


def test_a_commit_fails_on_drift_when_a_stone_lies_off_its_planned_pose(shale_stones, one_course):
    from dataclasses import replace

    # settled stones still creep by micrometres over the 2 s stand: a drift limit of 1 nm
    # fails every commit by name
    config = replace(CONFIG, plan_drift_m=1e-9, max_trials=1, max_commits=2)
    plan = plan_wall(shale_stones, WALL, config=config, seed=4)
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and any(t["unstable"] for t in trials)
    assert all(set(t["failed_checks"]) <= {"drift"} for t in trials)
    # with the default limit every stone of a kept plan ends within it
    assert one_course.metrics["max_settling_m"] <= CONFIG.plan_drift_m


def test_a_commit_fails_when_the_wall_does_not_stand_in_a_fresh_world(shale_stones, monkeypatch):
    from dataclasses import replace

    from drystack.physics import World

    calls = []

    def falls(self, bodies, seconds, tolerance_m, allowance=None):
        calls.append(sorted(bodies))
        return False

    monkeypatch.setattr(World, "stands_rebuilt", falls)
    config = replace(CONFIG, max_trials=1, max_commits=2)
    plan = plan_wall(shale_stones, WALL, config=config, seed=4)
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and sum(t["unstable"] for t in trials) == len(calls) > 0
    assert all(set(t["failed_checks"]) <= {"fresh"} for t in trials)
    # nothing was kept: each check saw only the stone being placed
    assert all(len(b) == 1 for b in calls)
    # with the check off it is never called
    calls.clear()
    plan_wall(shale_stones, WALL, config=replace(config, fresh_stand_s=0.0), seed=4)
    assert not calls


def test_an_upper_corner_band_starts_over_the_stone_below_unless_offset():
    from drystack.targets import PlacedStone

    loose = Wall(joint_m=None)
    below = PlacedStone(1, "a", 0, "corner", (0.1, 0.0, 0.02), (0.06, 0.14))
    band = loose.corner_region("left", below)
    assert band.x_min == pytest.approx(0.1) and band.x_max == pytest.approx(0.13)
    assert band.edge is None
    centred = Wall(joint_m=None, corner_offset_m=0.0).corner_region("left", below)
    assert 0.5 * (centred.x_min + centred.x_max) == pytest.approx(0.1)
    right = Wall(joint_m=None, corner_offset_m=0.0).corner_region(
        "right", PlacedStone(2, "b", 0, "corner", (0.25, 0.0, 0.02), (0.21, 0.29))
    )
    assert 0.5 * (right.x_min + right.x_max) == pytest.approx(0.25)


def test_tight_joints_release_corners_at_the_wall_ends_and_others_against_a_neighbour():
    from drystack.targets import PlacedStone

    wall = Wall(length_m=0.32)  # tight by default
    below = PlacedStone(1, "a", 0, "corner", (0.1, 0.0, 0.02), (0.06, 0.14))
    for course_below in (None, below):  # every course alike, whatever lies below
        left = wall.corner_region("left", course_below)
        assert (left.edge, left.x_min, left.x_max) == ("min", -0.005, 0.005)
    right = wall.corner_region("right")
    assert right.edge == "max" and 0.5 * (right.x_min + right.x_max) == pytest.approx(0.32)
    # a wide gap is filled from a side: the stone's near end 2-12 mm from its neighbour
    wide = (0.06, 0.26)
    from_left, from_right = wall.middle_region(wide, "left"), wall.middle_region(wide, "right")
    assert from_left.edge == "min" and (from_left.x_min, from_left.x_max) == pytest.approx(
        (0.062, 0.072)
    )
    assert from_right.edge == "max" and (from_right.x_min, from_right.x_max) == pytest.approx(
        (0.248, 0.258)
    )
    # the gap's last stone is released by its CoM about the gap's middle, as before
    narrow = wall.middle_region((0.1, 0.2), "left")
    assert narrow.edge is None and 0.5 * (narrow.x_min + narrow.x_max) == pytest.approx(0.15)
    assert narrow == Wall(joint_m=None).middle_region((0.1, 0.2), "left")


def test_the_stone_closing_a_course_is_tried_by_the_length_it_can_span():
    import trimesh

    from drystack.planner import fit_bin
    from drystack.stones import stone_from_mesh

    slab = stone_from_mesh(trimesh.creation.box([0.08, 0.05, 0.03]), "slab")
    assert fit_bin(slab, 0.03, 0.002) == 0
    # lying flat it spans 5 cm (turned across the wall) to 9.4 cm (diagonally)
    assert fit_bin(slab, 0.03, 0.002, 0.07) == 0
    assert fit_bin(slab, 0.03, 0.002, 0.04) == 5  # 1 cm too long however turned
    assert fit_bin(slab, 0.03, 0.002, 0.104) == 5  # 1 cm too short
    assert fit_bin(slab, 0.034, 0.002, 0.104) == 7  # and 4 mm too thin


def test_a_levelled_course_tries_its_drawn_stones_best_fitting_first(shale_stones, one_course):
    from drystack.planner import fit_bin

    by_id = {s.id: s for s in shale_stones}
    # every placement tries max_trials stones when the policy refuses them all
    refused = plan_wall(shale_stones, WALL, _RefuseAll(), CONFIG, seed=4).metrics["placements"]
    assert refused and all(len(p["trials"]) == CONFIG.max_trials for p in refused)
    for p in refused + one_course.metrics["placements"]:
        bins = [
            fit_bin(by_id[t["stone"]], p["need_m"], CONFIG.fit_bin_m, p["span_m"])
            for t in p["trials"]
        ]
        assert bins == sorted(bins)
    # the first corner aims at the median thickness above the ground, the second at its top
    first, second = one_course.metrics["placements"][:2]
    assert first["line_m"] == pytest.approx(np.median([min(s.extents_m) for s in shale_stones]))
    corner = one_course.steps[0]
    top = corner.pose.apply(np.vstack(by_id[corner.stone].parts))[:, 2].max()
    assert second["line_m"] == pytest.approx(top, abs=CONFIG.plan_drift_m)


def test_the_shake_check_keeps_a_post_that_a_mild_shake_leaves_and_not_under_a_strong_one():
    import trimesh

    from drystack.geometry import Pose
    from drystack.planner import WallPlanner
    from drystack.stones import stone_from_mesh

    # a 2 x 2 x 10 cm post on end: it tips once the base's peak acceleration passes about
    # g w / h = 2 m/s^2 (2 mm at 2 Hz peaks at 0.32 m/s^2, 20 mm at 3.2 m/s^2)
    post = stone_from_mesh(trimesh.creation.box([0.02, 0.02, 0.10]), "post")
    spares = [stone_from_mesh(trimesh.creation.box([0.02, 0.02, 0.10]), "spare")]
    upright = Pose((0.05, 0.0, 0.05), Pose.from_matrix(post.file_from_stone).quat_xyzw)
    kept = {}
    for mm in (2, 20):
        config = PlannerConfig(shake_commit_m=mm / 1000)
        planner = WallPlanner([post, *spares], Wall(length_m=0.32, courses=1), config=config)
        planner.steps = []  # as plan() starts
        (check,) = [c for c in planner.checks if c.name == "shake"]
        kept[mm] = check.holds(planner._plan_so_far(post, upright, 0), config.physics)
    assert kept == {2: True, 20: False}
    on = PlannerConfig(shake_commit_m=0.002).to_json()
    assert on["shake_commit_m"] == 0.002 and "shake_commit_hz" not in on  # at its default
    assert not any(k.startswith("shake_commit") for k in PlannerConfig().to_json())


def test_a_commit_that_fails_the_shake_check_is_recorded_and_undone(shale_stones):
    from dataclasses import replace

    shaken = []

    @dataclass(frozen=True)
    class FailingShake:
        """In place of the shake: records the plan it was given and fails."""

        name = "shake"

        def failure(self, context):
            shaken.append(len(context.plan().steps))
            return self.name

    config = replace(CONFIG, max_trials=1, max_commits=2, shake_commit_m=0.002)
    checks = [c if c.name != "shake" else FailingShake() for c in wall_checks(config)]
    assert [c.name for c in checks][-1] == "shake"
    plan = plan_wall(shale_stones, WALL, config=config, seed=4, checks=checks)
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and shaken and all(n == 1 for n in shaken)
    assert any("shake" in t["failed_checks"] for t in trials)


def test_broad_first_walls_try_the_broadest_stones_first_still_by_fit(shale_stones):
    from dataclasses import replace

    from drystack.planner import fit_bin

    broad = sorted(shale_stones, key=lambda s: -s.footprint_m2)[:4]
    config = replace(CONFIG, max_trials=4, stone_order="broad-first")
    unlevelled = plan_wall(
        shale_stones, WALL, _RefuseAll(), replace(config, level_courses=False), seed=4
    )
    first = unlevelled.metrics["placements"][0]
    assert [t["stone"] for t in first["trials"]] == [s.id for s in broad]  # broadest first
    levelled = plan_wall(shale_stones, WALL, _RefuseAll(), config, seed=4)
    first = levelled.metrics["placements"][0]
    # the same four stones, sorted by their fit to the course line (stable: broadest first
    # among equal fits)
    fit = sorted(
        broad, key=lambda s: fit_bin(s, first["need_m"], config.fit_bin_m, first["span_m"])
    )
    assert [t["stone"] for t in first["trials"]] == [s.id for s in fit]
    assert [s.id for s in fit] != [s.id for s in broad]  # the fit does reorder them here
    assert config.to_json()["stone_order"] == "broad-first"
    assert "stone_order" not in CONFIG.to_json()
    with pytest.raises(ValueError, match="unknown stone order"):
        PlannerConfig(stone_order="tallest-first")


def test_a_plan_records_its_wall_filters_only_where_they_are_not_the_papers(shale_stones):
    from dataclasses import replace

    from drystack.policies import WALL_FILTERS, WallFilter

    class Refusing(WallFilter):
        def choose(self, candidates, context, rng):
            return Decision(None, {"X_F": len(candidates)})

    config = replace(CONFIG, max_trials=1)
    reordered = plan_wall(shale_stones, WALL, Refusing(filters=WALL_FILTERS[::-1]), config, seed=4)
    assert reordered.parameters["filters"] == list(WALL_FILTERS[::-1])
    paper = plan_wall(shale_stones, WALL, Refusing(), config, seed=4)
    assert "filters" not in paper.parameters and paper.parameters["policy"] == "hierarchical"


def test_reseated_placements_see_the_structure_as_the_plan_has_it(shale_stones, monkeypatch):
    from dataclasses import replace

    import drystack.planner as planner_module

    seen = []  # per placement's trial: {stone id: CoM} of the placed stones as the world has them
    real = planner_module.feasible_poses

    def spy(world, *a, **k):
        seen.append({world.stone_of(b).id: world.pose(b).position for b in world.placed()})
        return real(world, *a, **k)

    monkeypatch.setattr(planner_module, "feasible_poses", spy)

    def off_plan(config):
        """How far (m) each placed stone lay from its pose in the plan when a later trial ran;
        and the plan."""
        seen.clear()
        plan = plan_wall(shale_stones, WALL, config=config, seed=4)
        planned = {s.stone: np.asarray(s.pose.position) for s in plan.steps}
        assert len(plan.steps) >= 3
        return [
            float(np.linalg.norm(np.asarray(p) - planned[sid]))
            for poses in seen
            for sid, p in poses.items()
            if sid in planned
        ], plan

    reseated, plan = off_plan(replace(CONFIG, reseat=True))
    assert reseated and max(reseated) < 1e-9
    # what reseating undid is recorded: the stones had crept, within the drift check's limit
    assert 1e-6 < plan.metrics["max_reseated_m"] <= CONFIG.plan_drift_m
    # without: the stones have crept a little from where the plan puts them
    unreseated, plan = off_plan(CONFIG)
    assert max(unreseated) > 1e-6 and "max_reseated_m" not in plan.metrics
    assert "reseat" not in CONFIG.to_json() and replace(CONFIG, reseat=True).to_json()["reseat"]


def test_a_header_course_lays_its_stones_across_the_wall(shale_stones):
    """The first course as headers: every stone's longest extent across the wall (y), where
    stretchers (the same settings, yaw 0 within 0) lie along it."""
    stretchers = replace(
        CONFIG, feasible=replace(CONFIG.feasible, flat_yaw_deg=0.0, flat_yaw_spread_deg=0.0)
    )
    headers = replace(stretchers, header_courses=(0,))
    assert headers.feasible_for(1) == stretchers.feasible
    # within 15 deg of across, or within the spread asked if narrower
    any_yaw = replace(CONFIG, header_courses=(0,)).feasible_for(0)
    assert (any_yaw.flat_yaw_deg, any_yaw.flat_yaw_spread_deg) == (90.0, 15.0)
    assert headers.feasible_for(0).flat_yaw_spread_deg == 0.0
    assert "header_courses" not in stretchers.to_json()
    assert json.loads(json.dumps(headers.to_json()))["header_courses"] == [0]
    with pytest.raises(ValueError, match="header_courses"):
        PlannerConfig(header_courses=(-1,))

    def across_deg(plan):
        out = []
        for s in plan.steps:
            v = np.vstack(plan.stones[s.stone].parts)
            axis = np.eye(3)[np.argmax(np.ptp(v, axis=0))]  # longest extent, stone frame
            d = s.pose.rotation.apply(axis)
            out.append(np.degrees(np.arctan2(abs(d[0]), abs(d[1]))))  # 0: across the wall
        return np.array(out)

    laid = {
        name: plan_wall(shale_stones, WALL, config=cfg, seed=4)
        for name, cfg in (("stretchers", stretchers), ("headers", headers))
    }
    assert all(len(p.steps) >= 2 for p in laid.values())
    assert (across_deg(laid["headers"]) < 35).all()
    assert (across_deg(laid["stretchers"]) > 55).all()


def test_a_span_misfit_is_how_far_a_stone_turned_flat_falls_short_of_or_exceeds_a_span():
    import trimesh

    from drystack.planner import span_misfit
    from drystack.stones import stone_from_mesh

    slab = stone_from_mesh(trimesh.creation.box([0.08, 0.05, 0.03]), "slab")
    # lying flat it spans 5 cm (turned across the wall) to 9.43 cm (diagonally)
    assert span_misfit(slab, ((0.06, 0.07),)) == 0.0
    assert span_misfit(slab, ((0.0, 0.04),)) == pytest.approx(0.01)
    assert span_misfit(slab, ((0.104, 0.2),)) == pytest.approx(0.104 - np.hypot(0.05, 0.08))
    assert span_misfit(slab, ((0.0, 0.04), (0.1, 0.2))) == pytest.approx(0.1 - np.hypot(0.05, 0.08))


def test_a_plan_records_only_the_settings_that_differ_from_the_defaults():
    """A planner's settings record (format 2) is its name, the format and the fields that
    differ from its class's defaults, nested where settings nest; the retired options are not
    written; the target's record is unchanged (the committed runs compare it)."""
    import hashlib

    from drystack.records import SETTINGS_FORMAT, from_json
    from drystack.towers import TowerConfig
    from drystack.variants import WALL_VARIANTS

    def digest(record):
        return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()[:10]

    assert PlannerConfig().to_json() == {"planner": "greedy", "format": SETTINGS_FORMAT}
    assert TowerConfig().to_json() == {"planner": "tower", "format": SETTINGS_FORMAT}
    paper = WALL_VARIANTS["paper"].settings()
    assert paper.to_json() == {
        "planner": "greedy",
        "format": SETTINGS_FORMAT,
        "feasible": {"sampler": "uniform"},
        "support": {"method": "contacts"},
    }
    fast = PlannerConfig().at_rate(480.0)
    record = fast.to_json()
    assert set(record) == {"planner", "format", "physics", "feasible"}
    assert record["physics"] == {"timestep_s": 1 / 480}
    for config in (paper, fast, replace(CONFIG, reseat=True)):
        rest = {k: v for k, v in config.to_json().items() if k not in ("planner", "format")}
        assert from_json(PlannerConfig, rest, "x") == config
    assert digest(Wall().to_json()) == "b4beb98669"
    assert Wall().to_json()["fit_spans"] is False and "bond_m" not in Wall().to_json()
    for retired in PlannerConfig.RETIRED:
        with pytest.raises(TypeError):
            PlannerConfig(**{retired: PlannerConfig.RETIRED[retired]})
