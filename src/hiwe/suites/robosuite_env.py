"""robosuite's own tasks for the unchanged HiWE pipeline, judged by robosuite's own ``_check_success()``.

:class:`RobosuiteEnv` wraps a ``robosuite.make(...)`` environment (Panda, robosuite 1.5.2) and offers what
:class:`hiwe.pipeline.HiWEAgent` uses from :class:`hiwe.env.TaskEnv`: ``reset(seed) -> instruction``, ``world``,
``task``, ``evaluate()``. :class:`RobosuiteWorld` gives robosuite's simulation the :class:`hiwe.sim.world.World`
API, so perception, planning, HGM and the motion stack run on it as they are.

**Frames.** HiWE's world frame (:mod:`hiwe.types`: robot base frame, table top z = 0) is robosuite's world frame
translated to the robot base's (x, y) and the support surface's height (the table top; the start bin's floor in
PickPlaceCan). robosuite's base is not rotated in these tasks (checked). The translation is the robot spec's
``origin`` (:class:`hiwe.sim.robot.RobotSpec`), so IK and FK work in HiWE's frame on robosuite's model.

**Cameras.** Rendered by robosuite's own renderer (``sim.render``), whose images are bottom-up: rows are flipped.
Depth comes normalised and is converted to metres by ``camera_utils.get_real_depth_map``; intrinsics from
``get_camera_intrinsic_matrix`` (principal point moved by -0.5 px: robosuite puts it at W/2, HiWE's pixel
coordinates put pixel centres on integers, so the image centre is (W - 1)/2); extrinsics from
``get_camera_extrinsic_matrix`` (already the OpenCV camera axes), translated into HiWE's frame. Segmentation is
robosuite's geom-id render, mapped to HiWE entities by body: the robot's subtree is ``robot``, the table is
``table``, the task's bodies carry their entity names (:mod:`hiwe.suites.robosuite_tasks`); the floor and the
walls are background (-1), whose depth is NaN as where HiWE's world has nothing. Shadows and reflections are
switched off (software rendering cost), and sites hidden (robosuite's transparent visualisation sites would
show in the segmentation). Camera names (HiWE -> robosuite): :data:`CAMERAS`.

**Controller.** robosuite's Panda has torque motors and robosuite's controllers run at 20 Hz through
``env.step``. HiWE's executor streams joint set-points at every physics step and holds the last one until the
arm is still, so here the arm's seven motors are turned into joint-space PD servos (the same gains and form as
HiWE's world: ``tau = kp (q_ref - q) - kv qdot``, clamped to robosuite's torque limits), implemented in the
actuators themselves (``gainprm`` / ``biasprm``) so that :func:`hiwe.motion.executor.execute_trajectory`'s
velocity feed-forward reads the right gains, plus compensation written to ``qfrc_applied`` between ``mj_step1``
and ``mj_step2``: of gravity and Coriolis forces (``qfrc_bias``, as robosuite's own controllers add) and of the
arm's passive forces (``qfrc_passive``: robosuite's air, density 1.2 with MuJoCo's inertia-box drag model, acting
on the links' placeholder inertias, brakes the wrist with ~6.5 N m at 1 rad/s, more than half its 12 N m limit,
which otherwise cannot track a 1 rad/s motion). The physics
options stay robosuite's (its Euler integrator is stable with these gains because robosuite gives the arm joints
rotor inertia, ``armature``). The gripper keeps robosuite's own position actuators. ``env.step`` is never called:
physics is stepped on ``env.sim`` directly.

**Success** is ``env._check_success()`` and nothing else.

Episodes are reset with ``hard_reset=False`` (the model is compiled once, so the servo conversion persists) and
robosuite's own random generator re-seeded in place from the episode seed, so the same seed gives the same
placement.
"""

from __future__ import annotations

import atexit
import importlib
import logging
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from hiwe.errors import ConfigError, MissingDependencyError, ObservationError, UnknownNameError
from hiwe.sim.robot import PANDA_PAD_CENTRE_Z, RobotSpec
from hiwe.suites.robosuite_tasks import ROBOSUITE_TASKS, RobosuiteTask
from hiwe.types import CameraFrame, Observation

#: HiWE camera name -> robosuite camera. ``front`` (pointed on by default) is robomimic's image camera.
CAMERAS = {"front": "agentview", "bird": "birdview", "side": "sideview", "frontview": "frontview",
           "robotview": "robot0_robotview", "wrist": "robot0_eye_in_hand"}
