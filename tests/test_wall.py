"""The wall planner end to end, on a short one-course wall (a few seconds per plan)."""

import json
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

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
    # this short wall (seed 4) stands rebuilt; taller ones may not (README, "A frozen structure")
    assert verify(plan, seconds=2.0).passed


def test_commits_judged_against_the_structures_own_motion_still_stand(shale_stones):
    from drystack.planner import WallPlanner

    seen, allowed = [], []

    class Recording(WallPlanner):
        def _commit(self, stone, chosen, course):
            seen.append((frozenset(self.placed), self._bare_motion().all()))
            return super()._commit(stone, chosen, course)

        def _still(self, poses, allowance=None):
            allowed.append((set(poses), allowance))
            return super()._still(poses, allowance)

    config = replace(CONFIG, commit_baseline=True)
    plan = Recording(shale_stones, replace(WALL, courses=2), None, config, 4).plan()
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


def test_a_failed_bed_check_restores_the_wall_and_its_probes_agree_with_workers(
    shale_stones, monkeypatch
):
    """Below the top course, each commit releases probes in a copy of the world; a failed
    check undoes the commit (planning goes on) and the probes find the same with a pool."""
    from dataclasses import replace

    import drystack.planner as planner
    from drystack.parallel import CandidatePool

    real, seen = planner.bears, []

    def bears_then_fail(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return False

    monkeypatch.setattr(planner, "bears", bears_then_fail)
    config = replace(CONFIG, bed_probes=4, max_trials=1, max_commits=2)
    wall = Wall(length_m=0.2, thickness_m=0.07, courses=2)
    serial = plan_wall(shale_stones, wall, config=config, seed=4)
    probed, seen[:] = list(seen), []
    with CandidatePool(2) as pool:
        parallel = plan_wall(shale_stones, wall, config=config, seed=4, pool=pool)
    trials = [t for r in serial.metrics["placements"] for t in r["trials"]]
    assert not serial.steps and sum(t["unstable"] for t in trials) == len(probed) > 0
    assert all(set(t["failed_checks"]) <= {"bed"} for t in trials)
    assert any(probed)  # some probe did rest on a first-course stone
    assert seen == probed and parallel.metrics["placements"] == serial.metrics["placements"]


def test_a_bed_bears_a_probe_stone_when_flat_but_not_when_steep():
    """A slab released over a flat box comes to rest on it; over a 40 deg ramp (steeper than
    friction 0.7 holds) it slides off, so the ramp is no bed for the next course."""
    import trimesh

    from drystack.feasible import Region
    from drystack.geometry import Pose
    from drystack.physics import World
    from drystack.planner import bears
    from drystack.stones import stone_from_mesh

    slab = stone_from_mesh(trimesh.creation.box([0.06, 0.05, 0.02]), "slab")
    box = stone_from_mesh(trimesh.creation.box([0.1, 0.06, 0.04]), "box")
    rise = 0.1 * np.tan(np.radians(40))
    ramp_points = [[x, y, z] for x in (-0.05, 0.05) for y in (-0.03, 0.03) for z in (0.0, 0.01)]
    ramp_points += [[0.05, y, 0.01 + rise] for y in (-0.03, 0.03)]
    ramp = stone_from_mesh(trimesh.convex.convex_hull(ramp_points), "ramp")
    config = FeasibleConfig(sampler="flat", orientations_per_position=2)
    verdicts = {}
    for bed in (box, ramp):
        with World() as w:
            lowest = bed.vertices[:, 2].min()
            body = w.add_stone(bed, Pose((0.0, 0.0, -lowest + 1e-4)), static=True)
            region = Region(-0.015, 0.015, -0.005, 0.005)
            verdicts[bed.id] = bears(w, slab, body, region, config, np.random.default_rng(0))
    assert verdicts == {"box": True, "ramp": False}


def test_the_load_test_rejects_a_stone_that_stands_alone_but_tips_under_the_next():
    """Box b on box a: 5 mm inside a's edge it stands, but tips when pressed near its outer
    end; centred it carries the same load."""
    import trimesh

    from drystack.geometry import Pose
    from drystack.physics import World
    from drystack.planner import carries_load
    from drystack.stones import stone_from_mesh

    a = stone_from_mesh(trimesh.creation.box([0.1, 0.06, 0.04]), "a")
    b = stone_from_mesh(trimesh.creation.box([0.08, 0.05, 0.03]), "b")
    load = 1.5 * 0.5 * (a.mass_kg + b.mass_kg) * 9.81
    verdicts = {}
    for offset_x in (0.0, 0.045):
        with World() as w:
            base = w.add_stone(a, Pose((0.0, 0.0, 0.02)))
            top = w.add_stone(b, Pose((offset_x, 0.0, 0.0551)))
            w.step(240)
            standing = {x: w.pose(x) for x in (base, top)}
            verdicts[offset_x] = carries_load(w, top, [base, top], load)
            # the test leaves no trace
            assert all(w.pose(x) == p for x, p in standing.items())
        assert abs(standing[top].p[0] - offset_x) < 0.002  # it stood before the test
    assert verdicts == {0.0: True, 0.045: False}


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
    assert from_left.span_m is None
    # the gap's last stone is released by its CoM about the gap's middle, as before
    narrow = wall.middle_region((0.1, 0.2), "left")
    assert narrow.edge is None and 0.5 * (narrow.x_min + narrow.x_max) == pytest.approx(0.15)
    assert narrow == Wall(joint_m=None).middle_region((0.1, 0.2), "left")
    # fitting spans: turned to leave a gap worth filling beyond it (5 cm), or to span the
    # gap less its joints, or up to 1 cm less
    fit = Wall(length_m=0.32, fit_spans=True)
    span = fit.middle_region(wide, "left").span_m
    assert span == (pytest.approx((0.0, 0.2 - 0.012 - 0.002 - 0.05)),)
    closing = fit.middle_region((0.1, 0.2), "left")
    assert closing.span_m == (pytest.approx((0.086, 0.096)),)
    assert (closing.x_min, closing.x_max) == (narrow.x_min, narrow.x_max)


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


def test_a_through_stone_top_may_not_slope_toward_either_face():
    wall, loose = Wall(length_m=0.32, through_fraction=0.6), Wall(length_m=0.32)  # off by default
    tol, steep = np.radians(5), np.radians(15)
    through = np.array([[0.0, -0.03, 0.0], [0.08, 0.03, 0.04]])  # spans 6 of the 7 cm
    face = np.array([[0.0, -0.03, 0.0], [0.08, -0.01, 0.04]])  # 2 cm: one face's stone
    a = np.radians(8)

    def top(dx, dy):  # a top falling 8 deg toward (dx, dy)
        return np.array([np.sin(a) * dx, np.sin(a) * dy, np.cos(a)])

    def inward(w, normal, com, role, hull):
        return w.top_is_inward(normal, a, com, role, hull, tol, steep)

    off = (0.16, -0.002, 0.02)  # 2 mm off the mid-plane, toward -y
    # toward the far (+y) face: "inward" by the CoM's side, but not for a through-stone
    assert inward(loose, top(0, 1), off, "middle", through)
    assert not inward(wall, top(0, 1), off, "middle", through)
    # along the wall: no face to fall from (the side rule wants a fall across)
    assert inward(wall, top(1, 0), off, "middle", through)
    assert not inward(loose, top(1, 0), off, "middle", through)
    # a corner's top still falls toward the wall's middle, not its end
    assert inward(wall, top(1, 0), (0.03, 0.0, 0.02), "corner", through)
    assert not inward(wall, top(-1, 0), (0.03, 0.0, 0.02), "corner", through)
    # a stone of one face keeps the side rule; flat and steep tops as before
    assert inward(wall, top(0, 1), off, "middle", face) and not inward(
        wall, top(0, -1), off, "middle", face
    )
    assert wall.top_is_inward(top(0, 1), np.radians(4), off, "middle", through, tol, steep)
    assert not wall.top_is_inward(top(1, 0), np.radians(20), off, "middle", through, tol, steep)


def test_centre_on_bed_moves_an_upper_release_region_over_the_stones_below():
    import trimesh

    from drystack.feasible import Region
    from drystack.geometry import Pose
    from drystack.physics import World
    from drystack.planner import WallPlanner
    from drystack.stones import stone_from_mesh
    from drystack.targets import PlacedStone

    box = trimesh.creation.box([0.08, 0.05, 0.04])
    stones = [stone_from_mesh(box, f"b{i}") for i in range(8)]
    planner = WallPlanner(stones, Wall(length_m=0.32))
    region = Region(0.08, 0.11, -0.01, 0.01)
    for y, expected in ((0.012, 0.012), (0.03, 0.025)):  # kept inside the wall's faces
        with World() as w:
            body = w.add_stone(stones[0], Pose((0.1, y, 0.02)), static=True)
            planner.world = w
            planner.placed = {
                body: PlacedStone(body, "b0", 0, "corner", (0.1, y, 0.02), (0.06, 0.14))
            }
            moved = planner._centred_on_bed(1, region, region)
            assert 0.5 * (moved.y_min + moved.y_max) == pytest.approx(expected, abs=1e-6)
            assert (moved.x_min, moved.x_max, moved.y_max - moved.y_min) == pytest.approx(
                (0.08, 0.11, 0.02)
            )
            # nothing of the course below under it: left where it was
            away = Region(0.2, 0.23, -0.01, 0.01)
            assert planner._centred_on_bed(1, away, away) == away


def test_the_rebuilt_check_keeps_a_plan_that_stands_and_not_one_that_falls():
    import trimesh

    from drystack.geometry import Pose
    from drystack.plan import Step
    from drystack.planner import WallPlanner
    from drystack.stones import stone_from_mesh

    box = trimesh.creation.box([0.08, 0.05, 0.04])
    stones = [stone_from_mesh(box, f"b{i}") for i in range(8)]
    planner = WallPlanner(stones, Wall(length_m=0.32), config=PlannerConfig(rebuilt_stand_s=0.5))
    # a box on the ground, its CoM frame laid as its file has it (extents along x, y, z)
    flat = Pose.from_matrix(stones[0].file_from_stone)
    on_ground = Pose((0.05, 0.0, 0.02), flat.quat_xyzw)
    planner.steps = []  # as plan() starts
    assert planner._stands_as_planned(stones[0], on_ground, 0)
    planner.steps = [Step(stone="b0", pose=on_ground, course=0)]
    # a second box laid on it, and one overhanging its end (CoM 1 cm past it), which tips
    assert planner._stands_as_planned(stones[1], Pose((0.05, 0.0, 0.06), flat.quat_xyzw), 1)
    assert not planner._stands_as_planned(stones[1], Pose((0.10, 0.0, 0.06), flat.quat_xyzw), 1)
    on = PlannerConfig(rebuilt_stand_s=1.0, min_bed_m2=0.0005).to_json()
    assert {"rebuilt_stand_s", "rebuilt_tolerance_m", "min_bed_m2"} <= set(on)
    # off, they are recorded as before they existed (the benchmarks' cache names stay the same)
    assert not {"rebuilt_stand_s", "rebuilt_tolerance_m", "min_bed_m2"} & set(
        PlannerConfig().to_json()
    )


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
        kept[mm] = planner._survives_shake(post, upright, 0)
    assert kept == {2: True, 20: False}
    on = PlannerConfig(shake_commit_m=0.002).to_json()
    assert on["shake_commit_m"] == 0.002 and on["shake_commit_hz"] == 2.0
    assert not any(k.startswith("shake_commit") for k in PlannerConfig().to_json())


def test_a_commit_that_fails_the_shake_check_is_recorded_and_undone(shale_stones, monkeypatch):
    from dataclasses import replace

    from drystack import planner

    shaken = []

    def fails(plan, **kwargs):
        shaken.append(len(plan.steps))
        return SimpleNamespace(failed=True)

    monkeypatch.setattr(planner, "shake", fails)
    config = replace(CONFIG, max_trials=1, max_commits=2, shake_commit_m=0.002)
    plan = plan_wall(shale_stones, WALL, config=config, seed=4)
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and shaken and all(n == 1 for n in shaken)
    assert any("shake" in t["failed_checks"] for t in trials)


class _NoSecondCourse(Policy):
    """The wall filter, except that it chooses nothing in the second course."""

    name = "no-second-course"

    def choose(self, candidates, context, rng):
        from drystack.policies import WallFilter

        if context.course == 1:
            return Decision(None, {"X_F": len(candidates)})
        return WallFilter().choose(candidates, context, rng)


def test_a_short_course_sends_the_planner_back_to_plan_the_course_below_again(shale_stones):
    """With course retries, a course left with fewer than min_course_stones stones makes the
    planner restore the wall as it was before the course below and plan that course again
    (up to the budget); the plan kept is the best attempt, whole and standing."""
    from dataclasses import replace

    wall = replace(WALL, length_m=0.14, courses=2)
    config = replace(CONFIG, max_trials=2, course_retries=1)
    plan = plan_wall(shale_stones, wall, _NoSecondCourse(), config, seed=4)
    retries = plan.metrics["course_retries"]
    assert [r["course"] for r in retries] == [0]
    # the placements: course 0, course 1 (nothing), course 0 again from the empty ground,
    # course 1 again
    runs: list[list[dict]] = []
    for r in plan.metrics["placements"]:
        if not runs or runs[-1][0]["course"] != r["course"]:
            runs.append([])
        runs[-1].append(r)
    assert [run[0]["course"] for run in runs] == [0, 1, 0, 1]
    assert [r["role"] for r in runs[2][:2]] == ["corner", "corner"]
    assert not any(r["placed"] for r in runs[1] + runs[3])
    first, second = ([r["placed"] for r in run if r["placed"]] for run in (runs[0], runs[2]))
    assert retries[0]["stones_per_course"] == [len(first), 0]
    # the plan is the better attempt's first course (the later one on a tie), in its order
    kept = first if len(first) > len(second) else second
    assert [s.stone for s in plan.steps] == kept and {s.course for s in plan.steps} == {0}
    assert sorted(kept + plan.unplaced) == sorted(s.id for s in shale_stones)
    # the planner's world was restored with it: its stones lie where the plan puts them
    assert plan.metrics["max_settling_m"] < 0.005
    assert verify(plan, seconds=1.0, tolerance_m=0.01).passed
    again = plan_wall(shale_stones, wall, _NoSecondCourse(), config, seed=4)
    assert [(s.stone, s.pose) for s in again.steps] == [(s.stone, s.pose) for s in plan.steps]
    # off by default, and then not recorded among the settings
    assert "course_retries" not in PlannerConfig().to_json()


def test_bed_tilt_is_the_angle_of_a_slabs_thinnest_extent_from_vertical():
    import trimesh
    from scipy.spatial.transform import Rotation

    from drystack.geometry import Pose
    from drystack.planner import bed_tilt_deg
    from drystack.stones import stone_from_mesh

    slab = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.02]), "slab")
    for angle in (0.0, 10.0, 45.0, 90.0, 170.0):
        q = Rotation.from_euler("x", angle, degrees=True).as_quat()
        pose = Pose((0.1, 0.0, 0.05), tuple(q))
        # face up or face down is the same bed
        assert bed_tilt_deg(slab, pose) == pytest.approx(min(angle, 180.0 - angle), abs=1e-6)
    # turning it about the vertical does not tilt it
    q = Rotation.from_euler("z", 70.0, degrees=True).as_quat()
    assert bed_tilt_deg(slab, Pose((0, 0, 0), tuple(q))) == pytest.approx(0.0, abs=1e-6)


