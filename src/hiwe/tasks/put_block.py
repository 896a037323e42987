"""Put_block (MA ``slide_block_to_target``, block graspable) and Push_block (stock ``slide_block_to_target``)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from hiwe.geometry.rotations import rot_about
from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import BoxObject, Task, footprint_contains
from hiwe.tasks.colors import rgba
from hiwe.types import Plan

_INSTRUCTIONS = (
    "slide the block to target",
    "slide the block onto the target",
    "push the block until it is sitting on top of the target",
    "slide the block towards the green target",
    "cover the target with the block by pushing the block in its direction",
)


class PutBlock(Task):
    """Put the red block on the green target.

    **Task Description**
        A red cube (6.08 cm, 0.448 kg, graspable) and a flat green target patch (17.28 x 17.28 cm, static, no
        collision, 1 mm thick) lie on the table; the block must end up resting on the target. Manipulate-Anything's
        version, in which the block may be picked and placed.

    **Randomizations**
        The task root (RLBench: sampled on the workspace plane) is drawn uniformly in x 0.28..0.34 m,
        y -0.08..0.08 m of the robot base frame, with yaw U(-180, 180) deg (the spec's +-180). Block at
        (0.025, -0.025) and target at (0.025, 0.15) in the root frame, as in RLBench; block yaw = root yaw. A
        draw whose target centre falls outside x 0.15..0.41 m is redrawn (as RLBench redraws placements that
        collide), so that the whole patch stays in the front camera's view (the table is visible up to
        x ~ 0.54 m) and within top-down reach of the Panda. Root range and redraw rule are our choices.

    **Success Conditions**
        RLBench's frustum detector (17 x 17 cm at the patch, 1 x 1 cm at 1 cm height) fires when part of the block
        lies in it. We check: the block's centre lies over the patch (in the target frame, |x|, |y| <= half the
        patch), its bottom is within 1 cm of the table, and it is not held (no finger touches it).
    """

    name: ClassVar[str] = "put_block"
    instructions: ClassVar[tuple[str, ...]] = _INSTRUCTIONS
    relevant_objects: ClassVar[tuple[str, ...]] = ("block", "target")
    BLOCK = 0.0608
    MASS = 0.448
    GRASPABLE = True
    TARGET = 0.1728
    BLOCK_LOCAL = (0.025, -0.025)
    #: accepted range of the target centre's x (robot base frame, metres): the whole patch in the front view
    X_RANGE = (0.15, 0.41)
    TARGET_LOCAL = (0.025, 0.15)

    def build(self, builder: WorldBuilder) -> None:
        self.add_box(builder, BoxObject("block", (self.BLOCK,) * 3, rgba("red"), mass=self.MASS,
                                        graspable=self.GRASPABLE))
        self.add_box(builder, BoxObject("target", (self.TARGET, self.TARGET, 0.001), rgba("green"), free=False,
                                        collides=False))

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        for _ in range(1000):
            root = np.array([rng.uniform(0.28, 0.34), rng.uniform(-0.08, 0.08), 0.0])
            yaw = rng.uniform(-np.pi, np.pi)
            R = rot_about(np.array([0.0, 0.0, 1.0]), yaw)
            block = root + R @ np.array([*self.BLOCK_LOCAL, self.BLOCK / 2])
            target = root + R @ np.array([*self.TARGET_LOCAL, 0.0005])
            if self.X_RANGE[0] <= target[0] <= self.X_RANGE[1]:
                break
        self.place(world, "block", block, yaw)
        self.place(world, "target", target, yaw)
        self.settle(world)

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: grasp the true block across its faces, carry it over the target centre, release 1 cm up."""
        p, _ = self.pose_of(world, "block")
        t, _ = self.pose_of(world, "target")
        yaw = self.top_down_yaw(self.yaw_of(world, "block"))
        release_z = t[2] + 0.0005 + 0.01 + self.BLOCK / 2
        return self.plan_from_lines(self.pick_lines(p, yaw, 0.13, 0.15)  # grasped at the block's centre
                                    + self.place_lines(t, 0.15, release_z, release_z + 0.08))

    def _on_target(self, p: np.ndarray, Rb: np.ndarray, t: np.ndarray, Rt: np.ndarray) -> tuple[bool, str]:
        """(the block, at ``p`` with rotation ``Rb``, is on the target at ``t`` / ``Rt``; the reason if not)."""
        over = footprint_contains(t, Rt, (self.TARGET / 2, self.TARGET / 2), p)
        return over, f"block centre {np.linalg.norm(p[:2] - t[:2]) * 100:.1f} cm from the target, not over it"

    def evaluate(self, world: World) -> Evaluation:
        p, Rb = self.pose_of(world, "block")
        t, Rt = self.pose_of(world, "target")
        return Evaluation.judge(self._checks(world, p, Rb, t, Rt), distance_m=float(np.linalg.norm(p[:2] - t[:2])))

    def _checks(self, world: World, p: np.ndarray, Rb: np.ndarray, t: np.ndarray,
                Rt: np.ndarray) -> list[tuple[str, bool, str]]:
        """The success predicates, given the block's (``p``, ``Rb``) and the target's (``t``, ``Rt``) poses."""
        bottom = p[2] - self.BLOCK / 2
        return [
            ("on_target", *self._on_target(p, Rb, t, Rt)),
            ("resting", bottom < 0.01, f"block bottom {bottom * 100:.1f} cm above the table"),
            self.released_check(world, "block", "block"),
        ]

