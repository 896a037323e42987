"""Put_knife (RLBench ``put_knife_on_chopping_board``, with Manipulate-Anything's larger success footprint)."""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from hiwe.geometry.rotations import mat_to_quat, rot_about
from hiwe.outcome import Evaluation
from hiwe.planning.protocol import move_line
from hiwe.sim.world import World, WorldBuilder
from hiwe.tasks.base import Task, footprint_contains
from hiwe.types import Plan

_X, _Y, _Z = np.eye(3)
#: Chopping board (x, y, z) edge lengths and its centre in the root frame, metres.
BOARD = (0.20, 0.26, 0.015)
BOARD_XY = (-0.074, -0.101)
#: Knife block (x along the slot, y across it, z up) edge lengths, its tilt (degrees about its own y axis).
BLOCK = (0.08, 0.04, 0.155)
BLOCK_TILT_DEG = 5.0
#: The slot: length (along x), width (across, y), and the height of its floor above the block's bottom.
SLOT = (0.056, 0.012, 0.045)
#: Knife parts in the knife frame (origin on its axis at the blade/handle junction, +z towards the handle's end):
#: half sizes (x across the blade, y its thickness, z along the knife) and the centre's z, metres.
BLADE_HALF, BLADE_Z = (0.015, 0.001, 0.06), -0.06
HANDLE_HALF, HANDLE_Z = (0.013, 0.007, 0.05), 0.05
KNIFE_TOP = HANDLE_Z + HANDLE_HALF[2]  # the handle's end, 0.10 above the junction
KNIFE_TIP = BLADE_Z - BLADE_HALF[2]  # the blade's tip, 0.12 below it
#: MA's success footprint around the board's centre (x, y), metres.
FOOTPRINT = (0.30, 0.30)


