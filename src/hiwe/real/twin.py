"""The real cell's MuJoCo twin: the arm follows the commands the Piper would get, the camera renders what the
RealSense would see, the objects move under physics.

:class:`CellTwin` holds the model (:mod:`hiwe.real.twin_model`) and one task episode's scene
(:mod:`hiwe.real.twin_tasks`). :class:`TwinSDK` is a :class:`~hiwe.real.dryrun.DryRunSDK` whose commands also drive
the twin, and whose clock is the twin's simulated time: a :class:`~hiwe.real.piper.PiperArm` built with
``clock=twin.clock, sleep=twin.sleep`` runs every safety check against simulated time, and each ``sleep`` advances
the physics. So a dry run of ``hiwe real run`` executes, command by command, on the twin.

What is simulated and what is not (say so beside every figure):

- the arm is *kinematic*: each joint moves toward its last commanded target at up to :attr:`CellTwin.joint_speed`
  (no dynamics, no tracking error; it pushes objects but nothing pushes it back);
- the gripper closes at :attr:`CellTwin.finger_speed` until both fingers touch the same object, which is then
  held rigidly (a free object) or drags its slide joint along (a drawer) until the gripper opens;
- objects, the drawer's slide and everything released move under MuJoCo's physics (gravity, contacts, friction).

Frames: the arm's base frame is the world frame (table top z = 0), metres, radians, seconds.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from hiwe.real.dryrun import DryRunSDK
from hiwe.real.kinematics import READY_JOINTS, PiperKinematics
from hiwe.real.twin_model import cell_xml, default_camera_pose
from hiwe.real.twin_tasks import TwinTask
from hiwe.real.units import mdeg_to_rad, um_to_m
from hiwe.sim.robot_world import ExitCloser
from hiwe.types import CameraFrame

#: Renderers still holding a GL context, closed at exit.
_RENDERERS = ExitCloser()
#: The twin's camera: RealSense D435-like colour stream (640 x 480, 42.5 degrees vertical field of view).
CAMERA_SIZE, CAMERA_FOVY = (640, 480), 42.5


class CellTwin:
    """The twin of the real cell (see the module docstring).

    Args:
        task: the episode's scene (None: the arm and the table only).
        T_base_camera: (4, 4) the camera's calibrated pose (the cell file's), OpenCV axes; default
            :func:`~hiwe.real.twin_model.default_camera_pose`.
        q0: the arm's start joints (6,) radians.
        kinematics: the arm's model (its TCP offset shapes the gripper).
        size: image (width, height), pixels; ``fovy_deg`` the vertical field of view.
        tool: what the flange holds, :func:`~hiwe.real.twin_model.charuco_tool`'s (MJCF, assets MJCF, files).
    """

    joint_speed = 1.0  # rad/s, above the safety limit so that the twin keeps up with every accepted command
    finger_speed = 0.1  # m/s of the opening

    def __init__(self, task: TwinTask | None = None, *, T_base_camera: np.ndarray | None = None,
                 q0: np.ndarray | None = None, kinematics: PiperKinematics | None = None,
                 size: tuple[int, int] = CAMERA_SIZE, fovy_deg: float = CAMERA_FOVY,
                 tool: tuple[str, str, dict[str, bytes]] | None = None) -> None:
        self.task, self.kin = task, kinematics or PiperKinematics()
        self.T_base_camera = default_camera_pose() if T_base_camera is None else np.asarray(T_base_camera, float)
        self.size, self.fovy = size, float(fovy_deg)
        tool_xml, asset_xml, files = tool or ("", "", {})
        xml = cell_xml(self.kin, self.T_base_camera, self.fovy, size, task.bodies if task else "", tool_xml,
                       asset_xml)
        self.model = mujoco.MjModel.from_xml_string(xml, files)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.joint(f"joint{i}").qposadr[0] for i in range(1, 7)])
        self.arm_dof = np.array([m.joint(f"joint{i}").dofadr[0] for i in range(1, 7)])
        self.finger_qpos = np.array([m.joint(f"finger_joint_{s}").qposadr[0] for s in "lr"])
        self.finger_dof = np.array([m.joint(f"finger_joint_{s}").dofadr[0] for s in "lr"])
        self.finger_geoms = (m.geom("finger_l").id, m.geom("finger_r").id)
        self.flange = m.body("link6").id
        self._index_entities(task.entities if task else {})
        self.q_target = np.asarray(READY_JOINTS if q0 is None else q0, dtype=float)
        self.data.qpos[self.arm_qpos] = self.q_target
        self.width = self.width_target = 0.0
        self.held: dict[str, Any] | None = None
        self.arm_contacts: set[str] = set()
        self.frame_hooks: list = []
        mujoco.mj_forward(m, self.data)
        self._renderer: mujoco.Renderer | None = None
        self.settle(0.3)

    # --- entities (segmentation, the pointer's names) -------------------------------------------------------------
    def _index_entities(self, entities: dict[str, str]) -> None:
        m = self.model
        self.entity_ids = {"table": 0, "robot": 1}
        body_entity = np.full(m.nbody, -1)
        for b in range(1, m.nbody):
            name = m.body(b).name
            if name in entities:
                body_entity[b] = self.entity_ids.setdefault(entities[name], len(self.entity_ids))
            elif name.startswith(("link", "finger_")):
                body_entity[b] = 1
            elif body_entity[m.body_parentid[b]] >= 0:
                body_entity[b] = body_entity[m.body_parentid[b]]
        self.geom_entity = body_entity[m.geom_bodyid]
        self.geom_entity[m.geom_bodyid == 0] = 0  # world-body geoms: the table
        self.geom_entity[m.geom("base").id] = 1
        self.id_to_name = {v: k for k, v in self.entity_ids.items()}
        self.arm_geoms = set(np.flatnonzero(self.geom_entity == 1).tolist())

    def body_pos(self, name: str) -> np.ndarray:
        """(3,) a body's position, metres."""
        return self.data.xpos[self.model.body(name).id].copy()

    # --- time ------------------------------------------------------------------------------------------------------
    def clock(self) -> float:
        """Simulated seconds (the arm's clock in a twin run)."""
        return float(self.data.time)

    def sleep(self, dt: float) -> None:
        """Advance the physics by ``dt`` simulated seconds, the arm and the gripper moving toward their targets."""
        for _ in range(max(1, int(round(dt / self.model.opt.timestep)))):
            self._step()

    def settle(self, seconds: float) -> None:
        """Let the scene come to rest for ``seconds`` (the arm holding its target)."""
        self.sleep(seconds)

    def _step(self) -> None:
        m, d, h = self.model, self.data, float(self.model.opt.timestep)
        q = d.qpos[self.arm_qpos]
        dq = np.clip(self.q_target - q, -self.joint_speed * h, self.joint_speed * h)
        d.qpos[self.arm_qpos] = q + dq
        d.qvel[self.arm_dof] = dq / h
        self._step_gripper(h)
        mujoco.mj_step(m, d)
        d.qpos[self.arm_qpos] = q + dq  # the kinematic arm: nothing pushes it
        d.qvel[self.arm_dof] = 0.0
        d.qpos[self.finger_qpos] = self.width / 2
        d.qvel[self.finger_dof] = 0.0
        mujoco.mj_kinematics(m, d)
        self._follow_held()
        self._note_contacts()
        for hook in self.frame_hooks:
            hook(self)

    # --- the gripper ------------------------------------------------------------------------------------------------
    def _finger_touches(self) -> list[set[int]]:
        """For each finger, the scene bodies' entity ids it touches."""
        d, out = self.data, [set(), set()]
        for c in d.contact[: d.ncon]:
            for k, f in enumerate(self.finger_geoms):
                other = c.geom2 if c.geom1 == f else c.geom1 if c.geom2 == f else None
                if other is not None and int(other) not in self.arm_geoms:
                    out[k].add(int(other))
        return out

    def _step_gripper(self, h: float) -> None:
        if self.width < self.width_target:
            self.width = min(self.width_target, self.width + self.finger_speed * h)
        elif self.width > self.width_target and self.held is None:
            touch = self._finger_touches()
            bodies = [{self._grasp_body(g) for g in t} - {None} for t in touch]
            both = bodies[0] & bodies[1]
            if both:
                self._grasp(both.pop())
            else:
                self.width = max(self.width_target, self.width - self.finger_speed * h)

    def _grasp_body(self, geom: int) -> int | None:
        """The body a grasp of ``geom`` holds: its free-joint root, or the body of the slide joint it hangs on;
        None for a fixed geom (the table, a fixed jar)."""
        m, b = self.model, int(self.model.geom_bodyid[geom])
        while b > 0:
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                if m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_SLIDE):
                    return b
            b = int(m.body_parentid[b])
        return None

    def _grasp(self, body: int) -> None:
        m, d = self.model, self.data
        j = int(m.body_jntadr[body])
        T_f, T_b = self._pose(self.flange), self._pose(body)
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            self.held = {"body": body, "joint": j, "free": True, "offset": np.linalg.inv(T_f) @ T_b}
        else:
            axis = d.xmat[body].reshape(3, 3) @ m.jnt_axis[j]
            self.held = {"body": body, "joint": j, "free": False, "axis": axis, "p0": T_f[:3, 3].copy(),
                         "q0": float(d.qpos[m.jnt_qposadr[j]])}

    def _pose(self, body: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.data.xmat[body].reshape(3, 3), self.data.xpos[body]
        return T

    def _follow_held(self) -> None:
        if self.held is None:
            return
        m, d, h = self.model, self.data, self.held
        adr, dof = m.jnt_qposadr[h["joint"]], m.jnt_dofadr[h["joint"]]
        if h["free"]:
            from hiwe.geometry.rotations import mat_to_quat

            T = self._pose(self.flange) @ h["offset"]
            d.qpos[adr:adr + 3], d.qpos[adr + 3:adr + 7] = T[:3, 3], mat_to_quat(T[:3, :3])
            d.qvel[dof:dof + 6] = 0.0
        else:
            lo, hi = m.jnt_range[h["joint"]]
            s = h["q0"] + float(h["axis"] @ (self.data.xpos[self.flange] - h["p0"]))
            d.qpos[adr], d.qvel[dof] = np.clip(s, lo, hi), 0.0
        mujoco.mj_kinematics(m, d)

    def command_gripper(self, width_m: float) -> None:
        """The gripper's stroke target, metres (an opening releases what it holds)."""
        self.width_target = float(np.clip(width_m, 0.0, 0.072))
        if self.width_target > self.width + 1e-6:
            self.held = None

    def command_joints(self, q: np.ndarray) -> None:
        """The arm's joint target (6,) radians."""
        self.q_target = np.asarray(q, dtype=float).reshape(6)

    def _note_contacts(self) -> None:
        """Record the entities the arm's links (not the fingers, which touch what they grasp) run into."""
        d = self.data
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            for a, b in ((g1, g2), (g2, g1)):
                if a in self.arm_geoms and b not in self.arm_geoms and a not in self.finger_geoms:
                    self.arm_contacts.add(self.id_to_name.get(int(self.geom_entity[b]), "scene"))

    # --- the camera -------------------------------------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """(3, 3) OpenCV intrinsics of the twin's camera (square pixels, principal point at the centre)."""
        w, h = self.size
        f = (h / 2.0) / np.tan(np.radians(self.fovy) / 2.0)
        return np.array([[f, 0.0, (w - 1) / 2.0], [0.0, f, (h - 1) / 2.0], [0.0, 0.0, 1.0]])

    def render(self, segmentation: bool = False) -> CameraFrame:
        """The ``realsense`` frame now: RGB, depth (metres, NaN beyond the far plane), K, the calibrated pose; with
        ``segmentation`` the instance masks too (PRIVILEGED: for the twin's oracle pointer and tests only)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.size[1], self.size[0])
            _RENDERERS.add(self)
        r = self._renderer
        r.update_scene(self.data, camera="realsense")
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        seg = None
        if segmentation:
            r.enable_segmentation_rendering()
            raw = r.render()
            r.disable_segmentation_rendering()
            ok = (raw[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & (raw[..., 0] >= 0)
            seg = np.where(ok, self.geom_entity[np.clip(raw[..., 0], 0, None)], -1).astype(np.int32)
        depth[(depth <= 0.011) | (depth >= 0.99 * self.model.vis.map.zfar * self.model.stat.extent)] = np.nan
        return CameraFrame(name="realsense", rgb=rgb, depth=np.ascontiguousarray(depth), K=self.K,
                           T_world_camera=self.T_base_camera.copy(), segmentation=seg,
                           id_to_name=dict(self.id_to_name))

    def check(self) -> tuple[bool, str]:
        """The task's success check on the twin's state now (its judge)."""
        return self.task.check(self) if self.task else (False, "no task")

    def close(self) -> None:
        """Release the renderer (its GL context)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        _RENDERERS.discard(self)


class TwinSDK(DryRunSDK):
    """A dry-run SDK whose commands also drive ``twin`` and whose command times are the twin's simulated time."""

    def __init__(self, twin: CellTwin) -> None:
        super().__init__(twin.q_target)
        self.twin = twin

    def _log(self, name: str, args: tuple, **si: Any) -> None:
        self.commands.append({"t": round(self.twin.clock(), 4), "call": name, "args": list(args), **si})

    def JointCtrl(self, *args: int) -> None:  # noqa: N802 - the SDK's names
        super().JointCtrl(*args)
        self.twin.command_joints(mdeg_to_rad(args))

    def GripperCtrl(self, *args: int) -> None:  # noqa: N802
        super().GripperCtrl(*args)
        if int(args[2]) & 0x01:
            self.twin.command_gripper(float(um_to_m(args[0])[0]))


class TwinCamera:
    """The twin's camera as a camera of the real cell (``read`` -> a :class:`~hiwe.types.CameraFrame` without
    segmentation, as the RealSense gives)."""

    name = "realsense"

    def __init__(self, twin: CellTwin) -> None:
        self.twin = twin

    def start(self) -> None:
        """Nothing to start."""

    def read(self) -> CameraFrame:
        """The frame now."""
        return self.twin.render()

    def stop(self) -> None:
        """Nothing to release."""


class TwinOraclePointer:
    """PRIVILEGED pointer for the twin: the oracle's points from the twin's instance masks of the camera frame now
    (the real cell has no masks; named as a ceiling wherever it is used)."""

    name = "oracle (PRIVILEGED, twin masks)"

    def __init__(self, twin: CellTwin, objects: tuple[str, ...], n_points: int = 5) -> None:
        from hiwe.perception.oracle import OraclePointer

        self.twin, self.oracle = twin, OraclePointer(objects, n_points=n_points)

    def point(self, frame: CameraFrame, instruction: str):
        """The oracle's points on the twin's segmentation of the frame now (``frame`` is the same view)."""
        return self.oracle.point(self.twin.render(segmentation=True), instruction)


__all__ = ["CAMERA_FOVY", "CAMERA_SIZE", "CellTwin", "TwinCamera", "TwinOraclePointer", "TwinSDK"]
