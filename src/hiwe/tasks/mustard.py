"""Sort_mustard (Manipulate-Anything's ``put_objects_in_container``, mustard bottle into the red container)."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import mat_to_quat, rot_about
from hiwe.outcome import Evaluation
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import Task, footprint_contains
from hiwe.types import Plan

_X, _Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
#: Container: floor (x, y) and thickness; walls: length, slant width, thickness, flare from the floor (degrees).
FLOOR = (0.25, 0.25, 0.005)
WALL = (0.30, 0.06, 0.005)
FLARE_DEG = 55.0
#: The detector volume (x, y, z) above the floor, metres (the spec's closest MA sibling scene).
DETECTOR = (0.325, 0.325, 0.10)
#: Mustard bottle: body (x, y, z) edge lengths; cap radius and height, metres.
BOTTLE = (0.07, 0.048, 0.13)
CAP = (0.011, 0.012)


class SortMustard(Task):
    """Put the yellow mustard bottle into the red container.

    **Task Description**
        A yellow mustard bottle (graspable, 0.3 kg; a 7 x 4.8 x 13 cm body with a 2.2 cm cap 1.2 cm tall) and a
        static red container stand on the table; the bottle must end up inside the container. The scene is
        unpublished: the container is the spec's closest MA sibling (a 25 x 25 cm floor and four 30 x 6 cm walls
        flared at 55 degrees, so its rim is 5.4 cm high and 32 cm across); the bottle's shape and size are our
        choice (a YCB-like mustard bottle scaled to the Panda's 8 cm opening across its narrow side). MA's
        task code has an empty instruction; the instructions here are ours.

    **Randomizations**
        The task root is drawn uniformly in x 0.29..0.32 m, y -0.03..0.03 m of the robot base frame with yaw
        U(-10, 10) deg. The container sits at (0, +-0.15) and the bottle at (U(0, 0.07), -+0.17) in the root
        frame, the side drawn by the seed, the bottle's yaw U(-180, 180) deg. Our choices: both stay in the front
        camera's view (the container's far rim is then at most 0.51 m from the base; the table is visible up to
        x ~ 0.54 m) and within reach (the bottle at least 0.29 m in front of the base, where tilted top-down
        grasps still reach it), the bottle clear of the container.

    **Success Conditions**
        The bottle's centre lies in the detector volume (32.5 x 32.5 cm around the container's centre in its
        frame, from its floor to 10 cm above it) and nothing grasps the bottle (no finger touches it, no attach
        weld).
    """

    name: ClassVar[str] = "sort_mustard"
    instructions: ClassVar[tuple[str, ...]] = (
        "put the mustard bottle in the container",
        "pick up the yellow mustard bottle and place it in the red container",
        "sort the mustard into the container",
        "drop the mustard bottle into the red container",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("mustard bottle", "container")

    def build(self, builder: WorldBuilder) -> None:
        box = mujoco.mjtGeom.mjGEOM_BOX
        red = [0.85, 0.1, 0.1, 1.0]
        cont = builder.add_body("container", pos=[0.4, 0.15, 0.0], mocap=True)
        cont.add_geom(name="obj/container/floor", type=box, size=[FLOOR[0] / 2, FLOOR[1] / 2, FLOOR[2] / 2],
                      pos=[0, 0, FLOOR[2] / 2], rgba=red)
        a = np.deg2rad(FLARE_DEG)
        for k in range(4):
            Rk = rot_about(_Z, k * np.pi / 2)
            # wall frame before the turn: x along the +y edge, y up the slant (outwards), z its normal
            R = Rk @ rot_about(_X, a)
            c = Rk @ np.array([0.0, FLOOR[1] / 2 + WALL[1] / 2 * np.cos(a), FLOOR[2] + WALL[1] / 2 * np.sin(a)])
            cont.add_geom(name=f"obj/container/wall{k}", type=box, size=[WALL[0] / 2, WALL[1] / 2, WALL[2] / 2],
                          pos=c.tolist(), quat=mat_to_quat(R).tolist(), rgba=red)
        bottle = builder.add_body("mustard bottle", pos=[0.4, -0.15, 0.0])
        bottle.add_freejoint(name="obj/mustard bottle/free")
        bottle.add_geom(name="obj/mustard bottle/body", type=box, size=[s / 2 for s in BOTTLE],
                        pos=[0, 0, BOTTLE[2] / 2], rgba=[0.95, 0.8, 0.05, 1.0], mass=0.28, condim=4,
                        friction=[1.0, 0.005, 0.0001])
        bottle.add_geom(name="obj/mustard bottle/cap", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                        size=[CAP[0], CAP[1] / 2, 0], pos=[0, 0, BOTTLE[2] + CAP[1] / 2],
                        rgba=[0.9, 0.7, 0.0, 1.0], mass=0.02, condim=4, friction=[1.0, 0.005, 0.0001])
        builder.set_graspable("mustard bottle")

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        root = np.array([rng.uniform(0.29, 0.32), rng.uniform(-0.03, 0.03), 0.0])
        yaw = rng.uniform(*np.deg2rad((-10.0, 10.0)))
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        R = rot_about(_Z, yaw)
        self.place(world, "container", root + R @ np.array([0.0, side * 0.15, 0.0]), yaw)
        bottle = root + R @ np.array([rng.uniform(0.0, 0.07), -side * 0.17, 0.0005])
        self.place(world, "mustard bottle", bottle, rng.uniform(-np.pi, np.pi))
        self.settle(world)

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp across the true bottle's narrow side 1.2 cm below its shoulder (the palm
        clears the cap), lift, carry over the container's centre, release with the bottom 1.5 cm above its floor."""
        p, R = self.pose_of(world, "mustard bottle")
        c = R[:, 1]  # across the narrow side
        yaw = (float(np.rad2deg(np.arctan2(c[0], c[1]))) + 90.0) % 180.0 - 90.0
        below = BOTTLE[2] - 0.012  # TCP height above the bottle's bottom
        g = p + np.array([0.0, 0.0, below])
        t, _ = self.pose_of(world, "container")
        release = t[2] + FLOOR[2] + 0.015 + below
        carry = 0.25
        return self.plan_from_lines(self.pick_lines(g, yaw, g[2] + 0.10, carry)
                                    + self.place_lines(t, carry, release, release + 0.10))

    def evaluate(self, world: World) -> Evaluation:
        p, R = self.pose_of(world, "mustard bottle")
        centre = p + R @ np.array([0.0, 0.0, BOTTLE[2] / 2])
        t, Rt = self.pose_of(world, "container")
        inside = footprint_contains(t, Rt, (DETECTOR[0] / 2, DETECTOR[1] / 2), centre)
        h = float(centre[2] - t[2] - FLOOR[2])
        return Evaluation.judge([
            ("over_container", inside, f"bottle centre {np.linalg.norm(centre[:2] - t[:2]) * 100:.1f} cm from the "
             "container's centre, outside it"),
            # the height is only worth saying for a bottle over the container
            ("in_detector", 0.0 <= h <= DETECTOR[2],
             f"bottle centre {h * 100:.1f} cm above the container's floor (detector: 0..10 cm)" if inside else ""),
            self.released_check(world, "mustard bottle", "bottle"),
        ])