class PutKnife(Task):
    """Put the knife on the chopping board.

    **Task Description**
        A static chopping board (0.20 x 0.26 x 0.015 m) and a static wooden knife block (8 x 4 x 15.5 cm, tilted
        5 degrees) stand on the table; a knife (0.1 kg, 22 cm: a 12 cm blade, 3 cm wide and 2 mm thick, and a
        10 x 2.6 x 1.4 cm black handle; graspable) stands blade-down in the block's slot with its handle above
        the block. The robot must pull the knife out of the block and lay it down on the board. Our choices
        where the spec is silent: the block is tilted about its short horizontal axis, so the knife leans within
        its blade's plane; the slot (5.6 x 1.2 cm, floor 4.5 cm above the block's bottom) is long enough for a
        straight vertical pull of the tilted blade; the knife's shape and mass split.

    **Randomizations**
        The task root is drawn uniformly in x 0.33..0.37 m, y -0.03..0.03 m of the robot base frame with yaw
        U(-20, 20) deg; the board sits at (-0.074, -0.101) in the root frame (the spec's). The block is sampled in
        the root frame uniformly in x -0.10..0.12 m, y 0.08..0.20 m (the part of RLBench's 0.5 x 0.25 m plane at
        (0, 0.15) that the front camera sees, clear of the board and within a top-down grasp of the handle and
        the 15 cm pull above it), with yaw root + U(-30, 30) deg. Ranges are our choice.

    **Success Conditions**
        The knife lies on the board: its centre is inside MA's 30 x 30 cm footprint around the board's centre (in
        the board's frame), no higher than 4 cm above the board's surface, and nothing grasps it (no finger
        touches it, no attach weld).
    """

    name: ClassVar[str] = "put_knife"
    instructions: ClassVar[tuple[str, ...]] = (
        "put the knife on the chopping board",
        "slide the knife out of the knife block and put it down on the chopping board",
        "place the knife on the chopping board",
        "pick up the knife and leave it on the chopping board",
        "move the knife from the holder to the chopping board",
    )
    relevant_objects: ClassVar[tuple[str, ...]] = ("knife", "chopping board")
    MAX_HEIGHT = 0.04
    #: Lay-down direction of the reference (the blade points along it), root frame.
    LAY_DIR = (0.0, 1.0, 0.0)

    def build(self, builder: WorldBuilder) -> None:
        box = mujoco.mjtGeom.mjGEOM_BOX
        board = builder.add_body("chopping board", pos=[0.3, -0.1, BOARD[2] / 2], mocap=True)
        board.add_geom(name="obj/chopping board/geom", type=box, size=[s / 2 for s in BOARD],
                       rgba=[0.93, 0.9, 0.8, 1.0])
        block = builder.add_body("knife block", pos=[0.3, 0.15, 0.0], mocap=True)
        wood = [0.36, 0.22, 0.12, 1.0]
        bx, by, bz = (s / 2 for s in BLOCK)
        sl, sw, sf = SLOT
        wall_h = (BLOCK[2] - sf) / 2
        block.add_geom(name="obj/knife block/bottom", type=box, size=[bx, by, sf / 2], pos=[0, 0, sf / 2], rgba=wood)
        side = (by - sw / 2) / 2
        for k, s in enumerate((1, -1)):
            block.add_geom(name=f"obj/knife block/side{k}", type=box, size=[bx, side, wall_h],
                           pos=[0, s * (sw / 2 + side), sf + wall_h], rgba=wood)
            end = (bx - sl / 2) / 2
            block.add_geom(name=f"obj/knife block/end{k}", type=box, size=[end, sw / 2, wall_h],
                           pos=[s * (sl / 2 + end), 0, sf + wall_h], rgba=wood)
        knife = builder.add_body("knife", pos=[0.3, 0.15, 0.3])
        knife.add_freejoint(name="obj/knife/free")
        knife.add_geom(name="obj/knife/blade", type=box, size=list(BLADE_HALF), pos=[0, 0, BLADE_Z],
                       rgba=[0.78, 0.8, 0.82, 1.0], mass=0.06, condim=4, friction=[1.0, 0.005, 0.0001])
        knife.add_geom(name="obj/knife/handle", type=box, size=list(HANDLE_HALF), pos=[0, 0, HANDLE_Z],
                       rgba=[0.08, 0.08, 0.08, 1.0], mass=0.04, condim=4, friction=[1.0, 0.005, 0.0001])
        builder.set_graspable("knife")

    @staticmethod
    def _block_rotation(yaw: float) -> np.ndarray:
        return rot_about(_Z, yaw) @ rot_about(_Y, np.deg2rad(BLOCK_TILT_DEG))

    def initialize_episode(self, world: World, rng: np.random.Generator) -> None:
        root = np.array([rng.uniform(0.33, 0.37), rng.uniform(-0.03, 0.03), 0.0])
        yaw = rng.uniform(*np.deg2rad((-20.0, 20.0)))
        Rr = rot_about(_Z, yaw)
        self.place(world, "chopping board", root + Rr @ np.array([*BOARD_XY, BOARD[2] / 2]), yaw)
        bxy = rng.uniform((-0.10, 0.08), (0.12, 0.20))
        Rb = self._block_rotation(yaw + rng.uniform(*np.deg2rad((-30.0, 30.0))))
        # the tilted block's lowest bottom corner touches the table
        lift = BLOCK[0] / 2 * np.sin(np.deg2rad(BLOCK_TILT_DEG))
        bpos = root + Rr @ np.array([*bxy, 0.0]) + np.array([0.0, 0.0, lift])
        m, d = world.model, world.data
        mid = m.body("obj/knife block/0").mocapid[0]
        d.mocap_pos[mid] = bpos
        d.mocap_quat[mid] = mat_to_quat(Rb)
        # the knife in the slot, parallel to it, its tip 0.5 mm above the slot's floor
        kpos = bpos + Rb @ np.array([0.0, 0.0, SLOT[2] - KNIFE_TIP + 0.0005])
        self._set_free_pose(world, "knife", kpos, Rb)
        self.settle(world)
        self._root, self._yaw = root, yaw

    @staticmethod
    def _set_free_pose(world: World, entity: str, pos: np.ndarray, R: np.ndarray) -> None:
        m, d = world.model, world.data
        j = m.body_jntadr[m.body(f"obj/{entity}/0").id]
        a = m.jnt_qposadr[j]
        d.qpos[a : a + 3] = pos
        d.qpos[a + 3 : a + 7] = mat_to_quat(R)
        d.qvel[m.jnt_dofadr[j] : m.jnt_dofadr[j] + 6] = 0.0

    def reference_plan(self, world: World) -> Plan:
        """PRIVILEGED: top-down grasp of the true handle 2.2 cm below its end (the palm clears it), a straight
        15 cm pull out of the block, then the gripper turns horizontal over the board so that the knife lies
        along the board's long side, centred on it, and lets go 5 cm above it."""
        p, R = self.pose_of(world, "knife")
        top = p + R @ np.array([0.0, 0.0, KNIFE_TOP])
        g = top - R[:, 2] * 0.022
        # fingers across the handle's thin side (the knife frame's y axis)
        c = R[:, 1]
        yaw = float(np.rad2deg(np.arctan2(c[0], c[1])))
        yaw = (yaw + 90.0) % 180.0 - 90.0
        board, _ = self.pose_of(world, "chopping board")
        u = rot_about(_Z, self._yaw) @ np.asarray(self.LAY_DIR)
        # the knife spans 0.022 behind to 0.198 ahead of the TCP along u: its middle is 0.088 ahead
        lay = board - u * 0.088
        lay_z = BOARD[2] + 0.05
        return self.plan_from_lines(self.pick_lines(g, yaw, top[2] + 0.06, g[2] + 0.15) + [
            move_line((lay[0], lay[1], lay_z + 0.10), approach=np.array([u[0], u[1], 0.0]), yaw=0.0,
                      yaw_decimals=2),
            *self.place_lines(lay, lay_z + 0.10, lay_z, lay_z + 0.10)[1:],
        ])

    def evaluate(self, world: World) -> Evaluation:
        p, R = self.pose_of(world, "knife")
        centre = p + R @ np.array([0.0, 0.0, (KNIFE_TOP + KNIFE_TIP) / 2])
        b, Rb = self.pose_of(world, "chopping board")
        height = float(centre[2] - BOARD[2])
        return Evaluation.judge([
            ("over_board", footprint_contains(b, Rb, (FOOTPRINT[0] / 2, FOOTPRINT[1] / 2), centre),
             f"knife centre {np.linalg.norm(centre[:2] - b[:2]) * 100:.1f} cm from the board's centre, "
             "outside its 30 x 30 cm footprint"),
            ("lying", height <= self.MAX_HEIGHT,
             f"knife centre {height * 100:.1f} cm above the board (not lying on it)"),
            self.released_check(world, "knife", "knife"),
        ], height_m=height)
