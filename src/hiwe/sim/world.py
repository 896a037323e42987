"""The MuJoCo tabletop world: a table, robosuite's Franka Panda with its gripper, four RGB-D cameras.

Composed with :class:`mujoco.MjSpec`. The robot base is the world origin (see :mod:`hiwe.types`); the table top
is z = 0. The task root (where a task places its objects, as RLBench does) is :data:`TASK_ROOT`, 0.27 m in front of
the base. Camera poses are RLBench's (:mod:`hiwe.sim.cameras`). The world offers the robot-world API of
:class:`hiwe.sim.robot_world.RobotWorld`.

Actuation: the arm's torque motors are replaced by joint position servos with gravity compensation, so that a
joint-space path is tracked by streaming set-points; the gripper keeps robosuite's force-limited (20 N) position
servos. Tasks add their bodies through :meth:`WorldBuilder.add_body` before compilation.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from hiwe.errors import ObservationError
from hiwe.geometry.rotations import mat_to_quat
from hiwe.sim.assets import panda_gripper_xml, panda_robot_xml
from hiwe.sim.cameras import (
    CAMERA_NAMES,
    FAR,
    NEAR,
    OffscreenRenderer,
    add_rlbench_cameras,
    fovy_intrinsics,
    opencv_extrinsics,
)
from hiwe.sim.robot import PANDA, RobotSpec
from hiwe.sim.robot_world import ARM_KP, ARM_KV, RobotWorld
from hiwe.types import CLUTTER_PREFIX, CameraFrame

#: Task root in the world (robot base) frame, metres: RLBench's task origin, 0.27 m in front of the base.
TASK_ROOT = np.array([0.27, 0.0, 0.0])
#: RLBench's start configuration of the Panda, radians.
HOME_Q = np.array([0.0, 0.1745, 0.0, -0.8727, 0.0, 1.2217, 0.7854])
ARM_JOINTS = PANDA.arm_joints

#: friction: physical grasps; attach: RLBench's weld-on-close.
GraspMode = Literal["friction", "attach"]
GRASP_MODES: tuple[str, ...] = typing.get_args(GraspMode)
#: RLBench's attach box between the fingers, half sizes in the TCP frame (closing axis, width, approach), m.
ATTACH_HALF = (0.05, 0.01, 0.0225)
#: Attach mode waits for the fingers to stop closing: both finger speeds below ATTACH_STILL_SPEED (m/s) for
#: ATTACH_STILL_STEPS physics steps, at least ATTACH_MIN_S after the close command (the fingers need a moment to
#: start moving), at most ATTACH_TIMEOUT_S (s). Stricter than the executor's own wait, so that the weld happens
#: while the gripper action still runs.
ATTACH_STILL_SPEED, ATTACH_STILL_STEPS, ATTACH_MIN_S, ATTACH_TIMEOUT_S = 1e-3, 5, 0.04, 1.0
_HAND_BODY = PANDA.hand_body

#: Arm torque limits per joint, N m, as the real Panda's (the servo gains: :data:`hiwe.sim.robot_world.ARM_KP`).
_TORQUE = np.array([87, 87, 87, 87, 12, 12, 12], dtype=float)


@dataclass
class WorldConfig:
    """World options.

    Attributes:
        grasp_mode: ``friction`` (physical grasps only) or ``attach`` (RLBench's "magic" grasp: once the fingers
            have closed on it, i.e. stopped closing after a close command, a graspable object that a finger touches
            and that overlaps a 10 x 2 x 4.5 cm box between the fingers is welded to the hand, and released on
            open; friction still acts).
        image_size: square camera resolution, pixels.
        cameras: which cameras to render.
        timestep: physics step, seconds.
        segmentation: render instance segmentation (needed by the oracle pointer and obstacle extraction).
        clutter: extra, non-colliding "clutter" objects for the pointing-data generator's distractors: this many
            of each shape of :data:`CLUTTER_SHAPES`, entities ``clutter 0``, ``clutter 1``, ... parked out of
            sight at :data:`CLUTTER_PARK` (the appearance randomisation puts some on the table for one render,
            :mod:`hiwe.perception.lite.appearance`). 0 (the default): none; episodes never have them.
    """

    image_size: int = 256
    cameras: tuple[str, ...] = CAMERA_NAMES
    timestep: float = 0.002
    segmentation: bool = True
    grasp_mode: str = "friction"
    clutter: int = 0

    def __post_init__(self) -> None:
        from hiwe.errors import ConfigError

        if self.grasp_mode not in GRASP_MODES:
            raise ConfigError(f"grasp_mode must be one of {GRASP_MODES}, got {self.grasp_mode!r}")
        if not 0 <= int(self.clutter) <= 16:
            raise ConfigError(f"clutter must be 0 .. 16 objects per shape, got {self.clutter}")


#: Clutter objects' shapes (MuJoCo geom types), each built at :data:`CLUTTER_MAX_HALF` (half extents, m).
CLUTTER_SHAPES: tuple[str, ...] = ("sphere", "capsule", "ellipsoid")
CLUTTER_MAX_HALF = 0.05
#: Where parked clutter waits (world frame, m): far below the floor, in no camera's view.
CLUTTER_PARK = np.array([0.0, 0.0, -5.0])


@dataclass
class EntitySpec:
    name: str
    body_names: list[str] = field(default_factory=list)


def add_panda(spec: mujoco.MjSpec) -> None:
    """Attach robosuite's Panda arm and gripper to ``spec`` at the origin as HiWE composes them: joint position
    servos, gravity compensation, the ``tcp`` site between the fingertip pads, the wrist camera, collision meshes
    hidden from the cameras and the finger-pair contact excludes. The world and the robot's own model
    (:class:`hiwe.world.robot_model.RobotModel`) are both built by it."""
    robot = mujoco.MjSpec.from_file(str(panda_robot_xml()))
    gripper = mujoco.MjSpec.from_file(str(panda_gripper_xml()))
    for act in list(robot.actuators):
        robot.delete(act)
    gbody = gripper.body("right_gripper")
    # TCP: midway between the fingertip pads (pads' centre at z = 0.0524 + 0.056 - 0.015 in the hand frame);
    # the hand frame's x axis is the finger-closing axis and z the approach axis.
    gbody.add_site(name="tcp", pos=[0, 0, 0.0934], size=[0.004, 0.004, 0.004], group=3)
    # Wrist camera: looks along the approach axis (MuJoCo cameras look along their -z), offset from the hand.
    gbody.add_camera(name="wrist", pos=[0.0, -0.06, 0.03], quat=[0.0, 1.0, 0.0, 0.0], fovy=60.0)
    mount = robot.body("right_hand").add_site(name="gripper_mount")
    robot.attach(gripper, site=mount, prefix="gripper/")
    frame = spec.worldbody.add_frame(pos=[0, 0, 0])
    spec.attach(robot, frame=frame, prefix="panda/")
    for b in spec.bodies:
        if b.name.startswith("panda/"):
            b.gravcomp = 1.0
    for g in spec.geoms:
        # robosuite draws collision meshes (group 0) over the visual ones; hide them from the cameras.
        if g.name.startswith("panda/") and g.group == 0 and (g.contype or g.conaffinity):
            g.group = 3
    for i, jname in enumerate(ARM_JOINTS):
        spec.joint(jname).damping = 5.0
        spec.add_actuator(
            name=f"arm{i + 1}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[ARM_KP[i]] + [0] * 9, biasprm=[0, -ARM_KP[i], -ARM_KV[i]] + [0] * 7,
            forcelimited=True, forcerange=[-_TORQUE[i], _TORQUE[i]],
        )
    for a, b in [("leftfinger", "rightfinger"), ("finger_joint1_tip", "finger_joint2_tip"),
                 ("leftfinger", "finger_joint2_tip"), ("rightfinger", "finger_joint1_tip")]:
        spec.add_exclude(bodyname1=f"panda/gripper/{a}", bodyname2=f"panda/gripper/{b}")


class WorldBuilder:
    """Composes the spec. Tasks call :meth:`add_body` (bodies named ``obj/<entity>/...``) before :meth:`build`."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        self.spec = mujoco.MjSpec()
        self.entities: dict[str, EntitySpec] = {}
        self.graspable: list[str] = []
        s = self.spec
        s.option.timestep = self.config.timestep
        # Implicit-in-velocity integration: with Euler the stiff arm servos chatter and never come to rest.
        s.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        s.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        s.option.impratio = 10.0
        s.option.noslip_iterations = 3
        s.visual.map.znear = NEAR
        s.visual.map.zfar = FAR
        s.stat.extent = 1.0
        s.visual.quality.shadowsize = 0
        s.visual.headlight.ambient = [0.4, 0.4, 0.4]
        s.visual.headlight.diffuse = [0.5, 0.5, 0.5]
        wb = s.worldbody
        wb.add_light(name="key", pos=[0.6, 0.0, 2.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                     castshadow=False, diffuse=[0.6, 0.6, 0.6])
        wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, -0.752],
                    rgba=[0.35, 0.35, 0.38, 1])
        table = wb.add_body(name="table", pos=[0.35, 0.0, -0.025])
        table.add_geom(name="table_top", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.7, 0.65, 0.025],
                       rgba=[0.62, 0.5, 0.38, 1], friction=[1.0, 0.005, 0.0001])
        self._add_robot()
        add_rlbench_cameras(self.spec)

    def _add_robot(self) -> None:
        add_panda(self.spec)

    def add_body(self, entity: str, parent: mujoco.MjsBody | None = None, **kwargs) -> mujoco.MjsBody:
        """Add a body belonging to task entity ``entity`` (segmented and named as that entity).

        Args:
            entity: the object's name as the task, the oracle and the scene description call it.
            parent: parent body (default: the world body).
            **kwargs: forwarded to ``MjsBody.add_body`` (pos in the world frame for world children, metres).
        """
        ent = self.entities.setdefault(entity, EntitySpec(entity))
        name = f"obj/{entity}/{len(ent.body_names)}"
        body = (parent or self.spec.worldbody).add_body(name=name, **kwargs)
        ent.body_names.append(name)
        return body

    def set_graspable(self, entity: str) -> None:
        """Mark ``entity`` (whose first body must be free) as graspable: in ``attach`` mode it can be welded."""
        if entity not in self.graspable:
            self.graspable.append(entity)

    def _add_clutter(self) -> None:
        """``config.clutter`` static, non-colliding bodies of each shape, parked (see :class:`WorldConfig`)."""
        k = 0
        for shape in CLUTTER_SHAPES:
            for _ in range(int(self.config.clutter)):
                body = self.add_body(f"{CLUTTER_PREFIX} {k}", pos=list(CLUTTER_PARK + [0.2 * k, 0.0, 0.0]))
                body.add_geom(name=f"{CLUTTER_PREFIX}/{k}", type=getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}"),
                              size=[CLUTTER_MAX_HALF] * 3, contype=0, conaffinity=0, rgba=[0.5, 0.5, 0.5, 1])
                k += 1

    def build(self) -> World:
        """Compile the spec into a :class:`World`."""
        self._add_clutter()
        if self.config.grasp_mode == "attach":
            hand = self.spec.body(_HAND_BODY)
            hand.add_geom(name="attach_zone", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(ATTACH_HALF),
                          pos=[0, 0, 0.0934], contype=0, conaffinity=0, group=5, rgba=[1, 0, 1, 0.2])
            for ent in self.graspable:
                self.spec.add_equality(name=f"attach/{ent}", type=mujoco.mjtEq.mjEQ_WELD,
                                       objtype=mujoco.mjtObj.mjOBJ_BODY, name1=_HAND_BODY,
                                       name2=self.entities[ent].body_names[0], active=False)
        model = self.spec.compile()
        return World(model, self.config, {k: list(v.body_names) for k, v in self.entities.items()},
                     graspable=list(self.graspable))


