"""Pickup_cup (Manipulate-Anything's variant of RLBench ``pick_up_cup``: the red cup, a green distractor)."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import mat_to_quat, rot_about
from hiwe.outcome import Evaluation
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import Task
from hiwe.tasks.colors import rgba
from hiwe.types import Plan

_Y, _Z = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
#: Cup: outer radius at the rim and at the bottom, height, wall and floor thickness, metres; wall segments.
R_TOP, R_BOTTOM, HEIGHT = 0.047, 0.033, 0.14
WALL, FLOOR = 0.004, 0.006
SEGMENTS = 16
MASS = 0.053
#: The rim pinch: TCP this far below the rim (the palm stays 7 mm above it).
PINCH_DEPTH = 0.02


def add_cup(builder: WorldBuilder, name: str, color: tuple[float, float, float, float]) -> None:
    """A tapered, open cup as one free body: a floor disc and ``SEGMENTS`` slanted wall slabs (MuJoCo primitives
    only). Its frame is at the bottom centre, z along the axis."""
    body = builder.add_body(name, pos=[0.4, 0.0, 0.0])
    body.add_freejoint(name=f"obj/{name}/free")
    beta = np.arctan2(R_TOP - R_BOTTOM, HEIGHT)
    slant = float(np.hypot(HEIGHT, R_TOP - R_BOTTOM))
    width = 2 * R_TOP * np.tan(np.pi / SEGMENTS) * 1.02
    r_mid = (R_TOP + R_BOTTOM) / 2 - WALL / 2 * np.cos(beta)
    seg_mass = (MASS * 0.7) / SEGMENTS
    for i in range(SEGMENTS):
        phi = 2 * np.pi * i / SEGMENTS
        R = rot_about(_Z, phi) @ rot_about(_Y, beta)  # slab normal radial, its long axis up the slant
        c = np.array([r_mid * np.cos(phi), r_mid * np.sin(phi), HEIGHT / 2 + 0.0003])
        body.add_geom(name=f"obj/{name}/wall{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[WALL / 2, width / 2, slant / 2], pos=c.tolist(), quat=mat_to_quat(R).tolist(),
                      rgba=list(color), mass=seg_mass, condim=4, friction=[1.0, 0.005, 0.0001])
    body.add_geom(name=f"obj/{name}/floor", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[R_BOTTOM - WALL, FLOOR / 2, 0], pos=[0, 0, FLOOR / 2 + 0.0003], rgba=list(color),
                  mass=MASS * 0.3, condim=4, friction=[1.0, 0.005, 0.0001])


class PickupCup(Task):
    """Pick up the red cup.

    **Task Description**
        Two tapered cups (9.4 cm across the rim, 6.6 cm at the bottom, 14 cm tall, 4 mm walls, 53 g, graspable)
        stand upright on the table: the red target and a green distractor (MA always uses these colours). The
        robot must grasp the red cup and lift it. Cups are built from a floor disc and 16 slanted wall slabs.

    **Randomizations**
        Cup centres uniform in x 0.28..0.45 m, y -0.18..0.18 m of the robot base frame, at least 0.12 m apart,
        yaw U(-180, 180) deg. Our choices: the region is the part of RLBench's 0.4 x 0.6 m plane that the front
        camera sees and a top-down rim grasp reaches; the distance is RLBench's 0.1 m min_distance grown by 2 cm
        so that a finger fits between the cups. The instruction variant is drawn by the seed.

    **Success Conditions**
        The red cup is lifted off its start spot (its bottom at least 5 cm above its initial height; RLBench
        checks that it left a sensor at its start, whose size is unpublished: 5 cm is our choice) and it is
        grasped (touching both fingers, or welded in attach mode).
    """

    name: ClassVar[str] = "pickup_cup"
    instructions: ClassVar[tuple[str, ...]] = (
        "pick up the red cup",
        "grasp the red cup and lift it",
        "lift the red cup",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("red cup",)
    LIFT = 0.05
    MIN_DISTANCE = 0.12

    def build(self, builder: WorldBuilder) -> None:
        add_cup(builder, "red cup", rgba("red"))
        add_cup(builder, "green cup", rgba("green"))
        builder.set_graspable("red cup")
        builder.set_graspable("green cup")

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        xy = self.sample_positions(rng, 2, (0.28, -0.18), (0.45, 0.18), self.MIN_DISTANCE)
        for name, p in zip(("red cup", "green cup"), xy):
            self.place(world, name, np.array([p[0], p[1], 0.0]), rng.uniform(-np.pi, np.pi))
        self.settle(world)
        self._z0 = float(self.pose_of(world, "red cup")[0][2])

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: pinch the true red cup's rim (one finger inside, one outside, closing radially) 2 cm below
        the rim, on the side facing the robot's base unless the green cup is in the way, then lift 0.15 m."""
        c, _ = self.pose_of(world, "red cup")
        other, _ = self.pose_of(world, "green cup")
        base = -c[:2] / np.linalg.norm(c[:2])
        best = None
        for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6):
            a = np.deg2rad(30.0 * k)
            d = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ base
            outer = c[:2] + d * (R_TOP + 0.04)  # the outer finger and the hand's far end
            if np.linalg.norm(outer - other[:2]) >= R_TOP + 0.03:
                best = d
                break
        d = base if best is None else best
        r = R_TOP - WALL / 2 - PINCH_DEPTH * (R_TOP - R_BOTTOM) / HEIGHT
        g = np.array([c[0] + d[0] * r, c[1] + d[1] * r, c[2] + HEIGHT - PINCH_DEPTH])
        yaw = (float(np.rad2deg(np.arctan2(d[0], d[1]))) + 90.0) % 180.0 - 90.0
        return self.plan_from_lines(self.pick_lines(g, yaw, g[2] + 0.07, g[2] + 0.15))

    def _grasped(self, world: World) -> bool:
        if world.attached == "red cup":
            return True
        m, d = world.model, world.data
        cup = int(world.entity_ids["red cup"])
        sides = set()
        for c in d.contact[: d.ncon]:
            for g1, g2 in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if world.geom_entity[g2] == cup and world.geom_entity[g1] == 1:
                    body = m.body(int(m.geom_bodyid[g1])).name
                    if "finger" in body:
                        sides.add("left" if body.endswith(("leftfinger", "joint1_tip")) else "right")
        return sides == {"left", "right"}

    def evaluate(self, world: World) -> Evaluation:
        lifted_check, lifted = self.lift_check(world, "red cup", self._z0, self.LIFT, "red cup")
        grasped = self._grasped(world)
        return Evaluation.judge([lifted_check, ("grasped", grasped, "red cup not grasped")],
                                lifted_m=lifted, grasped=grasped)
