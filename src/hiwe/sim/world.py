"""The MuJoCo tabletop world: a table, robosuite's Franka Panda with its gripper, four RGB-D cameras.

Composed with :class:`mujoco.MjSpec`. The robot base is the world origin (see :mod:`hiwe.types`); the table top
is z = 0. The task root (where a task places its objects, as RLBench does) is :data:`TASK_ROOT`, 0.27 m in front of
the base. Camera poses are RLBench's (specs/rlbench-tasks.md), moved into this frame.

Actuation: the arm's torque motors are replaced by joint position servos with gravity compensation, so that a
joint-space path is tracked by streaming set-points; the gripper keeps robosuite's force-limited (20 N) position
servos. Tasks add their bodies through :meth:`WorldBuilder.add_body` before compilation.
"""

from __future__ import annotations

import atexit
import weakref
from dataclasses import dataclass, field

import mujoco
import numpy as np

from hiwe.errors import ObservationError
from hiwe.geometry.rotations import mat_to_quat
from hiwe.sim.assets import panda_gripper_xml, panda_robot_xml
from hiwe.sim.robot import PANDA, RobotSpec
from hiwe.types import CameraFrame, Observation

#: Task root in the world (robot base) frame, metres: RLBench's task origin, 0.27 m in front of the base.
TASK_ROOT = np.array([0.27, 0.0, 0.0])
#: RLBench world -> robot base frame offset (base at RLBench (-0.02, 0, 0.752)).
_RLBENCH_BASE = np.array([-0.02, 0.0, 0.752])
#: RLBench's start configuration of the Panda, radians.
HOME_Q = np.array([0.0, 0.1745, 0.0, -0.8727, 0.0, 1.2217, 0.7854])
ARM_JOINTS = PANDA.arm_joints
FINGER_JOINTS = PANDA.finger_joints
TCP_SITE = PANDA.tcp_site
#: Finger joint travel, metres per finger.
FINGER_OPEN = 0.04

# Camera-to-world rotations from RLBench (PyRep convention, pairs with -f intrinsics) and positions in the RLBench
# world. R_opencv = R_pyrep @ diag(-1, -1, 1); R_mujoco = R_pyrep @ diag(-1, 1, -1).
_RLBENCH_CAMERAS = {
    "front": ((1.35, 0.0, 1.58), [[0, -0.4226, -0.9063], [-1, 0, 0], [0, 0.9063, -0.4226]], 40.0),
    "left_shoulder": (
        (-0.175, 0.2, 1.98),
        [[0.1736, 0.8925, 0.4162], [0.9848, -0.1574, -0.0734], [0, 0.4226, -0.9063]],
        40.0,
    ),
    "right_shoulder": (
        (-0.175, -0.2, 1.98),
        [[-0.1736, 0.8925, 0.4162], [0.9848, 0.1574, 0.0734], [0, 0.4226, -0.9063]],
        40.0,
    ),
}
_LIVE_WORLDS: weakref.WeakSet = weakref.WeakSet()
_EXIT_HOOK = []


def _close_live_worlds() -> None:
    """Free GL contexts before the interpreter tears EGL down (else MuJoCo's Renderer.__del__ prints errors).

    Registered when the first renderer exists, i.e. after MuJoCo's GL backend registered its own exit hook, so
    that (exit hooks run last-in first-out) it runs first.
    """
    for w in list(_LIVE_WORLDS):
        w.close()


GRASP_MODES = ("friction", "attach")
#: RLBench's attach box between the fingers, half sizes in the TCP frame (closing axis, width, approach), m.
ATTACH_HALF = (0.05, 0.01, 0.0225)
_HAND_BODY = PANDA.hand_body

CAMERA_NAMES = ("front", "left_shoulder", "right_shoulder", "wrist")
_NEAR, _FAR = 0.01, 4.5

# Arm servo gains (N m / rad) and damping (N m s / rad), per joint; force limits as the real Panda's.
_KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)
_KV = np.array([450, 450, 350, 350, 200, 200, 200], dtype=float)
_TORQUE = np.array([87, 87, 87, 87, 12, 12, 12], dtype=float)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.asarray(R, dtype=float))
    return u @ vt