def test_stones_reserved_for_the_top_course_are_broad_flat_ones_not_tried_below(shale_stones):
    import trimesh

    from drystack.planner import reserved_for_top
    from drystack.stones import stone_from_mesh

    boxes = {
        "broad-slab": [0.10, 0.08, 0.02],
        "narrow-slab": [0.10, 0.03, 0.01],
        "cube": [0.10, 0.10, 0.10],
        "brick": [0.10, 0.05, 0.04],
    }
    stones = [stone_from_mesh(trimesh.creation.box(e), k) for k, e in boxes.items()]
    # the flatter half is the two slabs; of those the broad one has the larger footprint
    assert reserved_for_top(stones, 1) == {"broad-slab"}
    assert reserved_for_top(stones, 2) == {"broad-slab", "narrow-slab"}
    assert reserved_for_top(stones, 0) == frozenset()
    assert "reserve_top_stones" not in PlannerConfig().to_json()

    from dataclasses import replace

    reserved = reserved_for_top(shale_stones, 3)
    config = replace(CONFIG, max_trials=len(shale_stones), reserve_top_stones=3)
    plan = plan_wall(shale_stones, replace(WALL, courses=2), _RefuseAll(), config, seed=4)
    tried = {t["stone"] for r in plan.metrics["placements"] for t in r["trials"]}
    assert {r["course"] for r in plan.metrics["placements"]} == {0}
    assert tried == {s.id for s in shale_stones} - reserved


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


