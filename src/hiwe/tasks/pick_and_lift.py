"""Pick_&_lift (Manipulate-Anything's variant of RLBench ``pick_and_lift``)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from hiwe.outcome import Evaluation
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import BoxObject, Task
from hiwe.tasks.colors import rgba
from hiwe.types import Plan

_DISTRACTOR_COLORS = ("lime", "blue", "yellow", "cyan", "magenta", "orange", "purple", "teal", "azure", "white")


class PickAndLift(Task):
    """Pick up the red block and lift it.

    **Task Description**
        Three 5 cm cubes (0.125 kg) stand on the table: the red target and two distractors. The robot must grasp
        the red block and lift it. As in Manipulate-Anything, the target is always red and the instruction's
        "to the target" names no object (their success is "lifted off the table").

    **Randomizations**
        Cube xy uniform in x 0.25..0.50 m, y -0.20..0.20 m (robot base frame), centres >= 0.10 m apart (RLBench's
        min_distance); yaw U(-180, 180) deg; the two distractor colours drawn from ten non-red RLBench colours.
        The region is the part of RLBench's 0.43 x 0.565 m spawn plane that the front camera sees (the table is
        visible up to x ~ 0.54 m) and a top-down Panda grasp reaches (our choice; RLBench's plane extends to 5 cm
        from the base). The instruction variant is drawn by the seed.

    **Success Conditions**
        The red block's centre is at least 3 cm above its initial height (MA's ">= ~3 cm") when judged.
    """

    name: ClassVar[str] = "pick_and_lift"
    instructions: ClassVar[tuple[str, ...]] = (
        "pick up the red block and lift it up to the target",
        "grasp the red block to the target",
        "lift the red block up to the target",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("red block",)
    SIZE = 0.05
    LIFT = 0.03

    def build(self, builder: WorldBuilder) -> None:
        self.add_box(builder, BoxObject("red block", (self.SIZE,) * 3, rgba("red"), mass=0.125, graspable=True))
        for i in range(2):
            # Colours are set per episode; the entity names are fixed so the model compiles once.
            self.add_box(builder, BoxObject(f"distractor {i}", (self.SIZE,) * 3, rgba("blue"), mass=0.125))

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        xy = self.sample_positions(rng, 3, (0.25, -0.20), (0.50, 0.20), 0.10)
        names = ["red block", "distractor 0", "distractor 1"]
        colors = rng.choice(len(_DISTRACTOR_COLORS), size=2, replace=False)
        for i, c in enumerate(colors):
            gid = world.model.geom(f"obj/distractor {i}/geom").id
            world.model.geom_rgba[gid] = rgba(_DISTRACTOR_COLORS[c])
        for name, p in zip(names, xy):
            self.place(world, name, np.array([p[0], p[1], self.SIZE / 2]), rng.uniform(-np.pi, np.pi))
        self.settle(world)
        self._z0 = float(self.pose_of(world, "red block")[0][2])

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp of the true red block across its faces, lift to 0.15 m."""
        p, _ = self.pose_of(world, "red block")
        yaw = self.top_down_yaw(self.yaw_of(world, "red block"))
        return self.plan_from_lines(self.pick_lines(p, yaw, 0.12, 0.15))

    def evaluate(self, world: World) -> Evaluation:
        return self.lifted_evaluation(world, "red block", self._z0, self.LIFT, "red block")
