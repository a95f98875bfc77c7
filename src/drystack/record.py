"""A planning run as a Rerun recording (``drystack wall --record run.rrd``; the optional extra
``drystack[rerun]``, the ``rerun-sdk`` package).

The recording is made from the finished plan, step by step, on the timeline ``placement``
(1 the first stone): at placement k the stone of step k appears at its chosen pose (its mesh
in its own frame under ``world/stones/<id>/mesh``, the pose as the ``Transform3D`` of
``world/stones/<id>``), so the structure after each placement is what the viewer shows at k;
``world/chosen`` marks the chosen centre of mass. Per placement, ``plan/sets/<name>`` hold the
sizes of the sets the choice was made from (the feasible poses the engine kept, each filter's
survivors), ``plan/candidates`` and ``plan/trial`` what the choice cost, ``plan/height_m`` the
structure's height, and ``plan/log`` a line about the step. The individual feasible poses and
survivors are not in the plan file, so they are not in the recording. Open it with
``rerun run.rrd``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from drystack.errors import DrystackError
from drystack.plan import Plan

INSTALL_HINT = "pip install 'drystack[rerun]' (the rerun-sdk package)"
TIMELINE = "placement"


def require_rerun():
    """The ``rerun`` module.

    Raises:
        DrystackError: rerun-sdk is not installed (one line saying what to install).
    """
    try:
        import rerun
    except ImportError:
        raise DrystackError(f"--record needs Rerun: {INSTALL_HINT}") from None
    return rerun


def _rgb(course: int) -> list[int]:
    from matplotlib.colors import to_rgb

    from drystack.render import COURSE_COLOURS

    return [int(round(255 * c)) for c in to_rgb(COURSE_COLOURS[course % len(COURSE_COLOURS)])]


def _log_plan(rec, rr, plan: Plan) -> None:
    target = plan.target or {}
    if target.get("type") == "wall" and "length_m" in target and "thickness_m" in target:
        x0, length, half = target.get("x0_m", 0.0), target["length_m"], target["thickness_m"] / 2
        corners = [[x0, -half, 0], [x0 + length, -half, 0], [x0 + length, half, 0], [x0, half, 0]]
        rec.log(
            "world/target",
            rr.LineStrips3D([[*corners, corners[0]]], colors=[[90, 90, 90]]),
            static=True,
        )
    top = 0.0
    for k, step in enumerate(plan.steps):
        stone = plan.stones[step.stone]
        rgb = _rgb(step.course)
        entity = f"world/stones/{stone.id}"
        rec.log(
            f"{entity}/mesh",
            rr.Mesh3D(
                vertex_positions=np.asarray(stone.vertices, dtype=np.float32),
                triangle_indices=np.asarray(stone.faces, dtype=np.uint32),
                vertex_colors=np.tile(rgb, (len(stone.vertices), 1)).astype(np.uint8),
            ),
            static=True,
        )
        rec.set_time(TIMELINE, sequence=k + 1)
        rec.log(
            entity,
            rr.Transform3D(
                translation=list(step.pose.position),
                quaternion=rr.Quaternion(xyzw=list(step.pose.quat_xyzw)),
            ),
        )
        rec.log(
            "world/chosen",
            rr.Points3D([list(step.pose.position)], radii=[0.003], colors=[rgb], labels=[stone.id]),
        )
        top = max(top, float(step.pose.apply(stone.vertices)[:, 2].max()))
        for name, size in step.filter_sizes.items():
            rec.log(f"plan/sets/{name}", rr.Scalars(float(size)))
        rec.log("plan/candidates", rr.Scalars(float(step.candidates)))
        rec.log("plan/trial", rr.Scalars(float(step.trial)))
        rec.log("plan/height_m", rr.Scalars(top))
        sizes = ", ".join(f"{n} {v}" for n, v in step.filter_sizes.items()) or "-"
        rec.log(
            "plan/log",
            rr.TextLog(
                f"placement {k + 1}: {stone.id}, course {step.course + 1}, {step.role}; "
                f"sets {sizes}; {step.candidates} candidates, trial {step.trial}"
            ),
        )


def record_plan(plan: Plan, path: str | Path, application_id: str = "drystack") -> Path:
    """Write ``plan``'s placements as a Rerun recording to ``path`` (``.rrd``; see the module's
    docstring), atomically.

    Raises:
        DrystackError: rerun-sdk is not installed.
    """
    rr = require_rerun()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        # a stream of its own (no global recording), with a recording id from the plan's seed so
        # that the same plan gives the same ids
        rec = rr.RecordingStream(application_id, recording_id=f"drystack-seed-{plan.seed}")
        rec.save(tmp)
        _log_plan(rec, rr, plan)
        rec.flush()
        rec.disconnect()
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