def test_a_bonded_stone_breaks_joint_with_the_course_below():
    from drystack.targets import PlacedStone

    wall = Wall(length_m=0.32, bond_m=0.02)
    # the course below: stones over 0-0.1 and 0.102-0.2 (a joint at 0.100-0.102), 0.2-0.32
    placed = {
        1: PlacedStone(1, "a", 0, "corner", (0.05, 0.0, 0.02), (0.0, 0.1)),
        2: PlacedStone(2, "b", 0, "middle", (0.15, 0.0, 0.02), (0.102, 0.2)),
        3: PlacedStone(3, "c", 0, "corner", (0.26, 0.0, 0.02), (0.205, 0.32)),
    }
    assert wall.joints(list(placed.values())) == [(0.1, 0.102), (0.2, 0.205)]
    short = wall.bond_shortfall
    # a corner of the second course: its outer end is the wall's head, its inner end counts
    assert short((0.0, 0.11), 1, placed) == pytest.approx(0.012)  # 8 mm past the joint
    assert short((0.0, 0.125), 1, placed) == 0.0  # 23 mm past it
    assert short((0.0, 0.085), 1, placed) == pytest.approx(0.005)  # 15 mm short of it
    assert short((0.0, 0.101), 1, placed) == pytest.approx(0.02)  # within it
    assert short((0.0, 0.11), 0, placed) == 0.0  # the first course has no joints below
    # an end against a stone of its own course is that stone's joint, measured when it was laid
    placed[4] = PlacedStone(4, "d", 1, "corner", (0.06, 0.0, 0.06), (0.0, 0.125))
    assert short((0.127, 0.15), 1, placed) == 0.0
    assert short((0.127, 0.19), 1, placed) == pytest.approx(0.01)  # far end 10 mm short of 0.2
    alone = {k: v for k, v in placed.items() if k != 4}
    assert short((0.107, 0.15), 1, alone) == pytest.approx(0.015)  # its near end, 5 mm past
    assert short((0.107, 0.15), 1, {**alone, 7: replace(placed[4], x_range=(0.0, 0.105))}) == 0.0
    # how far each joint of the courses above the first lies from the nearest one below
    placed[5] = PlacedStone(5, "e", 1, "middle", (0.16, 0.0, 0.06), (0.127, 0.19))
    placed[6] = PlacedStone(6, "f", 1, "corner", (0.26, 0.0, 0.06), (0.192, 0.32))
    assert wall.joint_offsets(list(placed.values())) == pytest.approx([0.023, 0.008])
    # a stone within another's extent makes no joint; a gap at a wall's end is one
    inside = [
        PlacedStone(1, "a", 0, "corner", (0.1, 0.0, 0.02), (0.0, 0.2)),
        PlacedStone(2, "b", 0, "middle", (0.08, 0.03, 0.02), (0.05, 0.1)),
        PlacedStone(3, "c", 0, "corner", (0.25, 0.0, 0.02), (0.19, 0.3)),
    ]
    assert wall.joints(inside) == [(0.19, 0.2), (0.3, 0.32)]
    # over a course with no joint at all, a joint is as far from one as the wall is long
    whole = [PlacedStone(1, "a", 0, "corner", (0.16, 0.0, 0.02), (0.0, 0.32))]
    upper = [
        PlacedStone(2, "b", 1, "corner", (0.05, 0.0, 0.06), (0.0, 0.1)),
        PlacedStone(3, "c", 1, "corner", (0.2, 0.0, 0.06), (0.102, 0.32)),
    ]
    assert wall.joint_offsets(whole + upper) == [0.32]
    # off by default, and then left out of the plan's record of the wall
    assert Wall().bond_m is None and "bond_m" not in Wall().to_json()
    assert Wall().bond_shortfall((0.0, 0.101), 1, placed) == 0.0
    with pytest.raises(ValueError):
        Wall(bond_m=0.0)


