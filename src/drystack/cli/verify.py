"""``drystack verify``: rebuild a plan from its file in a fresh world; does it stand (and
survive a shake)?"""

from __future__ import annotations

import json

import numpy as np
from rich.table import Table

from drystack.argtypes import positive_float
from drystack.cli.common import console
from drystack.errors import DrystackError


def cmd_verify(args) -> int:
    from drystack.plan import load_plan
    from drystack.verify import planned_physics, shake, verify

    plan = load_plan(args.plan)
    if not plan.steps:
        raise DrystackError(f"{args.plan}: the plan has no steps")
    physics = planned_physics(plan)
    report = verify(
        plan, seconds=args.seconds, tolerance_m=args.tolerance_mm / 1000, physics=physics
    )
    shaken = None
    if args.shake_mm is not None:
        shaken = shake(
            plan,
            amplitude_m=args.shake_mm / 1000,
            frequency_hz=args.shake_hz,
            seconds=args.shake_seconds,
            direction=args.shake_direction,
            tolerance_m=args.tolerance_mm / 1000,
            physics=physics,
        )
    if args.json:
        figures = None
        if plan.target.get("type") == "wall":
            from drystack.walls.quality import quality, tilt_margin_deg

            figures = quality(plan) | {"tilt_margin_deg": tilt_margin_deg(plan, physics)}
        print(
            json.dumps(
                {
                    "verify": report.to_json(),
                    "shake": shaken.to_json() if shaken else None,
                    "quality": figures,
                },
                indent=2,
            )
        )
    else:
        table = Table(
            title=f"verify {args.plan}: {len(plan.steps)} stones, {args.seconds:g} s standing"
        )
        for col in ("stone", "course", "displacement (mm)", "rotation (deg)", "ok"):
            table.add_column(col, justify="right" if col != "stone" else "left")
        for s in report.stones:
            ok = s.displacement_m <= report.tolerance_m
            table.add_row(
                s.stone,
                str(s.course + 1),
                f"{s.displacement_m * 1000:.2f}",
                f"{np.degrees(s.rotation_rad):.2f}",
                "yes" if ok else "[red]NO[/red]",
            )
        console.print(table)
        verdict = "[green]PASSED[/green]" if report.passed else "[red]FAILED[/red]"
        console.print(
            f"{verdict}: largest displacement {report.max_displacement_m * 1000:.2f} mm (tolerance {args.tolerance_mm:g} mm)",
            soft_wrap=True,
        )

        if shaken:
            what = (
                f"failed after {shaken.failure_time_s:.2f} s ({shaken.first_stone} moved > {args.tolerance_mm:g} mm)"
                if shaken.failed
                else f"survived {shaken.seconds:g} s (largest displacement {shaken.max_displacement_m * 1000:.1f} mm)"
            )
            console.print(
                f"shake {shaken.direction} {shaken.amplitude_m * 1000:g} mm at {shaken.frequency_hz:g} Hz "
                f"(peak {shaken.peak_acceleration_m_s2:.2f} m/s^2): {what}",
                soft_wrap=True,
            )

    ok = report.passed and (shaken is None or not shaken.failed)
    return 0 if ok else 1


def register(subparsers) -> None:
    """Add ``drystack verify`` to the parser."""
    ver = subparsers.add_parser(
        "verify", help="rebuild a plan in a fresh world and check that it stands"
    )
    ver.add_argument("plan", metavar="PLAN")
    ver.add_argument("--seconds", type=positive_float, default=5.0, help="standing time, s")
    ver.add_argument("--tolerance-mm", type=positive_float, default=10.0)
    ver.add_argument("--shake-mm", type=positive_float, help="also shake the base: amplitude, mm")
    ver.add_argument("--shake-hz", type=positive_float, default=2.0)
    ver.add_argument("--shake-seconds", type=positive_float, default=5.0)
    ver.add_argument("--shake-direction", choices=("across", "along"), default="across")
    ver.add_argument("--json", action="store_true")
    ver.set_defaults(func=cmd_verify)
