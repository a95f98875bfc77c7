"""A simulated arm for execution: the Franka Panda of ``pybullet_data`` standing in for the UR5.

Each stone is presented in a pick-up area beside the structure, held in a fixture in its planned
orientation. The hand keeps a fixed orientation, pointing straight down, turned about the
vertical only so that its fingers close across the stone's narrowest horizontal extent (a
parallel gripper can only hold a stone that way). The arm moves above the stone, descends,
closes its fingers, lifts, carries it over its target, descends to the release pose and stops
early if the stone touches the structure, opens its fingers and retreats upward. Everything is
simulated in the execution world, so the fingers opening, the hand descending beside a
neighbour, or the carried stone swinging into the structure move placed stones, and that is
counted as any other disturbance. The grasp is a fixed constraint between the hand and the
stone once the fingers have closed (friction grasps of irregular stones are a simulation study
of their own); releasing removes it before the fingers open.

Joint motion: the hand follows straight Cartesian segments at ``speed_m_s``, joint targets from
PyBullet's damped-least-squares inverse kinematics, position control with the Panda's joint
force limits. Contacts between the arm and placed stones are recorded with their penetration
depth: the arm never passes through a stone when its deepest penetration stays at the contact
solver's scale (about a millimetre).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.fileio import quiet_c_stdout
from drystack.geometry import Pose
from drystack.physics import World
from drystack.stones import Stone

ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11
HOME_JOINTS_RAD = (0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.785)
FINGER_MAX_M = 0.04


@dataclass(frozen=True)
class ArmConfig:
    """Where the arm stands and how it moves. Lengths in m, relative to the centre of the
    structure's planned footprint: the base ``base_offset_m`` from it, the pick-up point
    ``pickup_offset_m`` from it."""

    base_offset_m: tuple[float, float] = (0.0, -0.5)
    pickup_offset_m: tuple[float, float] = (0.3, -0.3)
    approach_height_m: float = 0.08
    speed_m_s: float = 0.3
    control_steps: int = 4
    settle_joint_rad: float = 0.01
    finger_clearance_m: float = 0.008
    finger_force_n: float = 40.0
    grasp_above_com_m: float = 0.0
    contact_stop_n: float = 2.0
    frame_every_steps: int = 0

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class ArmLog:
    """What the arm did to the structure during one placement."""

    touched: set[str] = field(default_factory=set)
    max_penetration_m: float = 0.0
    stopped_early: bool = False
    ik_error_m: float = 0.0


class Arm:
    """A Panda in ``world`` (see the module's docstring)."""

    def __init__(
        self,
        world: World,
        centre_xy,
        config: ArmConfig = ArmConfig(),
        on_frame: Callable[[], None] | None = None,
    ):
        import pybullet_data

        self.world = world
        self.config = config
        self.pb, self.client = world.pb, world.client
        self.centre = np.asarray(centre_xy, dtype=float)
        base = self.centre + np.asarray(config.base_offset_m)
        yaw = float(np.arctan2(-config.base_offset_m[1], -config.base_offset_m[0]))
        with quiet_c_stdout():
            self.robot = self.pb.loadURDF(
                f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf",
                [float(base[0]), float(base[1]), 0.0],
                Rotation.from_euler("z", yaw).as_quat().tolist(),
                useFixedBase=True,
                physicsClientId=self.client,
            )
        info = [
            self.pb.getJointInfo(self.robot, j, physicsClientId=self.client) for j in ARM_JOINTS
        ]
        self.lower = [i[8] for i in info]
        self.upper = [i[9] for i in info]
        self.forces = [i[10] for i in info]
        for j, q in zip(ARM_JOINTS, HOME_JOINTS_RAD):
            self.pb.resetJointState(self.robot, j, q, physicsClientId=self.client)
        for j in FINGER_JOINTS:
            self.pb.resetJointState(self.robot, j, FINGER_MAX_M, physicsClientId=self.client)
        self._targets = list(HOME_JOINTS_RAD)
        self._finger = FINGER_MAX_M
        self._grasp: int | None = None
        self.carried: int | None = None
        self.on_frame = on_frame
        self._steps = 0
        self.log = ArmLog()
        self._command()

    @property
    def pickup_xy(self) -> np.ndarray:
        return self.centre + np.asarray(self.config.pickup_offset_m)

    # -- low level -------------------------------------------------------------------------

    def _command(self) -> None:
        pb, c = self.pb, self.client
        for j, q, f in zip(ARM_JOINTS, self._targets, self.forces):
            pb.setJointMotorControl2(
                self.robot, j, pb.POSITION_CONTROL, targetPosition=q, force=f, physicsClientId=c
            )
        for j in FINGER_JOINTS:
            pb.setJointMotorControl2(
                self.robot,
                j,
                pb.POSITION_CONTROL,
                targetPosition=self._finger,
                force=self.config.finger_force_n,
                physicsClientId=c,
            )

    def _step(self, n: int, watch: dict[int, str]) -> None:
        """Step the world ``n`` times, recording the arm's contacts with ``watch`` bodies."""
        for _ in range(n):
            self.world.step()
            self._steps += 1
            for cp in self.pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client):
                if cp[2] in watch:
                    self.log.touched.add(watch[cp[2]])
                    self.log.max_penetration_m = max(self.log.max_penetration_m, -float(cp[8]))
            if (
                self.on_frame is not None
                and self.config.frame_every_steps
                and self._steps % self.config.frame_every_steps == 0
            ):
                self.on_frame()

    def hand_pose(self) -> Pose:
        s = self.pb.getLinkState(
            self.robot, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.client
        )
        return Pose.from_arrays(s[4], s[5])

    def _ik(self, pose: Pose) -> list[float]:
        ranges = [u - lo for lo, u in zip(self.lower, self.upper)]
        q = self.pb.calculateInverseKinematics(
            self.robot,
            GRASP_LINK,
            list(pose.position),
            list(pose.quat_xyzw),
            lowerLimits=self.lower,
            upperLimits=self.upper,
            jointRanges=ranges,
            restPoses=list(HOME_JOINTS_RAD),
            maxNumIterations=100,
            residualThreshold=1e-5,
            physicsClientId=self.client,
        )
        return list(q[:7])

    def move(self, target: Pose, watch: dict[int, str], stop_on_contact: bool = False) -> bool:
        """Move the hand along a straight line to ``target``; with ``stop_on_contact``, stop
        where the carried stone first presses on anything (True when it stopped early)."""
        start = self.hand_pose()
        dist = float(np.linalg.norm(target.p - start.p))
        dt = self.world.config.timestep_s * self.config.control_steps
        n = max(1, int(np.ceil(dist / (self.config.speed_m_s * dt))))
        rots = Rotation.concatenate([start.rotation, target.rotation])
        from scipy.spatial.transform import Slerp

        slerp = Slerp([0.0, 1.0], rots)
        for k in range(1, n + 1):
            u = k / n
            waypoint = Pose.from_rotation(start.p + u * (target.p - start.p), slerp([u])[0])
            self._targets = self._ik(waypoint)
            self._command()
            self._step(self.config.control_steps, watch)
            if stop_on_contact and self._pressing():
                self._targets = self._joint_positions()
                self._command()
                return True
        for _ in range(60):  # let the joints catch up with the last target
            if (
                np.max(np.abs(np.subtract(self._joint_positions(), self._targets)))
                < self.config.settle_joint_rad
            ):
                break
            self._step(self.config.control_steps, watch)
        self.log.ik_error_m = max(
            self.log.ik_error_m, float(np.linalg.norm(self.hand_pose().p - target.p))
        )
        return False

    def _joint_positions(self) -> list[float]:
        return [
            s[0]
            for s in self.pb.getJointStates(
                self.robot, list(ARM_JOINTS), physicsClientId=self.client
            )
        ]

    def _pressing(self) -> bool:
        if self.carried is None:
            return False
        force = sum(
            float(cp[9])
            for cp in self.pb.getContactPoints(bodyA=self.carried, physicsClientId=self.client)
            if cp[2] != self.robot
        )
        return force > self.config.contact_stop_n

    def fingers(self, width_m: float, watch: dict[int, str], steps: int = 60) -> None:
        """Set the opening between the fingers (at most 8 cm) and give them ``steps`` to move."""
        self._finger = float(np.clip(width_m / 2, 0.0, FINGER_MAX_M))
        self._command()
        self._step(steps, watch)

    def attach(self, body: int) -> None:
        hand = self.hand_pose()
        rel = hand.inverse().multiply(self.world.pose(body))
        self._grasp = self.pb.createConstraint(
            self.robot,
            GRASP_LINK,
            body,
            -1,
            self.pb.JOINT_FIXED,
            [0, 0, 0],
            list(rel.position),
            [0, 0, 0],
            list(rel.quat_xyzw),
            [0, 0, 0, 1],
            physicsClientId=self.client,
        )
        self.pb.changeConstraint(self._grasp, maxForce=500.0, physicsClientId=self.client)
        self.carried = body

    def detach(self) -> None:
        if self._grasp is not None:
            self.pb.removeConstraint(self._grasp, physicsClientId=self.client)
        self._grasp, self.carried = None, None

    # -- one placement ------------------------------------------------------------------

    def place(
        self,
        stone: Stone,
        body: int,
        aim: Pose,
        release_height_m: float,
        watch: dict[int, str],
        program: PickAndPlace | None = None,
    ) -> ArmLog:
        """Pick ``stone`` (``body``, the real stone, CoM frame) from the pick-up area and put
        its frame at ``aim`` + ``release_height_m`` up; the arm then retreats.

        The stone waits in the pick-up area in the orientation of ``aim``; the hand's yaw puts
        the fingers across its narrowest horizontal extent, and the hand's pose relative to the
        stone stays the one it grasped with, so the carried stone arrives at ``aim``.

        With ``program`` (a recorded :class:`PickAndPlace`, e.g. from a sequence file) the
        stone waits at its ``pick`` pose and the hand goes through its poses as they are,
        without correcting for where the grasp really held the stone.
        """
        cfg = self.config
        self.log = ArmLog()
        world = self.world
        replay = program is not None
        if program is None:
            program = pick_and_place(stone, aim, self.pickup_xy, cfg, release_height_m)
        world.add_stone(stone, program.pick, static=True)
        self.fingers(program.open_width_m, watch, steps=30)
        self.move(program.pick_approach, watch)
        self.move(program.grasp, watch)
        self.fingers(program.close_width_m, watch, steps=60)
        world.set_static(body, False)
        self.attach(body)
        up = np.array([0.0, 0.0, program.lift_m])
        if replay:
            self.move(program.pick_approach, watch)
            self.move(program.place_approach, watch)
            self.log.stopped_early = self.move(program.place, watch, stop_on_contact=True)
        else:
            hand_in_stone = world.pose(body).inverse().multiply(self.hand_pose())
            self.move(Pose.from_arrays(self.hand_pose().p + up, self.hand_pose().quat_xyzw), watch)
            hand_release = program.stone_place.multiply(hand_in_stone)
            self.move(Pose.from_arrays(hand_release.p + up, hand_release.quat_xyzw), watch)
            self.log.stopped_early = self.move(hand_release, watch, stop_on_contact=True)
        self.detach()
        self.fingers(program.open_width_m, watch, steps=30)
        if replay:
            self.move(program.retreat, watch)
        else:
            self.move(Pose.from_arrays(self.hand_pose().p + up, self.hand_pose().quat_xyzw), watch)
        return self.log

    def home(self, watch: dict[int, str]) -> None:
        """Back to the home posture, out of the structure's way."""
        self._targets = list(HOME_JOINTS_RAD)
        self._command()
        self._step(120, watch)