@dataclass
class WorldConfig:
    """World options.

    Attributes:
        grasp_mode: ``friction`` (physical grasps only) or ``attach`` (RLBench's "magic" grasp: on close, a
            graspable object overlapping a 10 x 2 x 4.5 cm box between the fingers is welded to the hand, and
            released on open; friction still acts).
        image_size: square camera resolution, pixels.
        cameras: which cameras to render.
        timestep: physics step, seconds.
        segmentation: render instance segmentation (needed by the oracle pointer and obstacle extraction).
    """

    image_size: int = 256
    cameras: tuple[str, ...] = CAMERA_NAMES
    timestep: float = 0.002
    segmentation: bool = True
    grasp_mode: str = "friction"

    def __post_init__(self) -> None:
        if self.grasp_mode not in GRASP_MODES:
            from hiwe.errors import ConfigError

            raise ConfigError(f"grasp_mode must be one of {GRASP_MODES}, got {self.grasp_mode!r}")


@dataclass
class EntitySpec:
    name: str
    body_names: list[str] = field(default_factory=list)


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
        s.visual.map.znear = _NEAR
        s.visual.map.zfar = _FAR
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
        self._add_cameras()

    def _add_robot(self) -> None:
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
        frame = self.spec.worldbody.add_frame(pos=[0, 0, 0])
        self.spec.attach(robot, frame=frame, prefix="panda/")
        for b in self.spec.bodies:
            if b.name.startswith("panda/"):
                b.gravcomp = 1.0
        for g in self.spec.geoms:
            # robosuite draws collision meshes (group 0) over the visual ones; hide them from the cameras.
            if g.name.startswith("panda/") and g.group == 0 and (g.contype or g.conaffinity):
                g.group = 3
        for i, jname in enumerate(ARM_JOINTS):
            self.spec.joint(jname).damping = 5.0
            self.spec.add_actuator(
                name=f"arm{i + 1}", target=jname, trntype=mujoco.mjtTrn.mjTRN_JOINT,
                gaintype=mujoco.mjtGain.mjGAIN_FIXED, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                gainprm=[_KP[i]] + [0] * 9, biasprm=[0, -_KP[i], -_KV[i]] + [0] * 7,
                forcelimited=True, forcerange=[-_TORQUE[i], _TORQUE[i]],
            )
        for a, b in [("leftfinger", "rightfinger"), ("finger_joint1_tip", "finger_joint2_tip"),
                     ("leftfinger", "finger_joint2_tip"), ("rightfinger", "finger_joint1_tip")]:
            self.spec.add_exclude(bodyname1=f"panda/gripper/{a}", bodyname2=f"panda/gripper/{b}")

    def _add_cameras(self) -> None:
        for name, (pos, R, fov) in _RLBENCH_CAMERAS.items():
            R_mj = _orthonormal(np.asarray(R, dtype=float) @ np.diag([-1.0, 1.0, -1.0]))
            p = np.asarray(pos) - _RLBENCH_BASE
            self.spec.worldbody.add_camera(name=name, pos=p, quat=mat_to_quat(R_mj), fovy=fov)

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

    def build(self) -> World:
        """Compile the spec into a :class:`World`."""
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


