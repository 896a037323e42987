"""The sensor-only collision world of a plan's motions (:class:`~hiwe.motion.plan_executor.MotionScene`).

Each motion is checked by a :class:`~hiwe.world.checker.PerceivedChecker` against the occupancy of the latest
:class:`~hiwe.world.model.PerceivedWorld`, from the arm's measured joint state and finger width, with the robot's own
model for kinematics and self-collision. Linear motions (grasp approaches, pushes, presses, lid sweeps) let the
gripper touch the pointed objects' voxels. When the gripper closes after a grasp waypoint, the grasped object's
perceived points are attached to the hand (MoveIt's attach: its voxels leave the grid and move with the hand);
when it opens, the object is released and the scene is observed again (the arm has changed it), the objects
re-grown from where they were seen last.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from hiwe.world.checker import AttachedObject, PerceivedChecker
from hiwe.world.model import PerceivedWorld
from hiwe.world.occupancy import OccupancyGrid
from hiwe.world.robot_model import RobotModel

#: points of the cloud this close to a pointed object join its label in the collision world (what it rests on or is
#: part of, and its own points the segmentation missed), so that the gripper's contact moves may touch them; metres.
#: The planner's obstacles are not changed.
ASSEMBLY = 0.025


class PerceivedScene:
    """The motion scene of one episode in the sensor-only world.

    Args:
        perceived: the world model the plan was made in.
        robot: the robot's own model.
        voxel: occupancy voxel edge, metres; ``margin`` extra clearance, metres.
        reobserve: called after the gripper opens with the previous world model and the released object's points
            where the hand left it (name -> (M, 3) world frame): the world model of a new observation (None: keep
            the old one).
    """

    def __init__(self, perceived: PerceivedWorld, robot: RobotModel, *, voxel: float, margin: float,
                 reobserve: Callable[[PerceivedWorld, dict], PerceivedWorld] | None = None,
                 min_points: int = 1) -> None:
        self.robot, self.voxel, self.margin, self.reobserve = robot, voxel, margin, reobserve
        self.min_points = min_points
        self.attached: AttachedObject | None = None
        self.observations = 1
        self._use(perceived)

    def _use(self, perceived: PerceivedWorld) -> None:
        self.perceived = perceived
        objects = {n: c.points for n, c in perceived.scene.objects.items() if len(c)}
        cloud = perceived.cloud.points
        if objects and len(cloud):  # what an object rests on or is part of (a lamp's base under its button), and
            # the object's own surface points its segmentation left out (a button's sides, a block's edges)
            objects = {n: np.concatenate([p, cloud[cKDTree(p).query(cloud, distance_upper_bound=ASSEMBLY)[0]
                                                   < ASSEMBLY]]) for n, p in objects.items()}
        self.grid = OccupancyGrid(perceived.cloud.points, perceived.plane, objects=objects, voxel=self.voxel,
                                  min_points=self.min_points)

    def kinematics(self, world: object) -> mujoco.MjModel:
        """The robot's own model (robot joints and TCP site; nothing of the scene)."""
        return self.robot.model

    def robot_spec(self, world: object):
        """The robot's own model's names (:attr:`RobotModel.robot`)."""
        return self.robot.robot

    def checker(self, world, *, linear: bool) -> PerceivedChecker:
        """A checker from the arm's measured state (``world.q``, ``world.finger_width()``: joint encoders)."""
        ignore = [n for n in self.grid.names if self.attached is None or n != self.attached.label] if linear else ()
        return PerceivedChecker(self.grid, self.robot, world.q, world.finger_width(), margin=self.margin,
                                ignore_objects=ignore, attached=self.attached)

    def gripper_moved(self, world, opened: bool, grasped: str | None) -> None:
        """Attach the grasped object on close; on open release it and observe again."""
        if not opened:
            if grasped is not None and grasped in self.grid.names and self.attached is None:
                snap = PerceivedChecker(self.grid, self.robot, world.q, world.finger_width(), margin=self.margin)
                self.attached = snap.attach(grasped)
            return
        moved = {}
        if self.attached is not None:  # where the carried object is now: its hand-frame points at the arm's q
            self.robot.set_state(world.q, world.finger_width())
            moved[self.attached.label] = self.robot.carried_points(self.attached.points)
        self.attached = None
        if self.reobserve is not None:
            self._use(self.reobserve(self.perceived, moved))
            self.observations += 1