@dataclass(frozen=True)
class PickAndPlace:
    """One placement as the arm's program: the stone's pose in the pick-up area and the hand's
    poses (the grasp link's frame, fingers pointing down), m and ``quat_xyzw``, in the order
    the hand goes through them: ``pick_approach`` above the grasp, ``grasp`` (the fingers
    closing from ``open_width_m`` to ``close_width_m``), back up to ``pick_approach``,
    ``place_approach`` above the release, ``place`` (the stone's frame at ``stone_place``, the
    planned pose raised by the release height), ``retreat`` above it; each approach and the
    retreat lie ``lift_m`` above the pose they lead to or leave."""

    pick: Pose
    grasp: Pose
    open_width_m: float
    close_width_m: float
    pick_approach: Pose
    stone_place: Pose
    place_approach: Pose
    place: Pose
    retreat: Pose
    lift_m: float


def pick_and_place(
    stone: Stone,
    aim: Pose,
    pickup_xy,
    config: ArmConfig = ArmConfig(),
    release_height_m: float = 0.0,
) -> PickAndPlace:
    """The top-down grasp and the hand's path that put ``stone``'s frame at ``aim`` (raised by
    ``release_height_m``), the stone waiting at ``pickup_xy`` (2,) m in the orientation of
    ``aim`` with its lowest point 1 mm above the ground (see the module's docstring). The hand
    keeps its pose relative to the stone from the grasp to the release."""
    rot = aim.rotation
    pts = rot.apply(stone.vertices)
    across, width = _narrow_direction(pts[:, :2])
    # the stone sits in its fixture with its lowest point 1 mm above the ground
    pick = Pose.from_rotation([*np.asarray(pickup_xy), float(-pts[:, 2].min()) + 0.001], rot)
    yaw = float(np.arctan2(across[1], across[0])) + np.pi / 2
    down = Rotation.from_euler("z", yaw) * Rotation.from_euler("x", np.pi)
    grasp = Pose.from_rotation(pick.p + [0, 0, config.grasp_above_com_m], down)
    up = np.array([0.0, 0.0, config.approach_height_m + float(pts[:, 2].max())])
    release = Pose.from_arrays(aim.p + [0.0, 0.0, release_height_m], aim.quat_xyzw)
    hand = release.multiply(pick.inverse().multiply(grasp))
    return PickAndPlace(
        pick=pick,
        grasp=grasp,
        open_width_m=min(0.08, width + 2 * config.finger_clearance_m),
        close_width_m=max(0.0, width - 0.004),
        pick_approach=Pose.from_arrays(grasp.p + up, grasp.quat_xyzw),
        stone_place=release,
        place_approach=Pose.from_arrays(hand.p + up, hand.quat_xyzw),
        place=hand,
        retreat=Pose.from_arrays(hand.p + up, hand.quat_xyzw),
        lift_m=float(up[2]),
    )


def _narrow_direction(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """The horizontal direction (2,) across which the points are narrowest, and their width
    along it, m (from 36 directions over a half turn)."""
    angles = np.linspace(0.0, np.pi, 36, endpoint=False)
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    proj = xy @ dirs.T
    widths = proj.max(axis=0) - proj.min(axis=0)
    k = int(np.argmin(widths))
    return dirs[k], float(widths[k])


def render_frame(world: World, eye, target, size_px=(320, 240)) -> np.ndarray:
    """An RGB image (h, w, 3) of the world from ``eye`` toward ``target`` (TinyRenderer; stones
    render as their collision hulls)."""
    pb = world.pb
    view = pb.computeViewMatrix(list(eye), list(target), [0, 0, 1], physicsClientId=world.client)
    proj = pb.computeProjectionMatrixFOV(
        50, size_px[0] / size_px[1], 0.05, 5.0, physicsClientId=world.client
    )
    _, _, rgba, _, _ = pb.getCameraImage(
        size_px[0],
        size_px[1],
        view,
        proj,
        renderer=pb.ER_TINY_RENDERER,
        physicsClientId=world.client,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(size_px[1], size_px[0], 4)[:, :, :3]
