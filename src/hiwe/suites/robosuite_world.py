"""robosuite's simulation behind HiWE's robot-world API (:class:`hiwe.sim.robot_world.RobotWorld`), so perception,
planning, HGM and the motion stack run on it as they are (:mod:`hiwe.suites.robosuite_env` makes the environment).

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
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hiwe.errors import ConfigError, ObservationError
from hiwe.sim.robot import PANDA_PAD_CENTRE_Z, RobotSpec
from hiwe.sim.robot_world import ARM_KP, ARM_KV, RobotWorld
from hiwe.suites.robosuite_tasks import RobosuiteTask
from hiwe.types import CameraFrame

#: HiWE camera name -> robosuite camera. ``front`` (pointed on by default) is robomimic's image camera.
CAMERAS = {"front": "agentview", "bird": "birdview", "side": "sideview", "frontview": "frontview",
           "robotview": "robot0_robotview", "wrist": "robot0_eye_in_hand"}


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


class RobosuiteWorld(RobotWorld):
    """robosuite's simulation behind the :class:`~hiwe.sim.robot_world.RobotWorld` API (see the module docstring).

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
        self._index_robot()
        self.arm_act = self._actuator_of(self.robot.arm_joints)
        self.finger_act = self._actuator_of(self.robot.finger_joints)
        names = {m.camera(i).name for i in range(m.ncam)}
        self.camera_ids = {c: m.camera(n).id for c, n in CAMERAS.items() if n in names}
        self._cameras = tuple(config.cameras or task.cameras)
        missing = [c for c in self._cameras if c not in self.camera_ids]
        if missing:
            raise ConfigError(f"robosuite {task.name} has no camera(s) {missing}; it has {sorted(self.camera_ids)}")
        self._install_servos()
        self._build_entities(base)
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
            if m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_AFFINE and m.actuator_gainprm[a, 0] == ARM_KP[i]:
                continue  # already converted (a second world on the same env)
            limit = float(np.max(np.abs(m.actuator_ctrlrange[a])))
            m.actuator_gaintype[a] = mujoco.mjtGain.mjGAIN_FIXED
            m.actuator_gainprm[a, :] = 0.0
            m.actuator_gainprm[a, 0] = ARM_KP[i]
            m.actuator_biastype[a] = mujoco.mjtBias.mjBIAS_AFFINE
            m.actuator_biasprm[a, :] = 0.0
            m.actuator_biasprm[a, 1] = -ARM_KP[i]
            m.actuator_biasprm[a, 2] = -ARM_KV[i]
            m.actuator_ctrllimited[a] = 1
            m.actuator_ctrlrange[a] = self.joint_limits[i]
            m.actuator_forcelimited[a] = 1
            m.actuator_forcerange[a] = [-limit, limit]

    def _build_entities(self, base: int) -> None:
        """Segmentation ids: the robot's subtree ``robot``, the table ``table`` (when the support), the task's."""
        body_entity = np.full(self.model.nbody, -1, dtype=np.int32)
        body_entity[base] = 1
        if self.task.support == "table":
            body_entity[self.model.body("table").id] = 0
        self._segment(body_entity, self.task.entities)

    # --- state ----------------------------------------------------------------------------------------------
    def reset_robot(self) -> None:
        """After robosuite's reset: hold the arm where robosuite put it, gripper open, at rest."""
        d = self.data
        d.qvel[self.arm_dof] = 0.0
        d.ctrl[self.arm_act] = d.qpos[self.arm_qpos]
        d.qfrc_applied[:] = 0.0
        self._rest_gripper()

    def step(self, n: int = 1) -> None:
        """Advance physics by ``n`` steps with the arm's bias and passive forces compensated, then the step hooks."""
        m, d, dof = self.model, self.data, self.arm_dof
        for _ in range(n):
            mujoco.mj_step1(m, d)
            d.qfrc_applied[dof] = d.qfrc_bias[dof] - d.qfrc_passive[dof]
            mujoco.mj_step2(m, d)
            for hook in self.step_hooks:
                hook(self)

    # --- cameras --------------------------------------------------------------------------------------------
    @property
    def cameras(self) -> tuple[str, ...]:
        """The cameras :meth:`observe` renders: the configured ones, else the task's."""
        return self._cameras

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
            seg = self._segmentation(raw[..., 1], raw[..., 0] == mujoco.mjtObj.mjOBJ_GEOM)
        return self._frame(camera, rgb, depth, invalid, seg)

    def render_rgb(self, camera: str = "front") -> np.ndarray:
        """(H, W, 3) uint8 RGB only (videos)."""
        s = self.config.image_size
        self._context()
        mujoco.mj_forward(self.model, self.data)
        rgb = self.sim.render(width=s, height=s, camera_name=self._rs_camera(camera))
        return np.ascontiguousarray(rgb[::-1])

    def close(self) -> None:
        """Nothing of its own to release (the environment owns the renderer)."""
