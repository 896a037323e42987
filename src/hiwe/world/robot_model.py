"""The robot's own model: a robot-only MuJoCo model of the Panda (arm, hand, fingers), as a real robot knows its
body from its description files, posed at its *measured* joint state.

It holds nothing of the scene: no table, no objects, no simulator state. The sensor-only world model uses it to
remove the robot from the depth cloud (where its body is), to check the arm against the perceived scene and against
itself, and to carry a grasped object with the hand.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hiwe.sim.robot import PANDA, RobotSpec
from hiwe.sim.world import add_panda


class RobotModel:
    """A robot-only copy of the Panda model, posed by :meth:`set_state`.

    Args:
        robot: the robot's joint, site and body names (:data:`hiwe.sim.robot.PANDA`).

    Attributes:
        model, data: the robot-only MuJoCo model and its state (world frame = robot base frame, metres).
        robot: the names.
        arm_qpos: (7,) qpos addresses of the arm joints; ``finger_qpos`` (2,) of the two finger joints.
        collision_geoms: ids of the robot's collision geoms (those with contype or conaffinity set).
        joint_limits: (7, 2) arm joint ranges, radians.
    """

    def __init__(self, robot: RobotSpec = PANDA) -> None:
        spec = mujoco.MjSpec()
        add_panda(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.robot = robot
        m = self.model
        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in robot.arm_joints])
        self.finger_qpos = np.array([m.joint(j).qposadr[0] for j in robot.finger_joints])
        self.joint_limits = np.array([m.jnt_range[m.joint(j).id] for j in robot.arm_joints])
        self.collision_geoms = np.flatnonzero((m.geom_contype != 0) | (m.geom_conaffinity != 0))
        self.hand_body = m.body(robot.hand_body).id
        self.tcp_site = m.site(robot.tcp_site).id
        mujoco.mj_kinematics(m, self.data)

    def set_state(self, q: np.ndarray, finger_width: float | None = None) -> None:
        """Pose the model: ``q`` (7,) arm joint angles, radians; ``finger_width`` the opening between the fingers,
        metres (each finger moves half of it; None leaves the fingers where they are). Runs forward kinematics."""
        self.data.qpos[self.arm_qpos] = np.asarray(q, dtype=float).reshape(7)
        if finger_width is not None:
            w = float(finger_width) / 2.0
            self.data.qpos[self.finger_qpos] = [w, -w]
        mujoco.mj_kinematics(self.model, self.data)

    def hand_pose(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """(4, 4) pose of the hand body in the world frame (robot base frame) in ``data`` (default: this model's
        own, after :meth:`set_state`; a checker passes its private copy)."""
        d = self.data if data is None else data
        T = np.eye(4)
        T[:3, :3] = d.xmat[self.hand_body].reshape(3, 3)
        T[:3, 3] = d.xpos[self.hand_body]
        return T

    def carried_points(self, local: np.ndarray, data: mujoco.MjData | None = None) -> np.ndarray:
        """(M, 3) world positions of points ``local`` (M, 3) held in the hand frame, at the pose in ``data``."""
        T = self.hand_pose(data)
        return local @ T[:3, :3].T + T[:3, 3]