class World:
    """A compiled world: model, data, robot indices, cameras, entity segmentation.

    Attributes:
        model, data: MuJoCo model and state.
        robot: the robot's names (:data:`hiwe.sim.robot.PANDA`), read by the motion stack.
        arm_qpos: (7,) qpos addresses of the arm joints; ``arm_dof`` their dof addresses.
        entity_ids: entity name -> instance id used in segmentation images (``table`` = 0, ``robot`` = 1).
    """

    def __init__(self, model: mujoco.MjModel, config: WorldConfig, entity_bodies: dict[str, list[str]],
                 graspable: list[str] | None = None) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.config = config
        self.robot: RobotSpec = PANDA
        m = model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.arm_dof = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in FINGER_JOINTS])
        self.arm_act = np.array([m.actuator(f"arm{i}").id for i in range(1, 8)])
        self.finger_act = np.array([m.actuator(f"panda/gripper/gripper_finger_joint{i}").id for i in (1, 2)])
        self.tcp_site = m.site(TCP_SITE).id
        self.camera_ids = {c: m.camera("panda/gripper/wrist" if c == "wrist" else c).id for c in CAMERA_NAMES}
        self.joint_limits = np.array([m.jnt_range[m.joint(j).id] for j in ARM_JOINTS])
        # Entities: table 0, robot 1, tasks' objects from 2; geom -> instance id lookup for segmentation.
        self.entity_ids: dict[str, int] = {"table": 0, "robot": 1}
        self.geom_entity = np.full(m.ngeom, -1, dtype=np.int32)
        body_entity = np.full(m.nbody, -1, dtype=np.int32)
        for b in range(m.nbody):
            if m.body(b).name.startswith("panda/"):
                body_entity[b] = 1
        body_entity[m.body("table").id] = 0
        for ent, bodies in entity_bodies.items():
            eid = self.entity_ids.setdefault(ent, len(self.entity_ids))
            for bn in bodies:
                body_entity[m.body(bn).id] = eid
        # Children inherit their parent's entity.
        for b in range(1, m.nbody):
            if body_entity[b] < 0 and body_entity[m.body_parentid[b]] >= 0:
                body_entity[b] = body_entity[m.body_parentid[b]]
        self.geom_entity = body_entity[m.geom_bodyid].astype(np.int32)
        self.id_to_name = {v: k for k, v in self.entity_ids.items()}
        self.robot_geoms = np.flatnonzero(self.geom_entity == 1)
        self.graspable = list(graspable or [])
        #: callables ``hook(world)`` run after every physics step (task mechanisms: a cap that frees after
        #: turning 150 degrees, a lamp that lights). Tasks add them in ``initialize_episode``.
        self.step_hooks: list = []
        self.attached: str | None = None
        self._attach_eq = {e: model.equality(f"attach/{e}").id for e in self.graspable} if config.grasp_mode == \
            "attach" else {}
        self._attach_geom = model.geom("attach_zone").id if self._attach_eq else -1
        self._renderer: mujoco.Renderer | None = None
        self._vopt = mujoco.MjvOption()
        self._vopt.sitegroup[:] = 0
        self.gripper_open = True
        self.reset_robot()

    # --- state --------------------------------------------------------------------------------------------
    def reset_robot(self, q: np.ndarray = HOME_Q) -> None:
        """Put the arm at ``q`` (radians) with the gripper open, at rest, and recompute positions."""
        self.data.qpos[self.arm_qpos] = q
        self.data.qvel[:] = 0.0
        self.data.qpos[self.finger_qpos] = [FINGER_OPEN, -FINGER_OPEN]
        self.data.ctrl[self.arm_act] = q
        self.data.eq_active[:] = 0
        self.attached = None
        self.step_hooks = []
        self.set_gripper(True)
        mujoco.mj_forward(self.model, self.data)

    @property
    def q(self) -> np.ndarray:
        """(7,) current arm joint positions, radians (a copy)."""
        return self.data.qpos[self.arm_qpos].copy()

    def tcp_pose(self) -> np.ndarray:
        """(4, 4) current TCP pose in the world frame."""
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[self.tcp_site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[self.tcp_site]
        return T

    def finger_width(self) -> float:
        """Current opening between the fingertip pads' joints, metres (0.08 = fully open)."""
        q = self.data.qpos[self.finger_qpos]
        return float(q[0] - q[1])

    def set_gripper(self, open_: bool) -> None:
        """Command the gripper open (0.08 m) or closed (force-limited squeeze)."""
        self.gripper_open = bool(open_)
        target = FINGER_OPEN if open_ else 0.0
        self.data.ctrl[self.finger_act] = [target, -target]
        if self._attach_eq:
            if open_:
                self._release()
            else:
                self._try_attach()

    def _release(self) -> None:
        for eq in self._attach_eq.values():
            self.data.eq_active[eq] = 0
        self.attached = None

    def _try_attach(self) -> None:
        """Attach mode: weld the first graspable object overlapping the attach box to the hand, as it is now."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        fromto = np.zeros(6)
        for ent, eq in self._attach_eq.items():
            eid = self.entity_ids[ent]
            for g in np.flatnonzero(self.geom_entity == eid):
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

    def set_arm_target(self, q: np.ndarray) -> None:
        """Set the arm servo set-points, radians (7,)."""
        self.data.ctrl[self.arm_act] = q

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps, calling the step hooks after each (when there are any)."""
        if not self.step_hooks:
            mujoco.mj_step(self.model, self.data, nstep=n)
            return
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            for hook in self.step_hooks:
                hook(self)

    def body_pos(self, name: str) -> np.ndarray:
        """(3,) world position of body ``name`` (a copy)."""
        return self.data.xpos[self.model.body(name).id].copy()

    def entity_bodies(self, entity: str) -> list[int]:
        """Body ids belonging to ``entity``."""
        eid = self.entity_ids[entity]
        return sorted({int(self.model.geom_bodyid[g]) for g in np.flatnonzero(self.geom_entity == eid)})

    # --- cameras ------------------------------------------------------------------------------------------
    def _get_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            s = self.config.image_size
            self._renderer = mujoco.Renderer(self.model, s, s)
            _LIVE_WORLDS.add(self)
            if not _EXIT_HOOK:
                atexit.register(_close_live_worlds)
                _EXIT_HOOK.append(True)
        return self._renderer

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def intrinsics(self, camera: str) -> np.ndarray:
        """(3, 3) OpenCV intrinsics of ``camera`` at the configured resolution (square pixels, from fovy)."""
        s = self.config.image_size
        fovy = self.model.cam_fovy[self.camera_ids[camera]]
        f = (s / 2.0) / np.tan(np.deg2rad(fovy) / 2.0)
        return np.array([[f, 0.0, (s - 1) / 2.0], [0.0, f, (s - 1) / 2.0], [0.0, 0.0, 1.0]])

    def extrinsics(self, camera: str) -> np.ndarray:
        """(4, 4) camera-to-world transform of ``camera`` in the OpenCV convention (z forward, y down)."""
        cid = self.camera_ids[camera]
        R_mj = self.data.cam_xmat[cid].reshape(3, 3)
        T = np.eye(4)
        T[:3, :3] = R_mj @ np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = self.data.cam_xpos[cid]
        return T

    def render(self, camera: str, segmentation: bool | None = None) -> CameraFrame:
        """Render one RGB-D(-seg) frame from ``camera`` (shadows and reflections off)."""
        if camera not in CAMERA_NAMES:
            raise ObservationError(f"unknown camera {camera!r}; valid: {', '.join(CAMERA_NAMES)}")
        seg_on = self.config.segmentation if segmentation is None else segmentation
        r = self._get_renderer()
        r.update_scene(self.data, camera=self.camera_ids[camera], scene_option=self._vopt)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        seg = None
        if seg_on:
            r.enable_segmentation_rendering()
            raw = r.render()
            r.disable_segmentation_rendering()
            geom = raw[..., 0]
            is_geom = raw[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
            seg = np.where(is_geom & (geom >= 0), self.geom_entity[np.clip(geom, 0, None)], -1).astype(np.int32)
        invalid = (depth <= _NEAR * 1.01) | (depth >= _FAR * 0.99)
        if seg is not None:
            invalid |= seg < 0
        depth[invalid] = np.nan
        return CameraFrame(
            name=camera, rgb=rgb, depth=depth, K=self.intrinsics(camera), T_world_camera=self.extrinsics(camera),
            segmentation=seg, id_to_name=dict(self.id_to_name),
        )

    def render_rgb(self, camera: str = "front") -> np.ndarray:
        """(H, W, 3) uint8 RGB only (for videos; no depth or segmentation pass)."""
        r = self._get_renderer()
        r.update_scene(self.data, camera=self.camera_ids[camera], scene_option=self._vopt)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return r.render().copy()

    def observe(self, instruction: str, cameras: tuple[str, ...] | None = None) -> Observation:
        """Render the configured cameras and package the robot state."""
        cams = cameras or self.config.cameras
        frames = {c: self.render(c) for c in cams}
        return Observation(
            cameras=frames, instruction=instruction, gripper_open=self.gripper_open,
            tcp_position=self.tcp_pose()[:3, 3].copy(), joint_positions=self.q,
        )
