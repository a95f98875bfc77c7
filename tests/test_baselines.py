"""The tower policies on candidates with known features: each baseline's cost (Furrer et al.'s
terms and the weighted sum), the paper's tower filter, and the Bayesian optimisation of the
weights on a tiny problem."""

import math

import numpy as np
import pytest

from drystack.bench.towers import bayes_tune, weights_from_log10
from drystack.features import Features
from drystack.policies import (
    COST_TERMS,
    TOWER_METHODS,
    CostPolicy,
    CostWeights,
    PlacementContext,
    RandomPolicy,
    TowerFilter,
    tower_policy,
    unit_weights,
)
from drystack.policies import Candidate as C

CTX = PlacementContext("tower")


def cand(area=1e-4, ke=1e-9, dist=0.04, align=0.95, slope=0.1):
    f = Features(
        com=(0.0, 0.0, 0.05),
        support_area_m2=area,
        support_normal=(0, 0, 1),
        support_centroid=(0, 0, 0.03),
        thrust_alignment=align,
        top_normal=(0, 0, 1),
        top_slope_rad=slope,
        top_height_m=0.07,
        bottom_height_m=0.03,
        interlocking=1,
        touches_ground=False,
        kinetic_energy_j=ke,
        distance_to_previous_m=dist,
        left_height_m=None,
        right_height_m=None,
    )
    return C(None, f, True)


def choose(method, cands, seed=0, **kw):
    return tower_policy(method, **kw).choose(cands, CTX, np.random.default_rng(seed))


def test_single_term_costs_have_the_paper_s_values():
    c = cand(area=2e-4, ke=3e-9, dist=0.05, align=0.8).features
    assert COST_TERMS["area"](c) == pytest.approx(1 / 2e-4)
    assert COST_TERMS["kinetic-energy"](c) == pytest.approx(3e-9)
    assert COST_TERMS["distance"](c) == pytest.approx(0.05)
    assert COST_TERMS["deviation-mult"](c) == pytest.approx(0.8)
    assert COST_TERMS["deviation-div"](c) == pytest.approx(1 / 0.8)
    # no contact area, no alignment: an infinite cost, never a division error
    z = cand(area=0.0, align=0.0).features
    assert math.isinf(COST_TERMS["area"](z)) and math.isinf(COST_TERMS["deviation-div"](z))


@pytest.mark.parametrize(
    "method, best",
    [
        ("area", 1),  # largest contact area
        ("kinetic-energy", 2),  # least kinetic energy
        ("distance", 0),  # nearest the previous stone
        ("deviation-mult", 0),  # least |n.v| (Eq. 3 as printed)
        ("deviation-div", 2),  # largest |n.v| (the paper's modified term)
    ],
)
def test_each_baseline_picks_the_candidate_of_least_cost(method, best):
    cs = [
        cand(area=1e-4, ke=5e-9, dist=0.03, align=0.80),
        cand(area=4e-4, ke=2e-9, dist=0.05, align=0.90),
        cand(area=2e-4, ke=1e-9, dist=0.04, align=0.99),
    ]
    d = choose(method, cs)
    assert d.index == best and d.sizes == {"X_F": 3}


def test_weighted_cost_is_eq_3_with_the_modified_last_term():
    w = CostWeights(area=2e-4, kinetic_energy=3e8, distance=50.0, deviation=0.5)
    c = cand(area=1e-4, ke=2e-9, dist=0.04, align=0.8)
    policy = tower_policy("weighted", weights=w)
    expected = 2e-4 / 1e-4 + 3e8 * 2e-9 + 50.0 * 0.04 + 0.5 / 0.8
    assert policy.cost(c.features) == pytest.approx(expected)
    assert policy.local_search and not tower_policy("weighted", w, local_search=False).local_search
    # the weights decide: a large distance weight prefers the near pose, a large area weight the big one
    cs = [cand(area=1e-4, dist=0.02), cand(area=5e-4, dist=0.06)]
    near = CostWeights(area=1e-6, kinetic_energy=0.0, distance=100.0, deviation=0.0)
    big = CostWeights(area=1e-3, kinetic_energy=0.0, distance=1.0, deviation=0.0)
    assert choose("weighted", cs, weights=near).index == 0
    assert choose("weighted", cs, weights=big).index == 1


