"""The placed stones as a simulator's world: URDF (one file per stone) or SDF (one world file).

Every stone is a rigid body in its own frame (origin at the centre of mass, principal axes),
so its inertia is diagonal, at the link origin; it collides as its convex parts (the hulls
drystack's own world uses, one mesh file and one ``<collision>`` each) and looks like its full
mesh. Meshes are OBJ files in metres in ``meshes/`` beside the world files.

Friction: PyBullet multiplies the two bodies' coefficients of a contact, so the URDF's
``<contact><lateral_friction>`` holds the square root of the stone's coefficient (two stones
then meet with it, as in drystack's own world, :func:`drystack.physics.engine_friction`); SDF's
``<surface><friction>`` holds the coefficient itself (Gazebo's engines combine two surfaces by
their minimum) and, for Bullet, its square root again, also in the link's ``<contact>``, the
element PyBullet's SDF reader takes it from.

PyBullet's ``loadSDF`` reads mass, poses and friction from the file but guesses the inertia
from the collision shapes' bounding box (it has no ``URDF_USE_INERTIA_FROM_FILE`` flag); set
``localInertiaDiagonal`` from the file's ``<inertia>`` where it matters.

- ``urdf``: ``<out>/stones/<id>.urdf``, ``<out>/ground.urdf`` (a static box whose top is
  z = 0) and ``<out>/world.json`` (``drystack.urdf-world/1``): each URDF's pose in the world in
  build order and the engine settings the plan was made with. Load each URDF at its pose; in
  PyBullet pass ``flags=URDF_USE_INERTIA_FROM_FILE`` (else it guesses the inertia from the
  bounding box).
- ``sdf``: ``<out>/world.sdf`` (SDF 1.6): a static ground plane and one model per placed stone at its
  pose (``x y z roll pitch yaw``, the rotation ``Rz(yaw) Ry(pitch) Rx(roll)``), in build order.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

from scipy.spatial import ConvexHull

from drystack import __version__
from drystack.fileio import atomic_write_json, atomic_write_text, json_ready
from drystack.physics import engine_friction
from drystack.plan import Plan
from drystack.render import COURSE_COLOURS
from drystack.stones import Stone, obj_text
from drystack.verify import planned_physics

URDF_WORLD_FORMAT = "drystack.urdf-world/1"
GROUND_HALF_SIZE_M = 5.0


def _num(x: float) -> str:
    return repr(float(x))  # round-trips exactly


def _vec(v) -> str:
    return " ".join(_num(x) for x in v)


def _rgba(course: int) -> tuple[float, float, float, float]:
    from matplotlib.colors import to_rgba

    return to_rgba(COURSE_COLOURS[course % len(COURSE_COLOURS)])


def write_meshes(stone: Stone, folder: Path) -> tuple[str, list[str]]:
    """The stone's surface and each convex part as OBJ files in ``folder``; (surface, parts)
    file names."""
    visual = f"{stone.id}.obj"
    atomic_write_text(
        folder / visual, obj_text(stone.vertices, stone.faces, f"{stone.id}, CoM frame, m")
    )
    parts = []
    for k, part in enumerate(stone.parts):
        name = f"{stone.id}.part{k}.obj"
        hull = ConvexHull(part)
        atomic_write_text(
            folder / name, obj_text(part, hull.simplices, f"{stone.id} convex part {k}, m")
        )
        parts.append(name)
    return visual, parts


def _inertia_xml(stone: Stone, sdf: bool) -> str:
    ixx, iyy, izz = (_num(v) for v in stone.inertia_kg_m2)
    if sdf:
        return (
            f"<inertial><pose>0 0 0 0 0 0</pose><mass>{_num(stone.mass_kg)}</mass><inertia>"
            f"<ixx>{ixx}</ixx><ixy>0</ixy><ixz>0</ixz><iyy>{iyy}</iyy><iyz>0</iyz><izz>{izz}</izz>"
            "</inertia></inertial>"
        )
    return (
        f'<inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{_num(stone.mass_kg)}"/>'
        f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>'
    )


def stone_urdf(stone: Stone, visual: str, parts: list[str], course: int = 0) -> str:
    """A one-link URDF of ``stone`` (mesh paths relative to the URDF's folder)."""
    r, g, b, a = _rgba(course)
    collisions = "\n".join(
        f'    <collision name="part{k}"><origin xyz="0 0 0" rpy="0 0 0"/>'
        f"<geometry><mesh filename={quoteattr(p)}/></geometry></collision>"
        for k, p in enumerate(parts)
    )
    mu = engine_friction(stone.friction)
    return f"""<?xml version="1.0"?>
<!-- drystack {escape(__version__)}: stone {escape(stone.id)}; link frame = the stone's centre-of-mass frame
     (principal axes); friction {stone.friction:g}, stored as its square root for PyBullet, which
     multiplies the two bodies' values of a contact -->
<robot name={quoteattr(stone.id)}>
  <link name="stone">
    <contact><lateral_friction value="{_num(mu)}"/><rolling_friction value="0"/><spinning_friction value="0"/></contact>
    {_inertia_xml(stone, sdf=False)}
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename={quoteattr(visual)}/></geometry>
      <material name="course{course}"><color rgba="{r:.3f} {g:.3f} {b:.3f} {a:.3f}"/></material></visual>
{collisions}
  </link>
</robot>
"""


def ground_urdf(friction: float) -> str:
    """A static box whose top face is the plane z = 0."""
    h = GROUND_HALF_SIZE_M
    return f"""<?xml version="1.0"?>
<!-- drystack {escape(__version__)}: the ground, a static box with its top at z = 0; friction {friction:g}
     stored as its square root for PyBullet -->
<robot name="ground">
  <link name="ground">
    <contact><lateral_friction value="{_num(engine_friction(friction))}"/></contact>
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <collision><origin xyz="0 0 {_num(-h / 10)}" rpy="0 0 0"/><geometry><box size="{_num(2 * h)} {_num(2 * h)} {_num(h / 5)}"/></geometry></collision>
  </link>
</robot>
"""


def export_urdf(plan: Plan, out: str | Path) -> Path:
    """Write the plan's placed stones as a URDF world into the folder ``out`` (see the
    module's docstring); returns ``out/world.json``."""
    from drystack.exports.build_order import placements

    out = Path(out)
    physics = planned_physics(plan)
    rows = []
    for p in placements(plan):
        visual, parts = write_meshes(p.stone, out / "meshes")
        rel = [f"../meshes/{n}" for n in (visual, *parts)]
        urdf = f"stones/{p.stone.id}.urdf"
        atomic_write_text(out / urdf, stone_urdf(p.stone, rel[0], rel[1:], p.course))
        rows.append(
            {
                "order": p.order,
                "stone": p.stone.id,
                "urdf": urdf,
                "course": p.course,
                "role": p.role,
                "position": list(p.pose.position),
                "quat_xyzw": list(p.pose.quat_xyzw),
                "mass_kg": p.stone.mass_kg,
                "friction": p.stone.friction,
            }
        )
    atomic_write_text(out / "ground.urdf", ground_urdf(physics.ground_friction))
    world = {
        "format": URDF_WORLD_FORMAT,
        "drystack": __version__,
        "units": {"length": "m", "mass": "kg", "time": "s"},
        "quaternion_order": "xyzw",
        "frame": "z up; each URDF's link frame is its stone's centre-of-mass frame; load it at "
        "'position' and 'quat_xyzw' (PyBullet: flags=URDF_USE_INERTIA_FROM_FILE)",
        "ground": {"urdf": "ground.urdf", "static": True, "top_z_m": 0.0},
        "gravity_m_s2": [0.0, 0.0, -physics.gravity_m_s2],
        "physics": physics.to_json(),
        "target": plan.target,
        "stones": rows,
    }
    return atomic_write_json(out / "world.json", json_ready(world))


def _sdf_pose(position, quat_xyzw) -> str:
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_quat(quat_xyzw).as_euler("xyz")  # extrinsic x, y, z: SDF's roll pitch yaw
    return f"{_vec(position)} {_vec(rpy)}"


def _surface(friction: float) -> str:
    mu = _num(friction)
    return (
        f"<surface><friction><ode><mu>{mu}</mu><mu2>{mu}</mu2></ode>"
        f"<bullet><friction>{_num(engine_friction(friction))}</friction></bullet></friction></surface>"
    )


def _bullet_contact(friction: float) -> str:
    """PyBullet's own friction element (its SDF reader takes a link's friction from it alone;
    other readers skip it)."""
    return (
        f"<contact><lateral_friction>{_num(engine_friction(friction))}</lateral_friction></contact>"
    )


def export_sdf(plan: Plan, out: str | Path) -> Path:
    """Write the plan's placed stones as an SDF world into the folder ``out`` (see the
    module's docstring); returns ``out/world.sdf``."""
    from drystack.exports.build_order import placements

    out = Path(out)
    physics = planned_physics(plan)
    models = []
    for p in placements(plan):
        s = p.stone
        visual, parts = write_meshes(s, out / "meshes")
        r, g, b, a = _rgba(p.course)
        collisions = "".join(
            f'<collision name="part{k}"><geometry><mesh><uri>meshes/{escape(n)}</uri></mesh>'
            f"</geometry>{_surface(s.friction)}</collision>"
            for k, n in enumerate(parts)
        )
        models.append(
            f"""    <model name={quoteattr(s.id)}>
      <!-- step {p.order + 1}: course {p.course + 1}, {escape(p.role)} -->
      <pose>{_sdf_pose(p.pose.position, p.pose.quat_xyzw)}</pose>
      <link name="stone">
        {_bullet_contact(s.friction)}
        {_inertia_xml(s, sdf=True)}
        {collisions}
        <visual name="visual"><geometry><mesh><uri>meshes/{escape(visual)}</uri></mesh></geometry>
          <material><diffuse>{r:.3f} {g:.3f} {b:.3f} {a:.3f}</diffuse></material></visual>
      </link>
    </model>"""
        )
    h = _num(2 * GROUND_HALF_SIZE_M)
    text = f"""<?xml version="1.0"?>
<!-- drystack {escape(__version__)}: the placed stones of a plan on the ground, in build order; each
     model's frame is its stone's centre-of-mass frame (principal axes); SI units -->
<sdf version="1.6">
  <world name="drystack">
    <gravity>0 0 {_num(-physics.gravity_m_s2)}</gravity>
    <physics name="plan" type="bullet"><max_step_size>{_num(physics.timestep_s)}</max_step_size></physics>
    <model name="ground">
      <static>1</static>
      <link name="ground">
        {_bullet_contact(physics.ground_friction)}
        <collision name="plane"><geometry><plane><normal>0 0 1</normal><size>{h} {h}</size></plane></geometry>{_surface(physics.ground_friction)}</collision>
      </link>
    </model>
{chr(10).join(models)}
  </world>
</sdf>
"""
    return atomic_write_text(out / "world.sdf", text)
