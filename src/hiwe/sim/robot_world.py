"""The robot-world interface: what perception, planning, HGM, the tasks and the motion stack use of a world.

Two worlds implement it: HiWE's own MuJoCo tabletop (:class:`hiwe.sim.world.World`) and robosuite's simulation
(:class:`hiwe.suites.robosuite_world.RobosuiteWorld`). Both drive a Franka Panda whose arm motors are joint
position servos with the gains :data:`ARM_KP` / :data:`ARM_KV` and whose fingers travel :data:`FINGER_OPEN`; the
motion stack finds the robot in either model through :attr:`RobotWorld.robot` (a
:class:`hiwe.sim.robot.RobotSpec`). Every pose and position the interface takes or returns is in HiWE's world
frame (robot base frame, metres, :mod:`hiwe.types`), which sits at ``robot.origin`` in the model's world frame.
"""

from __future__ import annotations

import atexit
import weakref
from abc import ABC, abstractmethod

import mujoco
import numpy as np

from hiwe.sim.robot import RobotSpec
from hiwe.types import CameraFrame, Observation

#: Arm servo gains (N m / rad) and damping (N m s / rad), per joint, base to wrist: ``tau = kp (q_ref - q) - kv qdot``.
ARM_KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)
ARM_KV = np.array([450, 450, 350, 350, 200, 200, 200], dtype=float)
#: Finger joint travel, metres per finger (open: +-FINGER_OPEN, 0.08 m between the pads; closed: 0).
FINGER_OPEN = 0.04


class ExitCloser:
    """Closes live objects (``close()``: their GL contexts) at interpreter exit, before EGL is torn down.

    The exit hook is registered when the first object is added, i.e. after MuJoCo's GL backend registered its
    own, so that (exit hooks run last-in first-out) it runs first and no ``__del__`` meets a dead context.
    """

    def __init__(self) -> None:
        self._live: weakref.WeakSet = weakref.WeakSet()
        self._hooked = False

    def add(self, obj: object) -> None:
        """Close ``obj`` at exit unless it is garbage-collected (or discarded) first."""
        self._live.add(obj)
        if not self._hooked:
            atexit.register(self.close_all)
            self._hooked = True

    def discard(self, obj: object) -> None:
        """Forget ``obj`` (it was closed)."""
        self._live.discard(obj)

    def close_all(self) -> None:
        """Close every live object."""
        for obj in list(self._live):
            obj.close()


