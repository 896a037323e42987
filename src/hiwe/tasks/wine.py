"""Open_wine (RLBench ``open_wine_bottle``, Manipulate-Anything's graspable cap): unscrew and lift the cap."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.articulated import in_front_view, joint_q, robot_clearance, set_joint_q
from hiwe.tasks.base import Task
from hiwe.types import Plan

#: Bottle: body radius and top, shoulder radius and top, neck radius and top, metres (RLBench: ~7.5 cm x 30 cm).
BODY_R, BODY_TOP = 0.0375, 0.20
SHOULDER_R, SHOULDER_TOP = 0.026, 0.225
NECK_R, NECK_TOP = 0.010, 0.298
#: Cap: radius, half height, mass (RLBench: 2.8 x 2.8 x 0.8 cm, 6.3 g), centre height (RLBench: z 0.302; ours sits
#: 0.5 mm above the neck's top so that only the thread, not the glass, holds it).
CAP_R, CAP_HALF, CAP_MASS = 0.014, 0.004, 0.0063
CAP_Z = NECK_TOP + CAP_HALF + 0.0005
#: The cap comes free after turning this far anticlockwise (seen from above), radians.
RELEASE_ANGLE = np.deg2rad(150.0)
NECK_JOINT = "obj/wine bottle/neck"
THREAD_EQ = "obj/wine cap/thread"


class OpenWine(Task):
    """Unscrew the wine bottle's cap and lift it off.

    **Task Description**
        A static wine bottle (7.5 cm across, 30 cm tall; its 2 cm neck and shoulder are our shapes) whose cap
        (2.8 cm across, 0.8 cm tall, 6.3 g, graspable as in Manipulate-Anything) sits on a revolute neck: a hinge
        about the bottle's axis (0..180 degrees: the cap cannot be tightened further; a little joint friction,
        0.005 N m, our choice, keeps it from spinning when brushed). Until the neck has turned 150 degrees
        anticlockwise (seen from above, as a cap unscrews), the cap is welded to it (a near-rigid equality
        constraint standing for the thread); a step hook then releases the weld and the cap is a free body that
        can be lifted away. The cap's contacts are stiff (MuJoCo's soft contacts scale with the bodies' masses, and
        a gripper would otherwise sink millimetres into a 6 g cap held by the thread).

    **Randomizations**
        The task root (RLBench: sampled on the workspace plane) in x 0.33..0.43 m, y -0.12..0.12 m of the robot
        base frame, yaw U(-180, 180) deg; the bottle at (-0.068, 0.033) in the root frame, as in RLBench. A draw
        that would put the bottle within 3 cm of the robot or let the cap leave the front image is redrawn (our
        ranges and rule). The instruction variant is drawn by the seed.

    **Success Conditions**
        The cap has been released (turned past 150 degrees) and its centre is at least 1.6 cm above its start.
    """

    name: ClassVar[str] = "open_wine"
    instructions: ClassVar[tuple[str, ...]] = (
        "open wine bottle",
        "screw open the wine bottle",
        "unscrew the bottle cap then remove it from the wine bottle",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("wine cap", "wine bottle")
    LIFT: ClassVar[float] = 0.016
    BOTTLE_LOCAL: ClassVar[tuple[float, float]] = (-0.068, 0.033)

    def __init__(self) -> None:
        self.released = False
        self.max_turn = 0.0
        self._z0 = 0.0

    def build(self, builder: WorldBuilder) -> None:
        glass = [0.12, 0.32, 0.16, 1.0]
        bottle = builder.add_body("wine bottle", pos=[0.4, 0.0, 0.0], mocap=True)
        for name, r, z0, z1 in (("body", BODY_R, 0.0, BODY_TOP), ("shoulder", SHOULDER_R, BODY_TOP, SHOULDER_TOP),
                                ("neck", NECK_R, SHOULDER_TOP, NECK_TOP)):
            bottle.add_geom(name=f"obj/wine bottle/{name}", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                            size=[r, (z1 - z0) / 2, 0], pos=[0, 0, (z0 + z1) / 2], rgba=glass)
        # The revolute neck: a massless-looking ring on a hinge about the bottle's axis (no geoms).
        ring = bottle.add_body(name="obj/wine bottle/ring", pos=[0, 0, NECK_TOP], explicitinertial=True,
                               mass=0.002, inertia=[1e-7, 1e-7, 1e-7])
        ring.add_joint(name=NECK_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], range=[0.0, 180.0],
                       limited=mujoco.mjtLimited.mjLIMITED_TRUE, damping=0.001, frictionloss=0.005)
        cap = builder.add_body("wine cap", pos=[0.4, 0.0, CAP_Z])
        cap.add_freejoint(name="obj/wine cap/free")
        cap.add_geom(name="obj/wine cap/geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[CAP_R, CAP_HALF, 0],
                     rgba=[0.72, 0.58, 0.2, 1.0], mass=CAP_MASS, friction=[1.0, 0.005, 0.0001], condim=4,
                     # stiff contacts (they dominate the mix with the fingers'): MuJoCo's soft contacts scale with
                     # the bodies' masses, and the fingers' 14 N would sink 4 mm into a 6 g cap held by the thread
                     solref=[0.004, 1.0], solimp=[0.99, 0.999, 0.001, 0.5, 2.0], solmix=1000.0)
        builder.set_graspable("wine cap")
        # The thread: cap welded to the ring (relative pose: straight above its origin) until released.
        data = np.zeros(11)
        data[3:6] = [0.0, 0.0, CAP_Z - NECK_TOP]
        data[6] = 1.0
        data[10] = 1.0
        builder.spec.add_equality(name=THREAD_EQ, type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                  name1=ring.name, name2=cap.name, data=data, active=True,
                                  # near-rigid: a soft weld on a 6 g cap would let the fingers pull it off the thread
                                  solref=[0.004, 1.0], solimp=[0.99, 0.999, 0.001, 0.5, 2.0])

    # --- mechanism --------------------------------------------------------------------------------------
    @staticmethod
    def turn(world: World) -> float:
        """How far the neck has turned anticlockwise (seen from above), radians."""
        return joint_q(world, NECK_JOINT)

    def _thread(self, world: World) -> None:
        """Step hook: free the cap once the neck has turned past 150 degrees."""
        q = self.turn(world)
        if q > self.max_turn:
            self.max_turn = q
        if not self.released and q > RELEASE_ANGLE:
            world.data.eq_active[world.model.equality(THREAD_EQ).id] = 0
            self.released = True

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        m = world.model
        for _ in range(1000):
            root = np.array([rng.uniform(0.33, 0.43), rng.uniform(-0.12, 0.12), 0.0])
            yaw = rng.uniform(-np.pi, np.pi)
            c, s = np.cos(yaw), np.sin(yaw)
            lx, ly = self.BOTTLE_LOCAL
            p = root + np.array([c * lx - s * ly, s * lx + c * ly, 0.0])
            self.place(world, "wine bottle", p, yaw)
            self.place(world, "wine cap", p + np.array([0.0, 0.0, CAP_Z]), yaw)
            set_joint_q(world, NECK_JOINT, 0.0)
            cap_box = [p + np.array([dx, dy, z]) for dx in (-CAP_R, CAP_R) for dy in (-CAP_R, CAP_R)
                       for z in (CAP_Z - CAP_HALF, CAP_Z + CAP_HALF)]
            if robot_clearance(world, ("wine bottle", "wine cap")) >= 0.03 and in_front_view(world, np.array(cap_box)):
                break
        world.data.eq_active[m.equality(THREAD_EQ).id] = 1
        self.released = False
        self.max_turn = 0.0
        world.step_hooks.append(self._thread)
        self.settle(world)
        self._z0 = float(self.pose_of(world, "wine cap")[0][2])

    def evaluate(self, world: World) -> Evaluation:
        unscrewed = ("unscrewed", self.released, f"cap turned {np.rad2deg(self.max_turn):.0f} deg, not past "
                     f"{np.rad2deg(RELEASE_ANGLE):.0f} deg: still on the thread")
        lifted_check, lifted = self.lift_check(world, "wine cap", self._z0, self.LIFT, "cap", verb="raised", digits=1)
        return Evaluation.judge([unscrewed, lifted_check], released=self.released,
                                turn_deg=float(np.rad2deg(self.max_turn)), lifted_m=lifted)

    @staticmethod
    def _start_yaw(world: World, p: np.ndarray) -> float:
        """PRIVILEGED (robot model): the grasp yaw, degrees, whose IK solution from the arm's current pose (as the
        motion stack will find it) leaves the last joint room for a 180-degree turn: joint 7 nearest 1.3 rad."""
        from hiwe.errors import IKError
        from hiwe.geometry.rotations import gripper_rotation, pose
        from hiwe.motion.ik import solve_ik

        lo, hi = world.joint_limits[6]
        best, best_cost = 90.0, np.inf
        for y in range(0, 180, 15):
            try:
                q = solve_ik(world.model, pose(gripper_rotation(np.array([0.0, 0.0, -1.0]), y), p), world.q,
                             allow_flip=True)
            except IKError:
                continue
            cost = abs(q[6] - (lo + np.pi + hi) / 2)
            if cost < best_cost:
                best, best_cost = float(y), cost
        return best

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp of the true cap, turn it 180 degrees anticlockwise in four 45-degree steps
        (the gripper's yaw decreases: yaw turns the fingers clockwise seen from above), lift 7.5 cm."""
        p, _ = self.pose_of(world, "wine cap")
        y0 = self._start_yaw(world, p)
        lines = [
            "open",
            move_line(p + np.array([0, 0, 0.08]), approach="down", yaw=y0, note="above the cap"),
            move_line(p, approach="down", yaw=y0, linear=True, grasp="wine cap"),
            "close",
        ]
        for k in range(1, 5):
            lines.append(move_line(p, approach="down", yaw=y0 - 45.0 * k, linear=True,
                                   note="unscrew" if k == 1 else ""))
        lines.append(move_line(p + np.array([0, 0, 0.075]), linear=True, note="lift the cap off"))
        return self.plan_from_lines(lines)
