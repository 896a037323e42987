"""Play_jenga (Manipulate-Anything's ``play_jenga``) and Insert_block (MA's unpublished "push the protruding jenga
block into the tower", re-created as the spec's most plausible version: Play_jenga's scene, brick pushed back in).

Both share one scene: a static tower of 14 bricks and one dynamic brick sticking out of layer 4's middle slot.
Coordinates in the docstrings are the task-root frame of specs/rlbench-tasks.md (metres, +x away from the robot
at yaw 0, z up from the table top); the root is placed in the robot base frame per episode.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import rot_about, yaw_of
from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import Task
from hiwe.tasks.colors import rgba
from hiwe.types import Plan

_Z = np.array([0.0, 0.0, 1.0])
#: Stock RLBench brick (the tower's 14 static bricks): x, y, z edge lengths with the long axis along x, metres.
BRICK = (0.2, 0.0667, 0.0333)
#: MA's target brick: width (across its slot), length (along its axis), thickness; 0.327 kg.
TARGET = (0.0602, 0.1805, 0.0301)
TARGET_MASS = 0.327
#: Layer centre heights of the spec (0.015 ... 0.152), raised by 1.65 mm so that layer 1 rests on the table top
#: instead of sinking into it (the spec's 0.015 is less than half the 0.0333 brick thickness).
LAYER_Z = tuple(z + 0.00165 for z in (0.015, 0.049, 0.084, 0.118, 0.152))
#: Slots of layers 1, 3, 5 (long axis along x, at x = 0.014) and of layers 2, 4 (long axis along y, at y = -0.054).
ODD_SLOTS_Y = (-0.123, -0.055, 0.014)
EVEN_SLOTS_X = (0.080, 0.012, -0.056)
TOWER_CENTRE = (0.012, -0.054)
#: The target brick: layer 4's middle slot, its centre at y = 0.026 (its outer end 7 cm beyond the tower face).
TARGET_XY = (0.012, 0.026)
#: The tower face the target brick sticks out of (root-frame y of layer 4's outer ends).
FACE_Y = TOWER_CENTRE[1] + BRICK[0] / 2
#: Resting height of the target brick's centre (on layer 3), m.
TARGET_Z = LAYER_Z[2] + BRICK[2] / 2 + TARGET[2] / 2
#: How far the brick sticks out of the tower at reset, m.
PROTRUSION = TARGET_XY[1] + TARGET[1] / 2 - FACE_Y

_INSTRUCTIONS_PLAY = (
    "play jenga",
    "take the protruding block out of the jenga tower without the tower toppling",
    "keeping the tower from tumbling, remove the protruding jenga block",
    "ensuring the jenga tower remains in place, slide the protruding block out",
)
_INSTRUCTIONS_INSERT = (
    "push the protruding block back into the jenga tower",
    "insert the protruding jenga block into the tower",
    "slide the block that sticks out back into its slot in the jenga tower",
    "push the jenga block in until it is flush with the tower",
)


def _rz(yaw: float) -> np.ndarray:
    return rot_about(_Z, yaw)


class _JengaScene(Task):
    """The shared scene (see :class:`PlayJenga` for the randomisation)."""

    relevant_objects: ClassVar[tuple[str, ...]] = ("protruding block", "jenga tower")
    #: Root position range in the robot base frame (x, y), metres, and the root yaw (MA: -45 deg +- 22.5 deg).
    ROOT_LOW = (0.27, -0.04)
    ROOT_HIGH = (0.31, 0.04)
    #: The gripper meets the brick's end from outside the tower, pitched this far below horizontal (degrees).
    PITCH_DEG = 30.0
    YAW_CENTRE_DEG = -45.0
    YAW_RANGE_DEG = 22.5

    def build(self, builder: WorldBuilder) -> None:
        tower = builder.add_body("jenga tower", pos=[0.4, 0.0, 0.0], mocap=True)
        wood = (0.80, 0.62, 0.40, 1.0)
        k = 0
        for layer, z in enumerate(LAYER_Z):
            if layer % 2 == 0:  # layers 1, 3, 5: long axis along x
                slots = [((0.014, y), (BRICK[0], BRICK[1])) for y in ODD_SLOTS_Y]
            else:  # layers 2, 4: long axis along y
                slots = [((x, TOWER_CENTRE[1]), (BRICK[1], BRICK[0])) for x in EVEN_SLOTS_X]
                if layer == 3:
                    slots = [s for s in slots if abs(s[0][0] - TARGET_XY[0]) > 1e-6]  # the target's slot
            for (x, y), (sx, sy) in slots:
                shade = 0.04 * ((k % 3) - 1)
                tower.add_geom(name=f"obj/jenga tower/brick{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                               size=[sx / 2, sy / 2, BRICK[2] / 2], pos=[x, y, z],
                               rgba=[wood[0] + shade, wood[1] + shade, wood[2] + shade, 1.0])
                k += 1
        assert k == 14
        brick = builder.add_body("protruding block", pos=[0.4, 0.0, TARGET_Z])
        brick.add_freejoint(name="obj/protruding block/free")
        brick.add_geom(name="obj/protruding block/geom", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[s / 2 for s in TARGET], rgba=list(rgba("azure")), mass=TARGET_MASS,
                       friction=[1.0, 0.005, 0.0001], condim=4)
        builder.set_graspable("protruding block")

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        root = np.array([*rng.uniform(self.ROOT_LOW, self.ROOT_HIGH), 0.0])
        yaw = np.deg2rad(self.YAW_CENTRE_DEG + rng.uniform(-self.YAW_RANGE_DEG, self.YAW_RANGE_DEG))
        R = _rz(yaw)
        self.place(world, "jenga tower", root, yaw)
        self.place(world, "protruding block", root + R @ np.array([*TARGET_XY, TARGET_Z]), yaw)
        self.settle(world)
        p, Rb = self.pose_of(world, "protruding block")
        self._p0 = p
        #: unit vector along the brick's axis, pointing out of the tower (world frame)
        self._axis = R @ np.array([0.0, 1.0, 0.0])
        self._root, self._yaw = root, yaw

    def _displacement(self, world: World) -> float:
        """How far the brick's centre moved along its axis, outwards positive, metres (horizontal)."""
        p, _ = self.pose_of(world, "protruding block")
        return float((p - self._p0)[:2] @ self._axis[:2])

    def _local(self, world: World, xyz: tuple[float, float, float]) -> np.ndarray:
        """A root-frame point (x, y along the brick's axis, z) in the world frame."""
        return self._root + _rz(self._yaw) @ np.asarray(xyz, dtype=float)

    def _oriented(self, p: np.ndarray, *, linear: bool = False) -> str:
        """A move to ``p`` in the grasp / push orientation: towards the tower along the brick's axis, pitched
        :attr:`PITCH_DEG` down, fingers closing horizontally across the brick."""
        c, s = np.cos(np.deg2rad(self.PITCH_DEG)), np.sin(np.deg2rad(self.PITCH_DEG))
        a = -self._axis * c - _Z * s
        closing = np.cross(_Z, self._axis)  # horizontal, across the brick
        yaw = yaw_of(np.column_stack([closing, np.cross(a, closing), a]))
        return move_line(p, approach=a, yaw=yaw, linear=linear, yaw_decimals=2)