def test_bonded_spans_lay_a_stones_far_end_clear_of_the_joints_below():
    from drystack.targets import PlacedStone

    wall = Wall(length_m=0.32, bond_spans_m=0.02)
    # the course below: joints at 0.100-0.102 and 0.200-0.205
    below = [
        PlacedStone(1, "a", 0, "corner", (0.05, 0.0, 0.02), (0.0, 0.1)),
        PlacedStone(2, "b", 0, "middle", (0.15, 0.0, 0.02), (0.102, 0.2)),
        PlacedStone(3, "c", 0, "corner", (0.26, 0.0, 0.02), (0.205, 0.32)),
    ]
    # the left corner, its near end at the wall's head (x = 0): it may end before 0.08, between
    # 0.122 and 0.18, or past 0.225
    left = wall.bonded(wall.corner_region("left"), below)
    assert np.ravel(left.span_m) == pytest.approx([0.0, 0.08, 0.122, 0.18, 0.225, 0.32])
    # the right corner, from x = 0.32 toward -x: far ends past 0.225 (span < 0.095), between
    # 0.18 and 0.122 (0.14-0.198), before 0.08 (> 0.24)
    right = wall.bonded(wall.corner_region("right"), below)
    assert np.ravel(right.span_m) == pytest.approx([0.0, 0.095, 0.14, 0.198, 0.24, 0.32])
    # a stone filling a gap from its left end (its near end at 0.137) within the spans it had
    fit = replace(wall, fit_spans=True)
    region = fit.middle_region((0.13, 0.32), "left")
    ((lo, hi),) = region.span_m
    bonded = fit.bonded(region, below)
    assert np.ravel(bonded.span_m) == pytest.approx([lo, 0.043, 0.088, hi])
    for a, b in bonded.span_m:  # a far end anywhere in them clears both joints by 20 mm
        for far in np.linspace(0.137 + a, 0.137 + b, 9):
            clear = min(max(j0 - far, far - j1) for j0, j1 in ((0.1, 0.102), (0.2, 0.205)))
            assert clear >= 0.02 - 1e-9
    # the stone closing a course (released by its CoM), the first course, and off: as it was
    closing = wall.middle_region((0.1, 0.2), "left")
    assert wall.bonded(closing, below) is closing
    assert wall.bonded(left, []).span_m == left.span_m
    assert Wall().bonded(wall.corner_region("left"), below).span_m is None
    assert "bond_spans_m" not in Wall().to_json()
    with pytest.raises(ValueError):
        Wall(bond_spans_m=0.0)
    with pytest.raises(ValueError, match="tight"):
        Wall(bond_spans_m=0.02, joint_m=None)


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