class PushBlock(PutBlock):
    """Slide the block onto the target (RLBench's stock ``slide_block_to_target``).

    **Task Description**
        A red cube (5.63 cm, 0.356 kg; in RLBench not registered as graspable, so it is meant to be pushed) and a
        10 x 10 cm green target patch. The block must end on the target.

    **Randomizations**
        As Put_block: root in x 0.28..0.34 m, y -0.08..0.08 m, yaw U(-180, 180) deg, redrawn until the target
        centre's x is in 0.15..0.41 m; block at (0.025, -0.025), target at (0.025, 0.15) in the root frame.

    **Success Conditions**
        RLBench's detector is a 1 x 1 cm sensor at the target centre that fires when part of the block is in it:
        the block's footprint (grown by 5 mm) covers the target centre, its bottom is within 1 cm of the table,
        and it is not held. The task is non-prehensile: the block must also never have been lifted, i.e. its lowest
        corner stayed within :attr:`LIFT_LIMIT` (1 cm) of the table at every physics step of the episode (a block
        tipped onto its edge still touches the table and counts as not lifted). Watched by a step hook, so a
        pick-and-place that happens to end on the target fails.
    """

    name: ClassVar[str] = "push_block"
    BLOCK = 0.0563
    MASS = 0.356
    GRASPABLE = False  # as in RLBench: never welded in attach mode (friction grasps still work)
    TARGET = 0.10
    #: highest the block's lowest corner may ever rise above the table, metres
    LIFT_LIMIT = 0.01

    #: how far the reference push leans the closed fingers into the push from vertical, degrees (seeds 0-29: 29/30
    #: at 20, 26/30 at 45, 14/30 upright: an upright hand pushing near the robot jams its wrist)
    PUSH_TILT_DEG = 20.0

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        super().initialize_episode(world, rng)
        self._body = world.model.body("obj/block/0").id
        self._highest = self._bottom(world)
        world.step_hooks.append(self._watch)

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: push the true block straight at the target's centre with closed fingers side by side, leaning
        :attr:`PUSH_TILT_DEG` into the push, from 5 cm behind its back face at half its height, until its centre is
        over the target's."""
        p, Rb = self.pose_of(world, "block")
        t, _ = self.pose_of(world, "target")
        d = t[:2] - p[:2]
        u = d / max(float(np.linalg.norm(d)), 1e-9)
        back = self.BLOCK / 2 * (abs(u @ Rb[:2, 0]) + abs(u @ Rb[:2, 1]))  # centre to the back face, along u
        start, end, z = p[:2] - u * (back + 0.05), t[:2] - u * (back + 0.01), self.BLOCK / 2
        tilt = np.deg2rad(self.PUSH_TILT_DEG)
        approach = np.array([u[0] * np.sin(tilt), u[1] * np.sin(tilt), -np.cos(tilt)])
        closing = np.array([-u[1], u[0], 0.0])
        return self.plan_from_lines([
            "close",
            move_line((*start, self.BLOCK + 0.05), approach=approach, closing=closing),
            move_line((*start, z), linear=True),
            move_line((*end, z), linear=True),
            move_line((*end, self.BLOCK + 0.10), linear=True),
        ])

    def _bottom(self, world: World) -> float:
        """World z (metres) of the block's lowest corner (the table top is z = 0)."""
        R = world.data.xmat[self._body].reshape(3, 3)
        return float(world.data.xpos[self._body][2] - np.abs(R[2]).sum() * self.BLOCK / 2)

    def _watch(self, world: World) -> None:
        """Step hook: the highest the block's lowest corner has been this episode."""
        self._highest = max(self._highest, self._bottom(world))

    def _checks(self, world: World, p: np.ndarray, Rb: np.ndarray, t: np.ndarray,
                Rt: np.ndarray) -> list[tuple[str, bool, str]]:
        highest = max(self._highest, self._bottom(world))
        return [*super()._checks(world, p, Rb, t, Rt),
                ("never_lifted", highest < self.LIFT_LIMIT,
                 f"block lifted: its bottom rose {highest * 100:.1f} cm above the table (push it, do not carry it)")]

    def _on_target(self, p: np.ndarray, Rb: np.ndarray, t: np.ndarray, Rt: np.ndarray) -> tuple[bool, str]:
        covers = footprint_contains(p, Rb, (self.BLOCK / 2, self.BLOCK / 2), t, margin=0.005)
        return covers, f"block does not cover the target centre ({np.linalg.norm(p[:2] - t[:2]) * 100:.1f} cm off)"
