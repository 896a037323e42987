"""Close_box and Open_box (RLBench ``close_box`` / ``open_box``): an open-topped box with a hinged lid."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.articulated import geom_corners, in_front_view, joint_q, robot_clearance, set_joint_q
from hiwe.tasks.base import Task
from hiwe.types import Plan

#: Box outer size (x along the hinge, y across, z), wall thickness, metres (RLBench).
BOX_SIZE = (0.35, 0.25, 0.15)
WALL = 0.01
#: Lid size (along the hinge, across, thickness), metres; mass, kg.
LID_SIZE = (0.35, 0.268, 0.01)
LID_MASS = 0.938
#: Hinge position in the box frame (origin: box centre on the table): the top edge of the -y wall.
HINGE_IN_BOX = (0.0, -0.123, 0.149)
#: Lid centre in the lid (hinge) frame when shut: 0.1315 m across, 6 mm above the hinge axis (RLBench: lid centre
#: at z 0.155, lid spanning the -y wall's outer face to 1.75 cm past the +y wall).
LID_IN_HINGE = (0.0, 0.1315, 0.006)
#: RLBench's hinge range, radians: q = -0.2531 is shut, 2.3649 is 150 degrees open (flopped outward).
Q_SHUT, Q_OPEN = -0.2531, 2.3649
BOX_RGBA = (0.25, 0.45, 0.75, 1.0)
LID_RGBA = (0.92, 0.82, 0.5, 1.0)


class _HingedBoxTask(Task):
    """Shared scene: the box (static), its lid on a hinge along the -y wall's top edge (friction only).

    Subclasses set the lid's start angle, the box placement ranges, and the success rule.
    """

    relevant_objects: ClassVar[tuple[str, ...]] = ("box lid", "box")
    #: box centre range, world (robot base) frame, metres: x, y
    X_RANGE: ClassVar[tuple[float, float]] = (0.28, 0.36)
    Y_RANGE: ClassVar[tuple[float, float]] = (0.06, 0.14)
    #: smallest gap between the robot (at home) and the box or its lid, shut or fully open, metres
    ROBOT_CLEARANCE: ClassVar[float] = 0.03
    YAW_RANGE: ClassVar[float] = np.pi / 8
    Q_START: ClassVar[float] = Q_SHUT

    def build(self, builder: WorldBuilder) -> None:
        box = builder.add_body("box", pos=[0.3, 0.1, 0.0], mocap=True)
        sx, sy, sz = (s / 2 for s in BOX_SIZE)
        h = WALL / 2
        parts = {
            "bottom": ((0, 0, h), (sx, sy, h)),
            "wall_xp": ((sx - h, 0, sz), (h, sy, sz)),
            "wall_xm": ((-sx + h, 0, sz), (h, sy, sz)),
            "wall_yp": ((0, sy - h, sz), (sx, h, sz)),
            "wall_ym": ((0, -sy + h, sz), (sx, h, sz)),
        }
        for name, (pos, half) in parts.items():
            box.add_geom(name=f"obj/box/{name}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(pos), size=list(half),
                         rgba=list(BOX_RGBA), friction=[1.0, 0.005, 0.0001])
        # The lid hangs on the box (its child body). Lid-box contacts are excluded (MuJoCo does not skip them by
        # itself: the box is a mocap body, welded to the world), so the hinge's range, RLBench's limits, is what
        # stops the lid shut and 150 degrees open.
        lid = builder.add_body("box lid", parent=box, pos=list(HINGE_IN_BOX))
        # (MjSpec angles are in degrees, its compiler's default)
        lid.add_joint(name="obj/box lid/hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0],
                      range=np.rad2deg([Q_SHUT, Q_OPEN]).tolist(), limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                      ref=float(np.rad2deg(Q_SHUT)), damping=0.05)
        builder.spec.add_exclude(bodyname1=box.name, bodyname2=lid.name)
        lid.add_geom(name="obj/box lid/geom", type=mujoco.mjtGeom.mjGEOM_BOX, pos=list(LID_IN_HINGE),
                     size=[s / 2 for s in LID_SIZE], rgba=list(LID_RGBA), mass=LID_MASS,
                     friction=[1.0, 0.005, 0.0001])

    # --- state ------------------------------------------------------------------------------------------
    @staticmethod
    def lid_q(world: World) -> float:
        """Hinge angle, radians (RLBench's: -0.2531 shut, 2.3649 fully open)."""
        return joint_q(world, "obj/box lid/hinge")

    def hinge_frame(self, world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """PRIVILEGED (hinge point, hinge axis e, shut lid direction u0), world frame; the lid at opening angle
        t = q - Q_SHUT points along cos(t) u0 + sin(t) z from the hinge, and its top face's normal is
        -sin(t) u0 + cos(t) z."""
        p, R = self.pose_of(world, "box")
        return p + R @ np.array(HINGE_IN_BOX), R[:, 0].copy(), R[:, 1].copy()

    def _acceptable(self, world: World) -> bool:
        """The box and its lid (shut and fully open) clear the robot; box and lid (at the start) in the front view."""
        walls = [f"obj/box/{n}" for n in ("wall_xp", "wall_xm", "wall_yp", "wall_ym")]
        for q in (Q_SHUT, Q_OPEN):
            set_joint_q(world, "obj/box lid/hinge", q)
            if robot_clearance(world, ("box", "box lid")) < self.ROBOT_CLEARANCE:
                return False
        set_joint_q(world, "obj/box lid/hinge", self.Q_START)
        mujoco.mj_forward(world.model, world.data)
        pts = np.concatenate([geom_corners(world, g) for g in walls + ["obj/box lid/geom"]])
        return in_front_view(world, pts)

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        for _ in range(1000):
            x = rng.uniform(*self.X_RANGE)
            y = rng.uniform(*self.Y_RANGE)
            yaw = rng.uniform(-self.YAW_RANGE, self.YAW_RANGE)
            self.place(world, "box", np.array([x, y, 0.0]), yaw)
            if self._acceptable(world):
                break
        set_joint_q(world, "obj/box lid/hinge", self.Q_START)
        self.settle(world)

    def _evaluate(self, world: World, name: str, ok: bool, want: str) -> Evaluation:
        """Predicate ``name`` (the lid's state, ``ok``); ``want`` says the threshold when it fails."""
        q = self.lid_q(world)
        deg = float(np.rad2deg(q - Q_SHUT))
        return Evaluation.judge([(name, ok, f"lid opened {deg:.1f} deg from shut; {want}")], lid_q=q, lid_open_deg=deg)


def _lid_dirs(u0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """(lid direction u, top-face normal n) at opening angle ``t`` (radians) from the shut direction u0."""
    z = np.array([0.0, 0.0, 1.0])
    return np.cos(t) * u0 + np.sin(t) * z, -np.sin(t) * u0 + np.cos(t) * z


class CloseBox(_HingedBoxTask):
    """Close the box's lid.

    **Task Description**
        An open-topped box (0.35 x 0.25 x 0.15 m, 1 cm walls, static) whose lid (0.35 x 0.268 x 0.01 m,
        0.938 kg, not graspable: friction only) hangs on a hinge along the top edge of its -y wall. The lid starts
        150 degrees open, flopped outward against the hinge's upper limit; the robot must swing it back over the
        box. RLBench's hinge range [-0.2531, 2.3649] rad is kept (q = -0.2531 is shut).

    **Randomizations**
        Box yaw U(-22.5, 22.5) deg (RLBench's +-pi/8). Box centre uniform in x 0.28..0.36 m, y 0.06..0.14 m of the
        robot base frame (our choice; RLBench's is 0.245 m in front of the base, where the open lid would touch
        the robot's shoulder). A draw is redrawn when the box or its lid (shut or fully open) comes within 3 cm of
        the robot at home, or when a corner of the box's walls or of the lid leaves the front camera's image
        (which ends at x ~ 0.54 m on the table). The instruction variant is drawn by the seed.

    **Success Conditions**
        The hinge is within ~1 degree of shut: q < -0.235 rad (RLBench's JointCondition).
    """

    name: ClassVar[str] = "close_box"
    instructions: ClassVar[tuple[str, ...]] = ("close box", "close the lid on the box", "shut the box",
                                               "shut the box lid")
    Q_START: ClassVar[float] = Q_OPEN
    Q_SUCCESS: ClassVar[float] = -0.235
    #: distance of the fist from the hinge along the lid, metres (RLBench's demo arc radius)
    PUSH_RADIUS: ClassVar[float] = 0.25

    def evaluate(self, world: World) -> Evaluation:
        return self._evaluate(world, "shut", self.lid_q(world) < self.Q_SUCCESS, "needs < 1.0 deg (shut)")

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: a closed fist under the lid, fingers along it pointing at the hinge, sweeps it up and over
        along an arc about the true hinge (RLBench's demo arc, radius 0.25 m) until gravity takes it shut."""
        hinge, e, u0 = self.hinge_frame(world)
        t0 = self.lid_q(world) - Q_SHUT
        r = self.PUSH_RADIUS
        # fist centre off the lid's mid-plane: lid mid-plane offset + half lid + half the fist's thickness (1.05 cm)
        off = LID_IN_HINGE[2] + LID_SIZE[2] / 2 + 0.0105

        def at(t: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
            u, n = _lid_dirs(u0, t)
            return hinge + r * u + (off + gap) * n, -u

        lines = ["close"]
        p, a = at(t0, 0.05)
        lines.append(move_line(p, approach=a, closing=e, note="fist under the lid, clear of it"))
        p, a = at(t0, 0.004)
        lines.append(move_line(p, approach=a, closing=e, linear=True, note="up to the lid's underside"))
        for t in np.deg2rad(np.arange(np.rad2deg(t0) - 10.0, 54.0, -10.0)):
            p, a = at(t, -0.002)
            lines.append(move_line(p, approach=a, closing=e, linear=True))
        lines.append(move_line(p + np.array([0.0, 0.0, 0.08]), linear=True, note="retreat up"))
        return self.plan_from_lines(lines)


class OpenBox(_HingedBoxTask):
    """Open the box's lid.

    **Task Description**
        The Close_box box with its lid shut (resting at the hinge's lower limit, level at z 0.155 m). The lid is
        not graspable (friction only): the robot pinches its 1 cm edge, which overhangs the +y wall by 1.75 cm,
        and swings it past vertical.

    **Randomizations**
        Box yaw U(-22.5, 22.5) deg (RLBench's +-pi/8). Box centre uniform in x 0.28..0.36 m, y 0.02..0.08 m of the
        robot base frame (our choice: the lid, swung open to the -y side, stays inside the image and the Panda's
        reach). Redrawn as Close_box's: the box or its lid (shut or fully open) within 3 cm of the robot at home, or
        a corner of the walls or of the lid outside the front image. The instruction variant is drawn by the seed.

    **Success Conditions**
        The lid is past vertical: q > 1.318 rad (RLBench's JointCondition, 90 degrees from shut).
    """

    name: ClassVar[str] = "open_box"
    instructions: ClassVar[tuple[str, ...]] = ("open box", "open the box lid", "open the box",
                                               "grasp the lid and open the box")
    Y_RANGE: ClassVar[tuple[float, float]] = (0.02, 0.08)
    Q_START: ClassVar[float] = Q_SHUT
    Q_SUCCESS: ClassVar[float] = 1.318
    #: TCP distance from the hinge when pinching the lid's free edge (which is 0.2655 m from it), metres
    PINCH_RADIUS: ClassVar[float] = 0.263

    def evaluate(self, world: World) -> Evaluation:
        return self._evaluate(world, "open", self.lid_q(world) > self.Q_SUCCESS, "needs > 90 deg (past vertical)")

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: a horizontal gripper pinches the lid's free edge (fingers closing across the 1 cm lid),
        then swings it along an arc about the true hinge, turning with it, to 108 degrees; opens and backs off."""
        hinge, e, u0 = self.hinge_frame(world)
        r = self.PINCH_RADIUS
        mid = LID_IN_HINGE[2]

        def at(t: float, rr: float = r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            u, n = _lid_dirs(u0, t)
            return hinge + rr * u + mid * n, -u, n

        lines = ["open"]
        p, a, n = at(0.0, r + 0.06)
        lines.append(move_line(p, approach=a, closing=n, note="level with the lid, beyond its free edge"))
        p, a, n = at(0.0)
        lines.append(move_line(p, approach=a, closing=n, linear=True, note="fingers around the edge"))
        lines.append("close")
        for deg in (5, *range(12, 120, 12)):
            p, a, n = at(np.deg2rad(deg))
            lines.append(move_line(p, approach=a, closing=n, linear=True))
        lines.append("open")
        lines.append(move_line(p - 0.06 * a, linear=True, note="back off along the lid"))
        return self.plan_from_lines(lines)

