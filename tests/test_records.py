"""The one reader of recorded settings (issue 43, item 4): drystack.records.from_json builds a
(nested) frozen config from a JSON object and refuses unknown or ill-typed fields in one line
that names the field's path; every config reads back what it records."""

import json
import math
from dataclasses import asdict, replace

import pytest

from drystack.errors import DrystackError
from drystack.feasible_config import FeasibleConfig
from drystack.physics import PhysicsConfig
from drystack.planner_config import PlannerConfig
from drystack.records import from_json
from drystack.support import SupportConfig
from drystack.targets import Wall
from drystack.towers import LookaheadConfig, TowerConfig
from drystack.walls.layout import LayoutConfig
from drystack.walls.mason import MasonConfig


def record(config) -> dict:
    """What a plan records of ``config``, through a JSON file."""
    d = config.to_json() if hasattr(config, "to_json") else asdict(config)
    d = {k: v for k, v in d.items() if not (k == "type" and isinstance(config, Wall))}
    d = {k: v for k, v in d.items() if k not in ("planner", "format")}
    return json.loads(json.dumps(d))


CHANGED = [
    PlannerConfig(
        max_trials=3,
        plan_drift_m=None,
        header_courses=(0, 2),
        shake_commit_m=0.002,
        stone_order="broad-first",
        feasible=FeasibleConfig(sampler="flat", hold_steps=30, release_heights="hulls"),
        physics=PhysicsConfig(friction_anchor=True, solver_iterations=80),
        support=SupportConfig(method="contacts"),
    ),
    FeasibleConfig(dynamics="local", accept_angle_deg=30.0, max_structure_shift_m=0.01),
    Wall(length_m=0.5, courses=2, joint_m=None, corner_offset_m=0.01),
    PhysicsConfig(timestep_s=1 / 480, ground_friction=0.5),
    SupportConfig(method="geometric", surface="mesh", face_samples=0),
    TowerConfig(
        max_trials=7,
        verify_commit_s=5.0,
        stone_order="broad-first",
        lookahead=LookaheadConfig(candidates=3),
    ),
    MasonConfig(choices=4, shifts_m=(0.0, 0.002), layout=LayoutConfig(beam=12)),
    LayoutConfig(bond_m=0.03, max_stones=5),
]


@pytest.mark.parametrize("config", CHANGED, ids=lambda c: type(c).__name__)
def test_every_config_reads_back_what_it_records(config):
    cls = type(config)
    assert from_json(cls, record(cls()), "plan.json") == cls()
    assert from_json(cls, record(config), "plan.json") == config
    assert from_json(cls(), {}, "plan.json") == cls()


@pytest.mark.parametrize(
    "value, error",
    [
        (
            {"feasible": {"hold_steps": "ten"}},
            "planner.feasible.hold_steps: 'ten' is not an integer",
        ),
        ({"feasible": {"hold_stepz": 1}}, "planner.feasible: unknown field 'hold_stepz'"),
        ({"commit_seconds": math.nan}, "planner.commit_seconds: nan is not a finite number"),
        ({"commit_seconds": math.inf}, "planner.commit_seconds: inf is not a finite number"),
        ({"level_courses": 1}, "planner.level_courses: 1 is not true or false"),
        ({"physics": {"timestep_s": "fast"}}, "planner.physics.timestep_s: 'fast' is not a finite"),
        (
            {"physics": {"solver_iterations": 0}},
            "planner.physics.solver_iterations: 0 is not positive",
        ),
        ({"support": {"method": "telepathy"}}, "planner.support.method: 'telepathy' is not one of"),
        ({"bed_probes": 2}, "planner.bed_probes: 2: this option was retired"),
        ([], "planner: [] is not an object"),
    ],
)
def test_a_bad_field_is_refused_in_one_line_naming_its_path(value, error):
    with pytest.raises(DrystackError) as e:
        from_json(PlannerConfig, value, "planner")
    assert str(e.value).startswith(error) and "\n" not in str(e.value)


def test_retired_fields_at_their_off_values_still_load():
    old = {**PlannerConfig.RETIRED, "feasible": FeasibleConfig.RETIRED}
    assert from_json(PlannerConfig, old, "plan.json") == PlannerConfig()
    assert from_json(Wall, Wall.RETIRED, "wall") == Wall()


def test_a_base_keeps_what_the_record_leaves_out():
    base = replace(PlannerConfig(), max_trials=4)
    assert from_json(base, {"fit_bin_m": 0.003}, "x") == replace(base, fit_bin_m=0.003)


def test_an_infinite_setting_is_recorded_as_inf_and_read_back_where_its_field_allows_it():
    """JSON has no infinity: the paper's exact settle test (no structure limit, no early exit)
    is recorded as "inf" and read back; a field that may not be infinite refuses it."""
    paper_test = FeasibleConfig(max_structure_shift_m=math.inf, early_exit_factor=math.inf)
    config = replace(PlannerConfig(), feasible=paper_test)
    rest = {k: v for k, v in config.to_json().items() if k not in ("planner", "format")}
    assert rest["feasible"]["early_exit_factor"] == "inf"
    assert from_json(PlannerConfig, json.loads(json.dumps(rest, allow_nan=False)), "x") == config
    with pytest.raises(DrystackError, match=r"x.hold_drift_m: 'inf' is not a finite number"):
        from_json(FeasibleConfig, {"hold_drift_m": "inf"}, "x")
    with pytest.raises(DrystackError, match=r"x.max_trials: 'inf' is not an integer"):
        from_json(PlannerConfig, {"max_trials": "inf"}, "x")


def test_a_settings_format_this_drystack_does_not_read_is_refused(tmp_path, capsys):
    from drystack.cli import main

    settings = tmp_path / "newer.json"
    settings.write_text(json.dumps({"planner": "mason", "format": 9}))
    code = main(
        ["wall", "--generate", "shale:8", "--config", str(settings), "--out", str(tmp_path / "w")]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "format: 9 is not a settings format" in err[0]
    assert not (tmp_path / "w").exists()