class World(RobotWorld):
    """A compiled world: model, data, robot indices, cameras, entity segmentation (the
    :class:`~hiwe.sim.robot_world.RobotWorld` API; its attributes are documented there).

    Attributes:
        robot: the robot's names (:data:`hiwe.sim.robot.PANDA`; HiWE's frame is the model's), read by the motion
            stack.
        step_hooks: task mechanisms (a cap that frees after turning 150 degrees, a lamp that lights); tasks add
            them in ``initialize_episode``.
    """

    def __init__(self, model: mujoco.MjModel, config: WorldConfig, entity_bodies: dict[str, list[str]],
                 graspable: list[str] | None = None) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.config = config
        self.robot: RobotSpec = PANDA
        m = model
        self._index_robot()
        self.arm_act = np.array([m.actuator(f"arm{i}").id for i in range(1, 8)])
        self.finger_act = np.array([m.actuator(f"panda/gripper/gripper_finger_joint{i}").id for i in (1, 2)])
        self.camera_ids = {c: m.camera("panda/gripper/wrist" if c == "wrist" else c).id for c in CAMERA_NAMES}
        # Entities: table 0, robot 1, tasks' objects from 2; geom -> instance id lookup for segmentation.
        body_entity = np.full(m.nbody, -1, dtype=np.int32)
        for b in range(m.nbody):
            if m.body(b).name.startswith("panda/"):
                body_entity[b] = 1
        body_entity[m.body("table").id] = 0
        self._segment(body_entity, entity_bodies)
        self.graspable = list(graspable or [])
        self._attach_eq = {e: model.equality(f"attach/{e}").id for e in self.graspable} if config.grasp_mode == \
            "attach" else {}
        self._attach_geom = model.geom("attach_zone").id if self._attach_eq else -1
        self._attach_pending, self._attach_steps, self._attach_still = False, 0, 0
        self._index_fingers()
        self._renderer = OffscreenRenderer(model, config.image_size)
        self.reset_robot()

    # --- state --------------------------------------------------------------------------------------------
    def reset_robot(self, q: np.ndarray = HOME_Q) -> None:
        """Put the arm at ``q`` (radians) with the gripper open, at rest, and recompute positions."""
        self.data.qpos[self.arm_qpos] = q
        self.data.qvel[:] = 0.0
        self.data.ctrl[self.arm_act] = q
        self.data.eq_active[:] = 0
        self._rest_gripper()

    def _index_fingers(self) -> None:
        """The finger joints' dof addresses and the geoms of the finger bodies (and the pads under them)."""
        m = self.model
        finger_bodies = {int(m.jnt_bodyid[m.joint(j).id]) for j in self.robot.finger_joints}
        for b in range(m.nbody):  # children come after their parents in MuJoCo's body order
            if int(m.body_parentid[b]) in finger_bodies:
                finger_bodies.add(b)
        self._finger_dof = np.array([m.joint(j).dofadr[0] for j in self.robot.finger_joints])
        self._finger_geoms = np.flatnonzero(np.isin(m.geom_bodyid, sorted(finger_bodies)))

    def _gripper_commanded(self, open_: bool) -> None:
        """Attach mode: release on open; on close, weld once the fingers have closed (see :meth:`_attach_step`)."""
        if self._attach_eq:
            if open_:
                self._release()
            else:
                self._attach_pending, self._attach_steps, self._attach_still = True, 0, 0

    def _release(self) -> None:
        for eq in self._attach_eq.values():
            self.data.eq_active[eq] = 0
        self.attached = None
        self._attach_pending = False

    def _attach_step(self) -> None:
        """After each physics step while a close is pending: once the fingers have stopped closing (both finger
        speeds below :data:`ATTACH_STILL_SPEED` for :data:`ATTACH_STILL_STEPS` steps, after
        :data:`ATTACH_MIN_S`; or :data:`ATTACH_TIMEOUT_S` after the command), weld what they closed on (as
        RLBench grasps after its gripper's actuation is done) and stop waiting."""
        self._attach_steps += 1
        speed = float(np.max(np.abs(self.data.qvel[self._finger_dof])))
        self._attach_still = self._attach_still + 1 if speed < ATTACH_STILL_SPEED else 0
        t = self._attach_steps * float(self.model.opt.timestep)
        if (t >= ATTACH_MIN_S and self._attach_still >= ATTACH_STILL_STEPS) or t >= ATTACH_TIMEOUT_S:
            self._attach_pending = False
            self._try_attach()

    def _touches_fingers(self, geoms: np.ndarray) -> bool:
        """True when a contact joins a finger geom and one of ``geoms``."""
        d = self.data
        g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        fingers = self._finger_geoms
        return bool(np.any((np.isin(g1, fingers) & np.isin(g2, geoms)) | (np.isin(g2, fingers) & np.isin(g1, geoms))))

    def _try_attach(self) -> None:
        """Attach mode: weld to the hand, as it is now, the first graspable object that overlaps the attach box
        (inside the finger span) and that a finger touches (the fingers closed on it)."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        fromto = np.zeros(6)
        for ent, eq in self._attach_eq.items():
            geoms = np.flatnonzero(self.geom_entity == self.entity_ids[ent])
            if not self._touches_fingers(geoms):
                continue
            for g in geoms:
                if mujoco.mj_geomDistance(m, d, self._attach_geom, int(g), 0.01, fromto) <= 0.0:
                    b1, b2 = m.eq_obj1id[eq], m.eq_obj2id[eq]
                    R1, p1 = d.xmat[b1].reshape(3, 3), d.xpos[b1]
                    R2, p2 = d.xmat[b2].reshape(3, 3), d.xpos[b2]
                    m.eq_data[eq, 0:3] = 0.0  # anchor: body2's origin
                    m.eq_data[eq, 3:6] = R1.T @ (p2 - p1)  # body2's pose in body1's frame
                    m.eq_data[eq, 6:10] = mat_to_quat(R1.T @ R2)
                    m.eq_data[eq, 10] = 1.0
                    d.eq_active[eq] = 1
                    self.attached = ent
                    return

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps, calling the step hooks after each (when there are any)."""
        if not self.step_hooks and not self._attach_pending:
            mujoco.mj_step(self.model, self.data, nstep=n)
            return
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            for hook in self.step_hooks:
                hook(self)
            if self._attach_pending:
                self._attach_step()

    # --- cameras ------------------------------------------------------------------------------------------
    @property
    def cameras(self) -> tuple[str, ...]:
        """The configured cameras (``config.cameras``), rendered by :meth:`observe`."""
        return self.config.cameras

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        self._renderer.close()

    def intrinsics(self, camera: str) -> np.ndarray:
        """(3, 3) OpenCV intrinsics of ``camera`` at the configured resolution (square pixels, from fovy)."""
        return fovy_intrinsics(self.model.cam_fovy[self.camera_ids[camera]], self.config.image_size)

    def extrinsics(self, camera: str) -> np.ndarray:
        """(4, 4) camera-to-world transform of ``camera`` in the OpenCV convention (z forward, y down)."""
        cid = self.camera_ids[camera]
        return opencv_extrinsics(self.data.cam_xmat[cid], self.data.cam_xpos[cid])

    def render(self, camera: str, segmentation: bool | None = None) -> CameraFrame:
        """Render one RGB-D(-seg) frame from ``camera`` (shadows and reflections off)."""
        if camera not in CAMERA_NAMES:
            raise ObservationError(f"unknown camera {camera!r}; valid: {', '.join(CAMERA_NAMES)}")
        seg_on = self.config.segmentation if segmentation is None else segmentation
        rgb, depth, raw = self._renderer.rgbd(self.data, self.camera_ids[camera], seg_on)
        seg = None if raw is None else self._segmentation(raw[..., 0], raw[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)
        invalid = (depth <= NEAR * 1.01) | (depth >= FAR * 0.99)
        return self._frame(camera, rgb, depth, invalid, seg)

    def render_rgb(self, camera: str = "front") -> np.ndarray:
        """(H, W, 3) uint8 RGB only (for videos; no depth or segmentation pass)."""
        return self._renderer.rgb(self.data, self.camera_ids[camera])
