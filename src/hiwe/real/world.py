"""The sensor-only world model on the real cell: the Piper's own model removes the arm from the camera's depth cloud,
the table plane is fitted, and what is left besides the pointed objects becomes the planner's obstacle points.

It is :class:`hiwe.world.model.SensorWorldModel` (the simulation's default world) with the Piper's robot model
(:class:`PiperRobotModel`: the twin's arm and gripper alone, from the same DH table) in place of the Panda's. It
reads what a real robot has: the frame's RGB-D, K and calibrated pose, the arm's measured joints and gripper
opening; no masks. Frames: the arm's base frame, metres.
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np

from hiwe.real.kinematics import PiperKinematics
from hiwe.real.twin_model import piper_xml
from hiwe.types import ObjectPoints2D, Observation, SceneDescription, Workspace

#: Cloud points at most this high above the fitted table plane are the table, not obstacles of the arm's links, m.
TABLE_CLEARANCE = 0.01


class PiperRobotModel:
    """The Piper alone (no table, no scene), posed at its measured state, for the self-filter.

    Attributes:
        model, data: the robot-only MuJoCo model and its state.
        arm_qpos: (6,) qpos addresses of the joints; ``finger_qpos`` (2,) of the fingers.
    """

    def __init__(self, kinematics: PiperKinematics | None = None) -> None:
        kin = kinematics or PiperKinematics()
        self.model = mujoco.MjModel.from_xml_string(
            f'<mujoco model="piper"><compiler angle="radian" autolimits="true"/><worldbody>{piper_xml(kin)}'
            "</worldbody></mujoco>")
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.arm_qpos = np.array([m.joint(f"joint{i}").qposadr[0] for i in range(1, 7)])
        self.finger_qpos = np.array([m.joint(f"finger_joint_{s}").qposadr[0] for s in "lr"])
        mujoco.mj_kinematics(m, self.data)

    def set_state(self, q: np.ndarray, finger_width: float | None = None) -> None:
        """Pose the model: ``q`` (6,) joints, radians; ``finger_width`` the opening, metres (None: unchanged)."""
        self.data.qpos[self.arm_qpos] = np.asarray(q, dtype=float).reshape(6)
        if finger_width is not None:
            self.data.qpos[self.finger_qpos] = float(finger_width) / 2.0
        mujoco.mj_kinematics(self.model, self.data)


class RealWorld:
    """The sensor world of the real cell (see the module docstring).

    Args:
        config: the world model's options (the simulation's ``--world.*``; ``obstacle_points`` per cluster).
        kinematics: the arm's model.
    """

    def __init__(self, config=None, kinematics: PiperKinematics | None = None) -> None:
        from hiwe.world.config import WorldModelConfig
        from hiwe.world.model import SensorWorldModel

        self.config = config or WorldModelConfig()
        self.model = SensorWorldModel(self.config, robot_model=PiperRobotModel(kinematics))
        self.cloud = None  # the arm-free fused cloud of the last describe (HGM's cloud)
        self.obstacles = np.zeros((0, 3))  # the arm-free cloud above the table (the paths' collision check)
        self.objects: dict[str, np.ndarray] = {}  # each pointed object's part of it (what a close can hold)
        self.plane = None  # the fitted table plane of the last describe

    def describe(self, obs: Observation, pointed: ObjectPoints2D, box: Workspace, seed: int = 0
                 ) -> SceneDescription:
        """The planner's scene: the pointed objects lifted, and the obstacle points the world model found (its
        arm-free cloud is kept as :attr:`cloud`; its points more than :data:`TABLE_CLEARANCE` above the table, the
        pointed objects included, as :attr:`obstacles`: the arm's links must avoid them all).

        Raises:
            LiftingError: an object has no valid depth under its points.
            PlaneNotFoundError: no table plane in the arm-free cloud.
        """
        from hiwe.geometry.lifting import lift_scene

        scene = lift_scene(obs, pointed, box, obstacles=False)
        perceived = self.model.build(obs, {o.name: o.points for o in scene.objects}, np.random.default_rng(seed))
        self.cloud = perceived.cloud
        pts = perceived.cloud.points
        self.obstacles = pts[perceived.plane.height(pts) > TABLE_CLEARANCE]
        self.plane = perceived.plane
        self.objects = {name: c.points[perceived.plane.height(c.points) > TABLE_CLEARANCE]
                        for name, c in perceived.scene.objects.items()}
        return replace(scene, obstacles=perceived.obstacle_points(self.config.obstacle_points))

    def path_checker(self, kinematics: PiperKinematics | None = None, clearance: float = 0.01, *,
                     closing_axis: str = "x", open_width: float = 0.07, close_width: float = 0.0):
        """A :class:`~hiwe.real.collision.PathChecker` of the arm's paths against the last :attr:`obstacles`, with
        the Piper's gripper, the pointed objects (:attr:`objects`) it can take hold of and the table plane;
        ``closing_axis`` and the widths as the motion config's."""
        from hiwe.real.collision import PathChecker

        return PathChecker(self.obstacles, kinematics, clearance, objects=self.objects, closing_axis=closing_axis,
                           open_width=open_width, close_width=close_width,
                           table_height=None if self.plane is None else self.plane.height)

    def close(self) -> None:
        """Release the self-filter's renderers."""
        self.model.close()


__all__ = ["TABLE_CLEARANCE", "PiperRobotModel", "RealWorld"]
