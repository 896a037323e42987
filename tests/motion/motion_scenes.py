"""Scenes for the motion tests: the bare table, a wall between two top-down poses, a free block."""

from __future__ import annotations

import mujoco

from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.sim.world import World, WorldBuilder

#: The wall: a 30 x 2 x 30 cm box standing on the table at x = 0.45, between the two poses below.
WALL_CENTER = (0.45, 0.0, 0.15)
WALL_HALF = (0.15, 0.01, 0.15)
#: Top-down TCP poses 10 cm above the table, on either side of the wall.
POSE_A = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, -0.2, 0.10])
POSE_B = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, 0.2, 0.10])
BLOCK_POS = (0.35, 0.05, 0.025)


def finish(world: World) -> World:
    """The world as built (sim/world.py uses the implicitfast integrator, under which the arm comes to rest)."""
    assert world.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return world


def build_world(*, wall: bool = False, block: bool = False) -> World:
    """The table world, optionally with the wall (entity ``wall``) and a free 5 cm cube (entity ``block``)."""
    b = WorldBuilder()
    if wall:
        body = b.add_body("wall", pos=list(WALL_CENTER))
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(WALL_HALF), rgba=[0.5, 0.5, 0.8, 1])
    if block:
        body = b.add_body("block", pos=list(BLOCK_POS))
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025] * 3, rgba=[1, 0, 0, 1], mass=0.125)
    return finish(b.build())