#: Arm servo gains (N m / rad, N m s / rad), as HiWE's world's.
_KP = np.array([4500, 4500, 3500, 3500, 2000, 2000, 2000], dtype=float)
_KV = np.array([450, 450, 350, 350, 200, 200, 200], dtype=float)
#: Finger travel per finger, metres (robosuite's gripper actuators' range).
FINGER_OPEN = 0.04

_LIVE: weakref.WeakSet = weakref.WeakSet()
_EXIT_HOOK: list = []


def _close_live() -> None:
    """Close robosuite environments (their GL contexts) before EGL is torn down at exit."""
    for env in list(_LIVE):
        env.close()


def _robosuite():
    """The robosuite module (imported on first use: it is slow and prints at import)."""
    try:
        rs = importlib.import_module("robosuite")
    except ImportError as e:
        raise MissingDependencyError(
            f"the robosuite suite needs robosuite: pip install 'robosuite==1.5.2' ({e})"
        ) from e
    logging.getLogger("robosuite_logs").setLevel(logging.WARNING)
    return rs


@dataclass
class RobosuiteConfig:
    """Options of the robosuite adapter.

    Attributes:
        image_size: square camera resolution, pixels.
        cameras: HiWE camera names rendered at each observation (keys of :data:`CAMERAS`); empty: the task's
            (:attr:`hiwe.suites.robosuite_tasks.RobosuiteTask.cameras`).
        segmentation: render instance segmentation (the oracle pointer and obstacle points need it).
        grasp_mode: only ``friction`` (robosuite's physics; no weld-on-close).
    """

    image_size: int = 256
    cameras: tuple[str, ...] = ()
    segmentation: bool = True
    grasp_mode: str = "friction"

    def __post_init__(self) -> None:
        if self.grasp_mode != "friction":
            raise ConfigError(f"the robosuite suite grasps physically only (grasp_mode 'friction'), got "
                              f"{self.grasp_mode!r}")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ConfigError(f"unknown robosuite camera(s) {unknown}; valid: {', '.join(CAMERAS)}")