def test_infinite_costs_rank_last_and_ties_are_broken_by_the_seed():
    cs = [cand(area=0.0), cand(area=1e-4), cand(area=0.0)]
    assert choose("area", cs).index == 1
    ties = [cand(dist=0.03) for _ in range(6)]
    picks = {choose("distance", ties, seed=s).index for s in range(20)}
    assert len(picks) > 1
    assert choose("distance", ties, seed=3) == choose("distance", ties, seed=3)
    assert choose("area", []).index is None


def test_tower_filter_keeps_area_then_distance_then_slope_against_the_mean():
    cs = [
        cand(area=1e-4, dist=0.01, slope=0.0),  # small area: out at Filter 1
        cand(area=3e-4, dist=0.05, slope=0.0),  # far: out at Filter 2
        cand(area=3e-4, dist=0.02, slope=0.3),  # steep top: out at Filter 3
        cand(area=3e-4, dist=0.02, slope=0.1),  # the one
    ]
    # areas mean 2.5e-4: three pass; distances 0.05, 0.02, 0.02 mean 0.03: two pass;
    # slopes 0.3, 0.1 mean 0.2: one passes
    d = TowerFilter().choose(cs, CTX, np.random.default_rng(0))
    assert d.sizes == {"X_F": 4, "X_F1": 3, "X_F2": 2, "X_F3": 1}
    assert d.index == 3
    assert TowerFilter().choose([], CTX, np.random.default_rng(0)).index is None
    # the mean of a set never empties it
    same = [cand() for _ in range(3)]
    assert TowerFilter().choose(same, CTX, np.random.default_rng(0)).sizes["X_F3"] == 3


def test_every_method_has_a_policy_with_its_name():
    for m in TOWER_METHODS:
        p = tower_policy(m)
        assert p.name == m or (m == "random" and isinstance(p, RandomPolicy))
    assert isinstance(tower_policy("weighted"), CostPolicy)
    with pytest.raises(ValueError, match="unknown tower method"):
        tower_policy("cheapest")
    with pytest.raises(ValueError, match="unknown cost terms"):
        CostPolicy("x", {"height": 1.0})


def test_weights_round_trip_and_log_space():
    w = unit_weights()
    assert CostWeights.from_json(w.to_json()) == w
    up = weights_from_log10(
        {"area": 1.0, "kinetic_energy": 0.0, "distance": -1.0, "deviation": 0.0}, w
    )
    assert up.area == pytest.approx(10 * w.area) and up.distance == pytest.approx(w.distance / 10)


def test_bayesian_optimisation_improves_on_its_starting_weights():
    # A tiny problem with a known answer: 40 placements of 6 candidates each; the "good"
    # candidate of each is the one a hidden weighting (mostly distance) prefers. The objective
    # is the fraction of placements where the weighted cost picks it.
    rng = np.random.default_rng(7)
    sets = [
        [
            cand(
                area=rng.uniform(0.5e-4, 3e-4),
                ke=rng.uniform(1e-10, 1e-8),
                dist=rng.uniform(0.02, 0.06),
                align=rng.uniform(0.85, 1.0),
            )
            for _ in range(6)
        ]
        for _ in range(40)
    ]
    hidden = CostPolicy(
        "hidden",
        CostWeights(area=1e-6, kinetic_energy=1e6, distance=300.0, deviation=1.0).as_terms(),
    )
    good = [hidden.choose(s, CTX, np.random.default_rng(0)).index for s in sets]

    def objective(w: CostWeights) -> float:
        p = CostPolicy("weighted", w.as_terms())
        return float(
            np.mean(
                [p.choose(s, CTX, np.random.default_rng(0)).index == g for s, g in zip(sets, good)]
            )
        )

    start = unit_weights()
    result = bayes_tune(objective, start, calls=14, span_log10=2.0, seed=3, noise=1e-4)
    assert result["start_objective"] == pytest.approx(objective(start))
    assert result["objective"] > result["start_objective"] + 0.1
    assert result["objective"] == pytest.approx(objective(CostWeights.from_json(result["weights"])))
    assert len(result["calls"]) == 14 and result["calls"][0]["log10"] == {
        "area": 0.0,
        "kinetic_energy": 0.0,
        "distance": 0.0,
        "deviation": 0.0,
    }