def test_bonded_corners_break_joint_at_the_corners_only():
    from drystack.targets import PlacedStone

    wall = Wall(length_m=0.32, bond_corners_m=0.02)
    below = [
        PlacedStone(1, "a", 0, "corner", (0.05, 0.0, 0.02), (0.0, 0.1)),
        PlacedStone(2, "b", 0, "middle", (0.15, 0.0, 0.02), (0.102, 0.2)),
        PlacedStone(3, "c", 0, "corner", (0.26, 0.0, 0.02), (0.205, 0.32)),
    ]
    spans = replace(wall, bond_corners_m=None, bond_spans_m=0.02)
    corner = wall.corner_region("left")
    # a corner as bond_spans_m would release it; a stone laid from its neighbour as before
    assert wall.bonded(corner, below, "corner") == spans.bonded(corner, below, "corner")
    assert wall.bonded(corner, below, "corner").span_m is not None
    middle = wall.middle_region((0.13, 0.32), "left")
    assert wall.bonded(middle, below, "middle") is middle
    assert spans.bonded(middle, below, "middle") is not middle
    assert "bond_corners_m" not in Wall().to_json()
    assert wall.to_json()["bond_corners_m"] == 0.02
    with pytest.raises(ValueError):
        Wall(bond_corners_m=0.0)
    with pytest.raises(ValueError, match="tight"):
        Wall(bond_corners_m=0.02, joint_m=None)
    with pytest.raises(ValueError, match="bond_spans_m already"):
        Wall(bond_corners_m=0.02, bond_spans_m=0.02)