class RobosuiteWorld:
    """robosuite's simulation behind the :class:`hiwe.sim.world.World` API (see the module docstring).

    Attributes:
        env: the robosuite environment; ``model``, ``data``: its raw MuJoCo model and data (``env.sim``'s).
        robot: the Panda's names in robosuite and HiWE's frame's origin (:class:`hiwe.sim.robot.RobotSpec`).
        entity_ids: entity name -> instance id (``table`` = 0, ``robot`` = 1, the task's entities from 2).
    """

    def __init__(self, env, task: RobosuiteTask, config: RobosuiteConfig) -> None:
        self.env = env
        self.sim = env.sim
        self.task = task
        self.config = config
        m = self.model = env.sim.model._model
        self.data = env.sim.data._data
        r = env.robots[0]
        arm = r.arms[0]
        gp = r.gripper[arm].naming_prefix
        base = m.body(r.robot_model.root_body).id
        mujoco.mj_forward(m, self.data)
        if not np.allclose(self.data.xmat[base].reshape(3, 3), np.eye(3), atol=1e-9):
            raise ConfigError("the robosuite adapter expects the robot base aligned with robosuite's world axes")
        site = m.site(int(r.eef_site_id[arm]))  # robosuite's grip site
        hand = m.body(f"{gp}right_gripper")
        # The grip site sits on the hand's z axis; HiWE's TCP is the pads' centre, PANDA_PAD_CENTRE_Z from the hand.
        R_h, p_h = self.data.xmat[hand.id].reshape(3, 3), self.data.xpos[hand.id]
        site_in_hand = R_h.T @ (self.data.site_xpos[site.id] - p_h)
        origin = (float(self.data.xpos[base][0]), float(self.data.xpos[base][1]), self._support_height(task))
        self.robot = RobotSpec(
            arm_joints=tuple(r.robot_joints),
            finger_joints=(f"{gp}finger_joint1", f"{gp}finger_joint2"),
            tcp_site=site.name,
            tcp_offset=float(PANDA_PAD_CENTRE_Z - site_in_hand[2]),
            left_finger=(f"{gp}leftfinger", f"{gp}finger_joint1_tip"),
            right_finger=(f"{gp}rightfinger", f"{gp}finger_joint2_tip"),
            hand_body=hand.name,
            origin=origin,
        )
        self._origin = self.robot.origin_array
        joints = [m.joint(j) for j in self.robot.arm_joints]
        self.arm_qpos = np.array([j.qposadr[0] for j in joints])
        self.arm_dof = np.array([j.dofadr[0] for j in joints])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in self.robot.finger_joints])
        self.joint_limits = np.array([m.jnt_range[j.id] for j in joints])
        self.arm_act = self._actuator_of(self.robot.arm_joints)
        self.finger_act = self._actuator_of(self.robot.finger_joints)
        self.tcp_site = site.id
        names = {m.camera(i).name for i in range(m.ncam)}
        self.camera_ids = {c: m.camera(n).id for c, n in CAMERAS.items() if n in names}
        self.cameras = tuple(config.cameras or task.cameras)
        missing = [c for c in self.cameras if c not in self.camera_ids]
        if missing:
            raise ConfigError(f"robosuite {task.name} has no camera(s) {missing}; it has {sorted(self.camera_ids)}")
        self._install_servos()
        self._build_entities(base)
        self.graspable: list[str] = []
        self.attached: str | None = None
        self.step_hooks: list = []
        self.gripper_open = True
        self._render_flags_set = False

    # --- set-up ---------------------------------------------------------------------------------------------
    def _support_height(self, task: RobosuiteTask) -> float:
        """Height (robosuite world z) of the surface the task's objects rest on: HiWE's z = 0."""
        if task.support == "table":
            return float(self.env.model.mujoco_arena.table_offset[2])
        m, d = self.model, self.data
        b = m.body(task.support).id
        tops = [d.geom_xpos[g][2] + m.geom_size[g][2] for g in range(m.ngeom)
                if m.geom_bodyid[g] == b and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        if not tops:
            raise ConfigError(f"support body {task.support!r} has no box geoms")
        return float(min(tops))  # the floor plate: the lowest box top of the body

    def _actuator_of(self, joints: tuple[str, ...]) -> np.ndarray:
        m = self.model
        ids = []
        for j in joints:
            jid = m.joint(j).id
            acts = [a for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                    and m.actuator_trnid[a, 0] == jid]
            if len(acts) != 1:
                raise ConfigError(f"joint {j!r} has {len(acts)} actuators; expected one")
            ids.append(acts[0])
        return np.array(ids)

    def _install_servos(self) -> None:
        """robosuite's arm torque motors -> PD position servos with its torque limits (see the module docstring)."""
        m = self.model
        for i, a in enumerate(self.arm_act):
            if m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_gainprm[a, 0] == _KP[i]:
                continue  # already converted (a second world on the same env)
            limit = float(np.max(np.abs(m.actuator_ctrlrange[a])))
            m.actuator_gaintype[a] = mujoco.mjtGain.mjGAIN_FIXED
            m.actuator_gainprm[a, :] = 0.0
            m.actuator_gainprm[a, 0] = _KP[i]
            m.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[a, :] = 0.0
            m.actuator_biasprm[a, 1] = -_KP[i]
            m.actuator_biasprm[a, 2] = -_KV[i]
            m.actuator_ctrllimited[a] = 1
            m.actuator_ctrlrange[a] = self.joint_limits[i]
            m.actuator_forcelimited[a] = 1
            m.actuator_forcerange[a] = [-limit, limit]

    def _build_entities(self, base: int) -> None:
        m = self.model
        self.entity_ids: dict[str, int] = {"table": 0, "robot": 1}
        body_entity = np.full(m.nbody, -1, dtype=np.int32)
        body_entity[base] = 1
        if self.task.support == "table":
            body_entity[m.body("table").id] = 0
        for ent, bodies in self.task.entities.items():
            eid = self.entity_ids.setdefault(ent, len(self.entity_ids))
            for bn in bodies:
                body_entity[m.body(bn).id] = eid
        for b in range(1, m.nbody):  # parents come first: children inherit their parent's entity
            if body_entity[b] < 0 and body_entity[m.body_parentid[b]] >= 0:
                body_entity[b] = body_entity[m.body_parentid[b]]
        self.geom_entity = body_entity[m.geom_bodyid].astype(np.int32)
        self.id_to_name = {v: k for k, v in self.entity_ids.items()}
        self.robot_geoms = np.flatnonzero(self.geom_entity == 1)

    # --- state ----------------------------------------------------------------------------------------------
    def reset_robot(self) -> None:
        """After robosuite's reset: hold the arm where robosuite put it, gripper open, at rest."""
        d = self.data
        d.qvel[self.arm_dof] = 0.0
        d.qpos[self.finger_qpos] = [FINGER_OPEN, -FINGER_OPEN]
        d.ctrl[self.arm_act] = d.qpos[self.arm_qpos]
        d.qfrc_applied[:] = 0.0
        self.attached = None
        self.step_hooks = []
        self.set_gripper(True)
        mujoco.mj_forward(self.model, d)

    @property
    def q(self) -> np.ndarray:
        """(7,) current arm joint positions, radians (a copy)."""
        return self.data.qpos[self.arm_qpos].copy()

    def tcp_pose(self) -> np.ndarray:
        """(4, 4) current TCP pose in HiWE's world frame."""
        R = self.data.site_xmat[self.tcp_site].reshape(3, 3)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.data.site_xpos[self.tcp_site] + self.robot.tcp_offset * R[:, 2] - self._origin
        return T

    def finger_width(self) -> float:
        """Current opening between the fingertip pads' joints, metres (0.08 = fully open)."""
        q = self.data.qpos[self.finger_qpos]
        return float(q[0] - q[1])

    def set_gripper(self, open_: bool) -> None:
        """Command the gripper open (0.08 m) or closed (robosuite's force-limited position actuators)."""
        self.gripper_open = bool(open_)
        target = FINGER_OPEN if open_ else 0.0
        self.data.ctrl[self.finger_act] = [target, -target]

    def set_arm_target(self, q: np.ndarray) -> None:
        """Set the arm servo set-points, radians (7,)."""
        self.data.ctrl[self.arm_act] = q

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps with the arm's bias and passive forces compensated, then the step hooks."""
        m, d, dof = self.model, self.data, self.arm_dof
        for _ in range(n):
            mujoco.mj_step1(m, d)
            d.qfrc_applied[dof] = d.qfrc_bias[dof] - d.qfrc_passive[dof]
            mujoco.mj_step2(m, d)
            for hook in self.step_hooks:
                hook(self)

    def body_pos(self, name: str) -> np.ndarray:
        """(3,) position of body ``name`` in HiWE's world frame (a copy)."""
        return self.data.xpos[self.model.body(name).id] - self._origin

    def entity_bodies(self, entity: str) -> list[int]:
        """Body ids belonging to ``entity``."""
        eid = self.entity_ids[entity]
        return sorted({int(self.model.geom_bodyid[g]) for g in np.flatnonzero(self.geom_entity == eid)})

    # --- cameras --------------------------------------------------------------------------------------------
    def _rs_camera(self, camera: str) -> str:
        if camera not in self.camera_ids:
            raise ObservationError(f"unknown camera {camera!r}; valid: {', '.join(self.camera_ids)}")
        return CAMERAS[camera]

    def intrinsics(self, camera: str) -> np.ndarray:
        """(3, 3) OpenCV intrinsics (robosuite's, principal point at (W - 1) / 2, (H - 1) / 2)."""
        from robosuite.utils import camera_utils

        s = self.config.image_size
        K = np.array(camera_utils.get_camera_intrinsic_matrix(self.sim, self._rs_camera(camera), s, s), dtype=float)
        K[0, 2] -= 0.5
        K[1, 2] -= 0.5
        return K

    def extrinsics(self, camera: str) -> np.ndarray:
        """(4, 4) camera-to-world transform (OpenCV camera axes) in HiWE's world frame."""
        from robosuite.utils import camera_utils

        T = np.array(camera_utils.get_camera_extrinsic_matrix(self.sim, self._rs_camera(camera)), dtype=float)
        T[:3, 3] -= self._origin
        return T

    def _context(self):
        ctx = self.sim._render_context_offscreen
        if ctx is None:
            raise ObservationError("robosuite has no offscreen renderer (make the env with has_offscreen_renderer)")
        if not self._render_flags_set:
            ctx.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            ctx.vopt.sitegroup[:] = 0  # robosuite's visualisation sites (grip cylinder): transparent, yet segmented
            self._render_flags_set = True
        return ctx

    def render(self, camera: str, segmentation: bool | None = None) -> CameraFrame:
        """One RGB-D(-seg) frame from ``camera``, in HiWE's conventions (top row first, metres, NaN invalid)."""
        from robosuite.utils import camera_utils

        name = self._rs_camera(camera)
        seg_on = self.config.segmentation if segmentation is None else segmentation
        s = self.config.image_size
        self._context()
        mujoco.mj_forward(self.model, self.data)
        rgb, depth_n = self.sim.render(width=s, height=s, camera_name=name, depth=True)
        rgb = np.ascontiguousarray(rgb[::-1])
        depth_n = depth_n[::-1]
        depth = np.asarray(camera_utils.get_real_depth_map(self.sim, depth_n), dtype=np.float32)
        invalid = depth_n >= 1.0 - 1e-6  # nothing rendered (the far plane)
        seg = None
        if seg_on:
            raw = self.sim.render(width=s, height=s, camera_name=name, segmentation=True)[::-1]
            is_geom = (raw[..., 0] == mujoco.mjtObj.mjOBJ_GEOM) & (raw[..., 1] >= 0)
            seg = np.where(is_geom, self.geom_entity[np.clip(raw[..., 1], 0, None)], -1).astype(np.int32)
            invalid |= seg < 0
        depth[invalid] = np.nan
        return CameraFrame(
            name=camera, rgb=rgb, depth=np.ascontiguousarray(depth), K=self.intrinsics(camera),
            T_world_camera=self.extrinsics(camera), segmentation=None if seg is None else np.ascontiguousarray(seg),
            id_to_name=dict(self.id_to_name),
        )

    def render_rgb(self, camera: str = "front") -> np.ndarray:
        """(H, W, 3) uint8 RGB only (videos)."""
        s = self.config.image_size
        self._context()
        mujoco.mj_forward(self.model, self.data)
        rgb = self.sim.render(width=s, height=s, camera_name=self._rs_camera(camera))
        return np.ascontiguousarray(rgb[::-1])

    def observe(self, instruction: str, cameras: tuple[str, ...] | None = None) -> Observation:
        """Render the configured cameras and package the robot state."""
        frames = {c: self.render(c) for c in (cameras or self.cameras)}
        return Observation(
            cameras=frames, instruction=instruction, gripper_open=self.gripper_open,
            tcp_position=self.tcp_pose()[:3, 3].copy(), joint_positions=self.q,
        )

    def close(self) -> None:
        """Nothing of its own to release (the environment owns the renderer)."""


class RobosuiteEnv:
    """A robosuite task as a HiWE environment (``reset`` / ``world`` / ``task`` / ``evaluate``).

    Args:
        task: a name in :data:`hiwe.suites.robosuite_tasks.ROBOSUITE_TASKS` (``Lift``, ``Stack``, ``PickPlaceCan``,
            ``NutAssemblySquare``, ``Door``) or a :class:`~hiwe.suites.robosuite_tasks.RobosuiteTask`.
        config: cameras and image size.
    """

    def __init__(self, task: str | RobosuiteTask, config: RobosuiteConfig | None = None) -> None:
        if isinstance(task, str):
            if task not in ROBOSUITE_TASKS:
                raise UnknownNameError("robosuite task", task, list(ROBOSUITE_TASKS))
            task = ROBOSUITE_TASKS[task]
        self.task = task
        self.config = config or RobosuiteConfig()
        rs = _robosuite()
        kwargs = dict(robots="Panda", has_renderer=False, has_offscreen_renderer=True, use_camera_obs=False,
                      ignore_done=True, hard_reset=False, seed=0)
        kwargs.update(task.env_kwargs)
        self.env = rs.make(task.name, **kwargs)
        _LIVE.add(self)
        if not _EXIT_HOOK:
            atexit.register(_close_live)
            _EXIT_HOOK.append(True)
        self.env.reset()
        self.world = RobosuiteWorld(self.env, task, self.config)
        self.world.reset_robot()
        self.seed: int | None = None
        self.instruction = ""

    def reset(self, seed: int) -> str:
        """robosuite's reset with its generator re-seeded from ``seed``; returns the sampled instruction."""
        self.seed = int(seed)
        # robosuite's placement samplers and robot-noise share env.rng: re-seed that generator in place.
        self.env.rng.bit_generator.state = np.random.default_rng(self.seed).bit_generator.state
        self.env.reset()
        self.world.reset_robot()
        self.instruction = self.task.sample_instruction(np.random.default_rng([self.seed, 1]))
        return self.instruction

    def evaluate(self) -> dict:
        """robosuite's own success check, ``env._check_success()``, on the current state."""
        mujoco.mj_forward(self.world.model, self.world.data)
        ok = bool(self.env._check_success())
        return {"success": ok, "check": f"robosuite {self.task.name}._check_success()",
                "reason": "" if ok else f"robosuite {self.task.name}._check_success() is False"}

    def close(self) -> None:
        """Close the robosuite environment (its renderer)."""
        if getattr(self, "env", None) is not None:
            self.env.close()
            self.env = None
        _LIVE.discard(self)


class RobosuiteSuite:
    """The ``robosuite`` suite: robosuite's tasks through :class:`RobosuiteEnv`."""

    name = "robosuite"

    def tasks(self) -> list[str]:
        """The task names."""
        return sorted(ROBOSUITE_TASKS)

    def make_env(self, task: str, *, grasp_mode: str = "friction") -> RobosuiteEnv:
        """The task's environment (robosuite grasps physically: ``grasp_mode`` must be ``friction``)."""
        return RobosuiteEnv(task, RobosuiteConfig(grasp_mode=grasp_mode))


SUITE = RobosuiteSuite()