class RobotWorld(ABC):
    """A simulated Panda world behind one API (see the module docstring). Subclasses set the attributes below
    in their constructor (through :meth:`_index_robot` and :meth:`_segment`) and implement the abstract methods.

    Attributes:
        model, data: the MuJoCo model and state.
        config: the world's options (``image_size``, ``segmentation``, ``grasp_mode``, ...).
        robot: the robot's names and HiWE's frame's origin in the model, read by the motion stack.
        arm_qpos, arm_dof: (7,) qpos and dof addresses of the arm joints; ``finger_qpos`` (2,) of the fingers.
        arm_act, finger_act: actuator ids of the arm servos (7,) and the finger servos (2,).
        joint_limits: (7, 2) arm joint ranges, radians.
        tcp_site: id of ``robot.tcp_site``.
        camera_ids: HiWE camera name -> MuJoCo camera id.
        entity_ids: entity name -> instance id used in segmentation images (``table`` = 0, ``robot`` = 1).
        geom_entity: (ngeom,) instance id of each geom (-1: background); ``robot_geoms`` the robot's geom ids.
        graspable: entities that can be welded to the hand (attach mode); ``attached`` the one welded, if any.
        step_hooks: callables ``hook(world)`` run after every physics step (tasks' mechanisms).
        gripper_open: the last gripper command.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    robot: RobotSpec
    arm_act: np.ndarray
    finger_act: np.ndarray
    camera_ids: dict[str, int]

    def _index_robot(self) -> None:
        """Look up the addresses of :attr:`robot`'s joints and TCP site in :attr:`model`."""
        m, r = self.model, self.robot
        self._origin = r.origin_array
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in r.arm_joints])
        self.arm_dof = np.array([m.joint(j).dofadr[0] for j in r.arm_joints])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in r.finger_joints])
        self.joint_limits = np.array([m.jnt_range[m.joint(j).id] for j in r.arm_joints])
        self.tcp_site = m.site(r.tcp_site).id
        self.graspable: list[str] = []
        self.attached: str | None = None
        self.step_hooks: list = []
        self.gripper_open = True

    def _segment(self, body_entity: np.ndarray, entity_bodies: dict[str, list[str]]) -> None:
        """Instance ids per geom: ``body_entity`` (nbody,) holds the table's (0) and the robot's (1) bodies, -1
        elsewhere; each entity of ``entity_bodies`` (name -> body names) gets the next id; bodies without one
        inherit their parent's (parents come first in MuJoCo's body order)."""
        m = self.model
        self.entity_ids: dict[str, int] = {"table": 0, "robot": 1}
        for ent, bodies in entity_bodies.items():
            eid = self.entity_ids.setdefault(ent, len(self.entity_ids))
            for bn in bodies:
                body_entity[m.body(bn).id] = eid
        for b in range(1, m.nbody):
            if body_entity[b] < 0 and body_entity[m.body_parentid[b]] >= 0:
                body_entity[b] = body_entity[m.body_parentid[b]]
        self.geom_entity = body_entity[m.geom_bodyid].astype(np.int32)
        self.id_to_name = {v: k for k, v in self.entity_ids.items()}
        self.robot_geoms = np.flatnonzero(self.geom_entity == 1)

    # --- state ----------------------------------------------------------------------------------------------
    @abstractmethod
    def reset_robot(self) -> None:
        """Put the robot at its start (arm at rest, gripper open); subclasses end with :meth:`_rest_gripper`."""

    def _rest_gripper(self) -> None:
        """Fingers open at rest, nothing attached, no step hooks; gripper commanded open; positions recomputed."""
        self.data.qpos[self.finger_qpos] = [FINGER_OPEN, -FINGER_OPEN]
        self.attached = None
        self.step_hooks = []
        self.set_gripper(True)
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """(7,) current arm joint positions, radians (a copy)."""
        return self.data.qpos[self.arm_qpos].copy()

    def tcp_pose(self) -> np.ndarray:
        """(4, 4) current TCP pose (midway between the fingertip pads) in HiWE's world frame."""
        R = self.data.site_xmat[self.tcp_site].reshape(3, 3)
        T = np.eye(4)
        T[:3, :3] = R
        p = self.data.site_xpos[self.tcp_site]
        if self.robot.tcp_offset:  # the site is not the TCP itself
            p = p + self.robot.tcp_offset * R[:, 2]
        T[:3, 3] = p - self._origin
        return T

    def finger_width(self) -> float:
        """Current opening between the fingertip pads' joints, metres (0.08 = fully open)."""
        q = self.data.qpos[self.finger_qpos]
        return float(q[0] - q[1])

    def set_gripper(self, open_: bool) -> None:
        """Command the gripper open (0.08 m) or closed (force-limited squeeze), then :meth:`_gripper_commanded`."""
        self.gripper_open = bool(open_)
        target = FINGER_OPEN if open_ else 0.0
        self.data.ctrl[self.finger_act] = [target, -target]
        self._gripper_commanded(self.gripper_open)

    def _gripper_commanded(self, open_: bool) -> None:
        """Grasp mechanics run on a gripper command (HiWE's attach mode welds here); none by default."""
        return None

    def set_arm_target(self, q: np.ndarray) -> None:
        """Set the arm servo set-points, radians (7,)."""
        self.data.ctrl[self.arm_act] = q

    @abstractmethod
    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps, calling the step hooks after each."""

    def body_pos(self, name: str) -> np.ndarray:
        """(3,) position of body ``name`` in HiWE's world frame (a copy)."""
        return self.data.xpos[self.model.body(name).id] - self._origin

    def entity_bodies(self, entity: str) -> list[int]:
        """Body ids belonging to ``entity``."""
        eid = self.entity_ids[entity]
        return sorted({int(self.model.geom_bodyid[g]) for g in np.flatnonzero(self.geom_entity == eid)})

    # --- cameras --------------------------------------------------------------------------------------------
    @property
    @abstractmethod
    def cameras(self) -> tuple[str, ...]:
        """The cameras :meth:`observe` renders by default."""

    @abstractmethod
    def intrinsics(self, camera: str) -> np.ndarray:
        """(3, 3) OpenCV intrinsics of ``camera`` at the configured resolution, pixels."""

    @abstractmethod
    def extrinsics(self, camera: str) -> np.ndarray:
        """(4, 4) camera-to-world transform of ``camera`` (OpenCV camera axes) in HiWE's world frame, metres."""

    @abstractmethod
    def render(self, camera: str, segmentation: bool | None = None) -> CameraFrame:
        """One RGB-D(-seg) frame from ``camera`` (top row first, depth in metres, NaN where invalid)."""

    @abstractmethod
    def render_rgb(self, camera: str = "front") -> np.ndarray:
        """(H, W, 3) uint8 RGB only (videos; no depth or segmentation pass)."""

    @abstractmethod
    def close(self) -> None:
        """Release rendering resources."""

    def _segmentation(self, geom: np.ndarray, is_geom: np.ndarray) -> np.ndarray:
        """(H, W) int32 instance ids from a segmentation render's object ids ``geom`` and its ``is_geom`` mask
        (the object is a geom); -1 where no geom was hit."""
        return np.where(is_geom & (geom >= 0), self.geom_entity[np.clip(geom, 0, None)], -1).astype(np.int32)

    def _frame(self, camera: str, rgb: np.ndarray, depth: np.ndarray, invalid: np.ndarray,
               seg: np.ndarray | None) -> CameraFrame:
        """Package one render: ``depth`` (H, W) float32 metres is set to NaN where ``invalid`` (H, W) bool or, with
        segmentation, where no entity was hit."""
        if seg is not None:
            invalid = invalid | (seg < 0)
        depth[invalid] = np.nan
        return CameraFrame(
            name=camera, rgb=rgb, depth=np.ascontiguousarray(depth), K=self.intrinsics(camera),
            T_world_camera=self.extrinsics(camera), segmentation=None if seg is None else np.ascontiguousarray(seg),
            id_to_name=dict(self.id_to_name),
        )

    def observe(self, instruction: str, cameras: tuple[str, ...] | None = None) -> Observation:
        """Render ``cameras`` (default: :attr:`cameras`) and package the robot state."""
        frames = {c: self.render(c) for c in (cameras or self.cameras)}
        return Observation(
            cameras=frames, instruction=instruction, gripper_open=self.gripper_open,
            tcp_position=self.tcp_pose()[:3, 3].copy(), joint_positions=self.q, finger_width=self.finger_width(),
        )
