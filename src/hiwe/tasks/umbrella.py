"""Take_umbrella (RLBench ``take_umbrella_out_of_umbrella_stand``)."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import rot_about
from hiwe.outcome import Evaluation
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import Task
from hiwe.types import Plan

_Z = np.array([0.0, 0.0, 1.0])
#: Stand: outer size (x, y, z), wall and floor thickness, metres.
STAND = (0.10, 0.10, 0.20)
STAND_WALL = 0.006
STAND_FLOOR = 0.01
#: Umbrella parts along its axis from its bottom (z = 0 on the stand's floor): (radius, z from, z to), metres.
CANOPY = (0.024, 0.0, 0.185)
SHAFT = (0.005, 0.185, 0.195)
HANDLE = (0.013, 0.195, 0.265)
#: Where the umbrella stands, root frame (the spec's stand position).
STAND_XY = (0.051, -0.099)


class TakeUmbrella(Task):
    """Take the umbrella out of the umbrella stand.

    **Task Description**
        A static, open-topped square umbrella stand (10 x 10 x 20 cm, 6 mm walls, 1 cm floor, grey) holds a
        closed umbrella standing upright (graspable, 0.28 kg): a navy canopy (cylinder, 4.8 cm across, 18.5 cm), a
        short shaft and a straight brown handle (2.6 cm across, 7 cm long) whose top is 26.5 cm above the stand's
        floor, so that the handle and the shaft stand above the stand's rim (the canopy is hidden inside). The
        robot must grasp the handle from above and lift the umbrella up and out of the stand. The spec gives
        the umbrella as "~5 x 5 x 25 cm"; the part shapes and masses are our choice.

    **Randomizations**
        The task root is drawn uniformly in x 0.32..0.38 m, y -0.05..0.05 m of the robot base frame with yaw
        U(-180, 180) deg (the spec's +-180); the stand sits at (0.051, -0.099) in the root frame with the root's
        yaw, the umbrella upright in its centre. A draw whose stand centre falls outside x 0.29..0.45 m or
        |y| > 0.15 m is redrawn (as RLBench redraws placements that collide) so that the top-down grasp of the
        handle, 0.25 m above the table, and the lift above it stay within the Panda's reach (our choice). The
        instruction variant is drawn by the seed.

    **Success Conditions**
        The umbrella has been lifted at least 10 cm (the spec's ">= ~10 cm"; clearing the stand's rim needs about
        20 cm). Height is measured at the umbrella's bottom, relative to its resting height at reset.
    """

    name: ClassVar[str] = "take_umbrella"
    instructions: ClassVar[tuple[str, ...]] = (
        "take umbrella out of umbrella stand",
        "grasping the umbrella by its handle, lift it up and out of the stand",
        "remove the umbrella from the stand",
        "retrieve the umbrella from the stand",
        "get the umbrella",
        "lift the umbrella out of the stand",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("umbrella", "umbrella stand")
    LIFT = 0.10
    STAND_X_RANGE = (0.29, 0.45)
    STAND_MAX_ABS_Y = 0.15

    def build(self, builder: WorldBuilder) -> None:
        box = mujoco.mjtGeom.mjGEOM_BOX
        cyl = mujoco.mjtGeom.mjGEOM_CYLINDER
        stand = builder.add_body("umbrella stand", pos=[0.4, 0.0, 0.0], mocap=True)
        grey = [0.45, 0.47, 0.5, 1.0]
        sx, sy, sz = (s / 2 for s in STAND)
        t = STAND_WALL / 2
        stand.add_geom(name="obj/umbrella stand/floor", type=box, size=[sx, sy, STAND_FLOOR / 2],
                       pos=[0, 0, STAND_FLOOR / 2], rgba=grey)
        for k, (x, y, hx, hy) in enumerate([(sx - t, 0, t, sy), (-sx + t, 0, t, sy),
                                            (0, sy - t, sx - 2 * t, t), (0, -sy + t, sx - 2 * t, t)]):
            stand.add_geom(name=f"obj/umbrella stand/wall{k}", type=box, size=[hx, hy, sz], pos=[x, y, sz],
                           rgba=grey)
        umb = builder.add_body("umbrella", pos=[0.4, 0.0, STAND_FLOOR])
        umb.add_freejoint(name="obj/umbrella/free")
        for part, (r, z0, z1), mass, rgba in (
            ("canopy", CANOPY, 0.22, [0.05, 0.08, 0.45, 1.0]),
            ("shaft", SHAFT, 0.01, [0.6, 0.6, 0.6, 1.0]),
            ("handle", HANDLE, 0.05, [0.45, 0.25, 0.1, 1.0]),
        ):
            umb.add_geom(name=f"obj/umbrella/{part}", type=cyl, size=[r, (z1 - z0) / 2, 0],
                         pos=[0, 0, (z0 + z1) / 2], rgba=rgba, mass=mass, condim=4,
                         friction=[1.0, 0.005, 0.0001])
        builder.set_graspable("umbrella")

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        for _ in range(1000):
            root = np.array([rng.uniform(0.32, 0.38), rng.uniform(-0.05, 0.05), 0.0])
            yaw = rng.uniform(-np.pi, np.pi)
            stand = root + rot_about(_Z, yaw) @ np.array([*STAND_XY, 0.0])
            if self.STAND_X_RANGE[0] <= stand[0] <= self.STAND_X_RANGE[1] and abs(stand[1]) <= self.STAND_MAX_ABS_Y:
                break
        self.place(world, "umbrella stand", stand, yaw)
        self.place(world, "umbrella", stand + np.array([0.0, 0.0, STAND_FLOOR + 0.0005]), rng.uniform(-np.pi, np.pi))
        self.settle(world)
        self._z0 = float(self.pose_of(world, "umbrella")[0][2])

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp of the true handle 2.2 cm below its top (the palm clears it), then a lift of
        0.22 m (the umbrella's bottom rises above the stand's rim), as the spec's demo."""
        p, R = self.pose_of(world, "umbrella")
        top = p + R @ np.array([0.0, 0.0, HANDLE[2]])
        g = top - R[:, 2] * 0.022
        return self.plan_from_lines(self.pick_lines(g, 0.0, top[2] + 0.06, g[2] + 0.22))

    def evaluate(self, world: World) -> Evaluation:
        return self.lifted_evaluation(world, "umbrella", self._z0, self.LIFT, "umbrella")