class _FirstCourseOnly(Policy):
    """The paper's filter in the first course; nothing above it (every trial there fails)."""

    name = "first-course-only"

    def __init__(self):
        from drystack.policies import WallFilter

        self.inner = WallFilter()

    def choose(self, candidates, context, rng):
        if context.course > 0:
            return Decision(None, {"X_F": len(candidates)})
        return self.inner.choose(candidates, context, rng)


def test_a_bonded_corner_is_drawn_from_the_stones_that_can_break_joint(shale_stones):
    from drystack.planner import span_misfit
    from drystack.targets import PlacedStone

    by_id = {s.id: s for s in shale_stones}
    config = replace(CONFIG, max_trials=len(shale_stones))
    for bond in (None, 0.028, 0.035):
        wall = replace(WALL, courses=2, bond_corners_m=bond)
        plan = plan_wall(shale_stones, wall, _FirstCourseOnly(), config, seed=4)
        below = [
            PlacedStone.at(0, by_id[st.stone], st.pose, st.course, st.role) for st in plan.steps
        ]
        assert below and {p.course for p in below} == {0}
        left = next(
            p for p in plan.metrics["placements"] if p["course"] == 1 and p["role"] == "corner"
        )
        spans = (
            replace(wall, bond_corners_m=bond or 0.028)
            .bonded(wall.corner_region("left"), below, "corner")
            .span_m
        )
        left_over = {s.id for s in shale_stones} - {st.stone for st in plan.steps}
        fits = {i for i in left_over if span_misfit(by_id[i], spans) == 0.0}
        tried = {t["stone"] for t in left["trials"]}
        if bond == 0.028:  # some of the stones left can break joint by 2.8 cm, not all
            assert fits and fits != left_over and tried == fits
        elif bond == 0.035:  # none can: every stone left is tried
            assert not fits and tried == left_over
        else:  # off: every stone left, bonded or not
            assert fits != left_over and tried == left_over


def test_quoins_turn_the_corner_stones_across_and_along_the_wall_course_by_course():
    quoins = replace(CONFIG, quoins=True)
    for course, yaw in ((0, 90.0), (1, 0.0), (2, 90.0), (3, 0.0)):
        corner = quoins.feasible_for(course, "corner")
        assert (corner.flat_yaw_deg, corner.flat_yaw_spread_deg) == (yaw, 15.0)
        assert quoins.feasible_for(course, "middle") == CONFIG.feasible
    # a header course stays one, its corners too
    footing = replace(quoins, header_courses=(1,))
    assert footing.feasible_for(1, "corner").flat_yaw_deg == 90.0
    assert "quoins" not in CONFIG.to_json() and quoins.to_json()["quoins"] is True
