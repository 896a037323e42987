"""Open_jar (Manipulate-Anything's ``open_jar``): lift the free lid off a coloured jar."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.articulated import in_front_view, robot_clearance
from hiwe.tasks.base import Task
from hiwe.tasks.colors import COLORS, rgba
from hiwe.types import Plan

#: Jar body radius and height, neck radius and top, metres (RLBench: ~9.1 cm across, 10.6 cm tall).
JAR_RADIUS, JAR_BODY_TOP = 0.0455, 0.096
NECK_RADIUS, NECK_TOP = 0.035, 0.106
#: Lid radius and half height (RLBench: ~7.4 cm across, 2.1 cm tall, z 0.106..0.127), mass (unknown: our 40 g).
LID_RADIUS, LID_HALF, LID_MASS = 0.037, 0.0105, 0.04
LID_RGBA = (0.78, 0.78, 0.74, 1.0)
_COLOR_NAMES = tuple(COLORS)


class OpenJar(Task):
    """Open the jar: lift its lid off.

    **Task Description**
        A static jar (body 9.1 cm across, 9.6 cm tall, under a 7 cm neck up to z 0.106 m) wears a free lid
        (7.4 cm across, 2.1 cm tall, 40 g: the mass is our choice, RLBench does not state one; graspable). As in
        Manipulate-Anything there is a single jar and no thread: the "unscrewing" is cosmetic and the lid comes
        off as soon as it is lifted. The jar is painted in the episode's colour, which the instruction names; the
        lid is always light grey (our choice).

    **Randomizations**
        Jar colour: one of RLBench's 20 colours. Jar xy uniform in x 0.30..0.45 m, y -0.15..0.15 m of the robot
        base frame (our choice inside RLBench's 0.333 x 0.373 m spawn plane moved into the front camera's view
        and the Panda's reach), yaw U(-108, 108) deg (the spec's +-0.6 pi; the jar is round, so only the colour
        seam, none here, would show it); a draw that would bring the jar within 3 cm of the robot or let the lid
        leave the front image is redrawn. The instruction variant is drawn by the seed.

    **Success Conditions**
        The lid's centre is at least 1.5 cm above its seated height (MA: the lid is no longer detected in a 12 cm
        tall box on the table).
    """

    name: ClassVar[str] = "open_jar"
    instructions: ClassVar[tuple[str, ...]] = (
        "open the {color} jar",
        "unscrew the {color} jar",
        "grasp the lid of the {color} jar, unscrew it anti-clockwise until it is removed from the jar, and leave "
        "it on the table top",
        "remove the lid from the {color} jam jar and set it down on the table",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("jar lid", "jar")
    LIFT: ClassVar[float] = 0.015
    X_RANGE: ClassVar[tuple[float, float]] = (0.30, 0.45)
    Y_RANGE: ClassVar[tuple[float, float]] = (-0.15, 0.15)

    def __init__(self) -> None:
        self.color = "red"
        self._z0 = 0.0

    def build(self, builder: WorldBuilder) -> None:
        jar = builder.add_body("jar", pos=[0.4, 0.0, 0.0], mocap=True)
        jar.add_geom(name="obj/jar/body", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[JAR_RADIUS, JAR_BODY_TOP / 2, 0],
                     pos=[0, 0, JAR_BODY_TOP / 2], rgba=list(rgba("red")))
        neck_half = (NECK_TOP - JAR_BODY_TOP) / 2
        jar.add_geom(name="obj/jar/neck", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[NECK_RADIUS, neck_half, 0],
                     pos=[0, 0, JAR_BODY_TOP + neck_half], rgba=list(rgba("red")))
        lid = builder.add_body("jar lid", pos=[0.4, 0.0, NECK_TOP + LID_HALF])
        lid.add_freejoint(name="obj/jar lid/free")
        lid.add_geom(name="obj/jar lid/geom", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[LID_RADIUS, LID_HALF, 0],
                     rgba=list(LID_RGBA), mass=LID_MASS, friction=[1.0, 0.005, 0.0001], condim=4)
        builder.set_graspable("jar lid")

    def sample_instruction(self, rng: np.random.Generator) -> str:
        self.color = _COLOR_NAMES[int(rng.integers(len(_COLOR_NAMES)))]
        return super().sample_instruction(rng).format(color=self.color)

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        m = world.model
        for g in ("obj/jar/body", "obj/jar/neck"):
            m.geom_rgba[m.geom(g).id] = rgba(self.color)
        for _ in range(1000):
            p = np.array([rng.uniform(*self.X_RANGE), rng.uniform(*self.Y_RANGE), 0.0])
            yaw = rng.uniform(-0.6 * np.pi, 0.6 * np.pi)
            self.place(world, "jar", p, yaw)
            self.place(world, "jar lid", p + np.array([0, 0, NECK_TOP + LID_HALF + 0.0005]), yaw)
            top = [p + np.array([dx, dy, NECK_TOP + 2 * LID_HALF]) for dx in (-LID_RADIUS, LID_RADIUS)
                   for dy in (-LID_RADIUS, LID_RADIUS)]
            foot = [p + np.array([dx, dy, 0.0]) for dx in (-JAR_RADIUS, JAR_RADIUS) for dy in (-JAR_RADIUS, JAR_RADIUS)]
            if robot_clearance(world, ("jar", "jar lid")) >= 0.03 and in_front_view(world, np.array(top + foot)):
                break
        self.settle(world)
        self._z0 = float(self.pose_of(world, "jar lid")[0][2])

    def evaluate(self, world: World) -> Evaluation:
        return self.lifted_evaluation(world, "jar lid", self._z0, self.LIFT, "jar lid", verb="raised", digits=1)

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp of the true lid at its mid-height, a cosmetic 90-degree anticlockwise twist,
        lift 6.5 cm (RLBench's demo)."""
        p, _ = self.pose_of(world, "jar lid")
        return self.plan_from_lines([
            "open",
            move_line(p + np.array([0, 0, 0.10]), approach="down", yaw=0.0, note="0.1 m above the lid"),
            move_line(p, approach="down", yaw=0.0, linear=True, grasp="jar lid"),
            "close",
            move_line(p, approach="down", yaw=-45.0, linear=True, note="unscrew (anticlockwise from above)"),
            move_line(p, approach="down", yaw=-90.0, linear=True),
            move_line(p + np.array([0, 0, 0.065]), linear=True, note="lift the lid off"),
        ])
