import numpy as np
import pytest

from drystack.features import Features
from drystack.policies import Candidate, PlacementContext, RandomPolicy, WallFilter


def cand(align=1.0, area=0.001, z=0.02, inter=1, inward=True, x_range=None, bed=0.0, margin=None):
    f = Features(
        com=(0.0, 0.0, z),
        support_area_m2=area,
        support_normal=(0, 0, 1),
        support_centroid=(0, 0, 0),
        thrust_alignment=align,
        top_normal=(0, 0, 1),
        top_slope_rad=0.0,
        top_height_m=z + 0.02,
        bottom_height_m=z - 0.02,
        interlocking=inter,
        touches_ground=False,
        kinetic_energy_j=0.0,
        distance_to_previous_m=None,
        left_height_m=None,
        right_height_m=None,
        bed_area_m2=bed,
        support_margin_m=margin,
    )
    return Candidate(None, f, inward, x_range)


RNG = np.random.default_rng(0)


def test_filter_1_keeps_only_inward_tops():
    cs = [cand(inward=False), cand(inward=True), cand(inward=False)]
    d = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    assert d.sizes["X_F1"] == 1 and d.index == 1


def test_filter_2_keeps_alignment_at_least_the_mean_of_x_f1():
    # the outward pose's high alignment must not raise the mean: it is out after Filter 1
    cs = [cand(align=0.99, inward=False), cand(align=0.9), cand(align=0.8), cand(align=0.7)]
    d = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    assert d.sizes["X_F2"] == 2  # mean of 0.9, 0.8, 0.7 is 0.8: 0.9 and 0.8 pass


def test_filter_3_uses_the_mean_area_of_all_stable_poses():
    # X_F areas: mean 0.0025; the survivors of Filters 1-2 are compared with it
    cs = [cand(area=0.007, inward=False), cand(area=0.002), cand(area=0.0005), cand(area=0.0005)]
    d = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    assert d.sizes["X_F2"] == 3 and d.sizes["X_F3"] == 0 and d.index is None


def test_filter_4_applies_to_middle_stones_only():
    cs = [cand(z=0.03), cand(z=0.05)]
    mid = WallFilter().choose(cs, PlacementContext("middle", corner_heights_m=(0.04, 0.04)), RNG)
    assert mid.sizes["X_F4"] == 1 and mid.index == 0
    corner = WallFilter().choose(cs, PlacementContext("corner", corner_heights_m=(0.04,)), RNG)
    assert corner.sizes["X_F4"] == 2
    no_corners = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    assert no_corners.sizes["X_F4"] == 2


def test_filter_5_keeps_interlocking_at_least_the_mean():
    cs = [cand(inter=1), cand(inter=2), cand(inter=3)]
    d = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    assert d.sizes["X_F5"] == 2 and d.index in (1, 2)


def test_sets_shrink_in_order_and_choice_is_seeded():
    rng = np.random.default_rng(5)
    cs = [
        cand(align=a, area=r, inter=i, inward=w)
        for a, r, i, w in zip(
            rng.random(40), rng.random(40), rng.integers(0, 4, 40), rng.random(40) < 0.7
        )
    ]
    d1 = WallFilter().choose(cs, PlacementContext("middle"), np.random.default_rng(1))
    d2 = WallFilter().choose(cs, PlacementContext("middle"), np.random.default_rng(1))
    sizes = list(d1.sizes.values())
    assert sizes == sorted(sizes, reverse=True) and list(d1.sizes) == [
        "X_F",
        "X_F1",
        "X_F2",
        "X_F3",
        "X_F4",
        "X_F5",
    ]
    assert d1 == d2


def test_random_policy_and_empty_sets():
    assert WallFilter().choose([], PlacementContext("corner"), RNG).index is None
    assert RandomPolicy().choose([], PlacementContext("corner"), RNG).index is None
    d = RandomPolicy().choose([cand(), cand()], PlacementContext("middle"), RNG)
    assert d.index in (0, 1) and d.sizes == {"X_F": 2}


def test_the_relaxed_filter_falls_back_to_the_last_non_empty_set():
    # the Filter 3 case above: X_F3 is empty, so relaxed draws from X_F2 and says so
    cs = [cand(area=0.007, inward=False), cand(area=0.002), cand(area=0.0005), cand(area=0.0005)]
    strict = WallFilter().choose(cs, PlacementContext("middle"), RNG)
    relaxed = WallFilter(relax=True).choose(cs, PlacementContext("middle"), RNG)
    assert strict.index is None and "relaxed" not in strict.sizes
    assert relaxed.sizes["relaxed"] == 3 and relaxed.index in (1, 2, 3)
    assert {k: v for k, v in relaxed.sizes.items() if k != "relaxed"} == strict.sizes
    # when X_F5 is not empty the two agree; with no inward top there is nothing to relax to
    full = [cand(inter=1), cand(inter=2)]
    assert WallFilter(relax=True).choose(full, PlacementContext("middle"), RNG).index == 1
    outward = [cand(inward=False)]
    assert WallFilter(relax=True).choose(outward, PlacementContext("middle"), RNG).index is None


def test_with_a_course_line_the_filter_takes_the_top_nearest_it():
    # all three pass Filters 1-5 (equal features); tops are z + 0.02
    cs = [cand(z=0.03), cand(z=0.02), cand(z=0.025)]
    assert WallFilter().choose(cs, PlacementContext("corner", course_line_m=0.045), RNG).index == 2
    assert WallFilter().choose(cs, PlacementContext("corner", course_line_m=0.0), RNG).index == 1


def test_the_stone_closing_a_course_leaves_the_narrower_joints():
    # equal tops; in a gap 0.10-0.20 the second leaves joints of 5 mm, the others 30 and 25 mm
    cs = [cand(x_range=(0.13, 0.19)), cand(x_range=(0.105, 0.195)), cand(x_range=(0.10, 0.175))]
    closing = PlacementContext("middle", course_line_m=0.04, closing_gap_m=(0.10, 0.20))
    assert WallFilter().choose(cs, closing, RNG).index == 1
    # a top off the line by 3 cm weighs as much as a joint 3 cm wider
    cs[1] = cand(z=0.05, x_range=(0.105, 0.195))
    assert WallFilter().choose(cs, closing, RNG).index == 2
    # without a gap to close only the tops count: the first of the equal ones
    assert WallFilter().choose(cs, PlacementContext("middle", course_line_m=0.04), RNG).index == 0


def test_the_margin_filter_keeps_margins_at_least_the_mean_and_drops_poses_without_one():
    order = ("inward", "thrust", "area", "margin", "height", "interlock")
    # margins 0.004, 0.012, 0.014 (mean 0.01) and one support spanning no area
    cs = [cand(margin=0.004), cand(margin=0.012), cand(margin=None), cand(margin=0.014)]
    d = WallFilter(filters=order).choose(cs, PlacementContext("middle"), RNG)
    assert d.sizes["X_F3"] == 4 and d.sizes["X_F4"] == 2 and d.index in (1, 3)
    # not applied unless named: the paper's filters keep all four
    assert WallFilter().choose(cs, PlacementContext("middle"), RNG).sizes["X_F5"] == 4
    none = WallFilter(filters=order).choose([cand(), cand()], PlacementContext("middle"), RNG)
    assert none.sizes["X_F4"] == 0 and none.index is None
    with pytest.raises(ValueError, match="unknown wall filters"):
        WallFilter(filters=("inward", "rocking"))