class PlayJenga(_JengaScene):
    """Pull the protruding brick out of the jenga tower.

    **Task Description**
        A jenga tower of 14 static bricks (0.2 x 0.0667 x 0.0333 m, five layers of three, layers 1/3/5 with the
        long axis along the root's x, layers 2/4 along its y) and one dynamic, graspable target brick (MA's
        0.1805 x 0.0602 x 0.0301 m, 0.327 kg) in layer 4's middle slot, sticking 7 cm out of the tower towards the
        root's +y. The target brick is azure blue (our choice: a colour far from the tower's wood). The robot must
        take it out: a side grasp of the brick's end from outside the tower, pulled along its axis. The tower is
        static, as in the spec, so it cannot topple; the slot leaves the brick 4.6 mm on each side and above.

    **Randomizations**
        The task root is drawn uniformly in x 0.27..0.31 m, y -0.04..0.04 m of the robot base frame (the spec's
        robot base sits about 0.27 m behind the root), with yaw -45 deg + U(-22.5, 22.5) deg (MA: the root yawed
        -45 deg, then +-22.5 deg at reset), so the brick sticks out towards the front camera and the robot's left.
        The root range is our choice: the whole tower stays in the front camera's view, and the grasp of the
        brick's end and the pull 0.16 m beyond it within the Panda's reach. Layer heights are the spec's raised by
        1.65 mm so that the bottom layer rests on the table; the target brick rests on layer 3. The instruction
        variant is drawn by the seed.

    **Success Conditions**
        The brick's centre has moved at least 0.13 m outwards along its axis (horizontal projection; MA's ">= ~0.13
        m"), whether or not it is still held.
    """

    name: ClassVar[str] = "play_jenga"
    instructions: ClassVar[tuple[str, ...]] = _INSTRUCTIONS_PLAY
    PULL = 0.13

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: the spec's demo with the true pose: a side grasp of the brick's end from outside the tower
        (the gripper pointing back along the brick's axis, pitched 30 degrees down so that the Panda reaches it
        over the whole randomisation; the spec's demo is horizontal), fingers closing across the brick's width,
        then a straight pull of 0.16 m along its axis."""
        p, _ = self.pose_of(world, "protruding block")
        u = self._axis
        end = p + u * (TARGET[1] / 2)  # centre of the brick's outer end face
        return self.plan_from_lines([
            "open",
            self._oriented(end + u * 0.05),
            self._oriented(end - u * 0.03, linear=True),
            "close",
            move_line(end + u * 0.13, linear=True),
        ])

    def evaluate(self, world: World) -> Evaluation:
        d = self._displacement(world)
        return Evaluation.judge([("pulled_out", d >= self.PULL,
                                  f"brick pulled {d * 100:.1f} cm out < {self.PULL * 100:.0f} cm")], pulled_m=d)


class InsertBlock(_JengaScene):
    """Push the protruding brick back into the jenga tower.

    **Task Description**
        Manipulate-Anything's Insert_block is unpublished; this is the spec's most plausible version: Play_jenga's
        scene (14 static bricks, the dynamic 0.1805 x 0.0602 x 0.0301 m target brick sticking 7 cm out of layer
        4's middle slot), and the brick must be pushed back into its slot until it is (nearly) flush with the
        tower. The brick is graspable as in Play_jenga; the natural solution is a push with closed fingers. The
        instruction wording is ours (no public source has one).

    **Randomizations**
        As Play_jenga: root uniform in x 0.27..0.31 m, y -0.04..0.04 m, yaw -45 deg + U(-22.5, 22.5) deg.

    **Success Conditions**
        The brick's outer end sticks out of the tower face by at most 1 cm (it was pushed in at least 6 cm of its
        7 cm), and it has not been pushed through (its outer end at most 2 cm inside the face). Our choice of
        thresholds.
    """

    name: ClassVar[str] = "insert_block"
    instructions: ClassVar[tuple[str, ...]] = _INSTRUCTIONS_INSERT
    MAX_PROTRUSION = 0.01
    MAX_RECESS = 0.02
    #: a flatter push than the pull's grasp: pressing down on the brick's end wedges it under layer 5
    PITCH_DEG = 10.0

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: closed fingers (closing axis horizontal, so they fit the slot; pitched 10 degrees down)
        behind the brick's end face, then a straight push along its axis until the fingertips are 2 mm short of
        the tower face."""
        p, _ = self.pose_of(world, "protruding block")
        u = self._axis
        end = p + u * (TARGET[1] / 2)
        face = self._local(world, (TARGET_XY[0], FACE_Y, 0.0))
        face_d = float((face - p)[:2] @ u[:2])  # tower face, along the axis from the brick centre
        # the closed fingertips' upper front corner leads the TCP along the axis (1.3 cm ahead, 1 cm half-width)
        tip = 0.013 * np.cos(np.deg2rad(self.PITCH_DEG)) + 0.01 * np.sin(np.deg2rad(self.PITCH_DEG))
        stop = p + u * (face_d + tip + 0.002)
        stop[2] = p[2]
        return self.plan_from_lines([
            "close",
            self._oriented(end + u * (tip + 0.05)),
            move_line(stop, linear=True),
            move_line(stop + u * 0.08, linear=True),
        ])

    def evaluate(self, world: World) -> Evaluation:
        protrusion = PROTRUSION + self._displacement(world)
        return Evaluation.judge([
            ("pushed_in", protrusion <= self.MAX_PROTRUSION,
             f"brick still sticks out {protrusion * 100:.1f} cm > {self.MAX_PROTRUSION * 100:.0f} cm"),
            ("not_through", -self.MAX_RECESS <= protrusion,
             f"brick pushed {-protrusion * 100:.1f} cm past the tower face"),
        ], protrusion_m=protrusion)
