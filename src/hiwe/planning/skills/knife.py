"""Rules skill ``knife`` (Put_knife): pull the knife out of its block and lay it down on the chopping board.

It reads the knife (an object named ``knife``, whose points are on the handle above the block), the board (a name
with ``board``) and the obstacle points (the knife block's among them):

- **grasp**: top-down on the handle, 2.2 cm under the knife's top point (the palm clears the handle's end), at the
  middle of its points, the fingers closing along the direction from the robot's base (across which the points,
  all on the side facing the camera, are least certain);
- **pull**: straight up by the height of the obstacles under the knife (its block's top; 0.16 m without any)
  plus 3 cm: a blade hidden in the block is at most that deep;
- **lay down**: the board's long axis ``u`` (the longer side of the rectangle fitted to its points, pointing from
  the board towards the knife's side); the gripper turns horizontal, pointing along ``u``, so the knife (which
  hangs along the approach) lies along the board. The hidden blade is assumed to reach half-way down the block,
  so the knife's middle is about ``d`` ahead of the TCP; the TCP goes to the board's centre minus ``d u``, 5 cm
  above the board's top, then the gripper opens and retreats upwards.
"""

from __future__ import annotations

import numpy as np

from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import (
    find_object,
    move,
    pick_from_above,
    radial_grasp,
    rectangle_orientation,
    words,
)
from hiwe.types import SceneDescription

_Z = np.array([0.0, 0.0, 1.0])


class PutKnifeSkill:
    """Put the knife on the chopping board (see the module docstring)."""

    BELOW_TOP = 0.022
    PREGRASP = 0.06
    PULL_MARGIN = 0.03
    DEFAULT_BLOCK = 0.16
    NEAR = 0.08
    LAY_HEIGHT = 0.05
    RETREAT = 0.10

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """"put / place / move / leave the knife ... (on the) chopping board" with a knife and a board in the scene."""
        names = {w for o in scene.objects for w in words(o.name)}
        return "knife" in words(instruction) and "board" in words(instruction) and {"knife", "board"} <= names

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        knife = find_object(scene, {"knife"}, "knife")
        board = find_object(scene, {"board"}, "chopping board")
        planner._check_inside(knife, scene)
        planner._check_inside(board, scene)
        g, yaw, top = radial_grasp(knife, self.BELOW_TOP)
        kxy = np.asarray(knife.center, dtype=float)[:2]
        # the block: obstacle points under the knife
        obs = np.asarray(scene.obstacles, dtype=float).reshape(-1, 3)
        near = obs[np.linalg.norm(obs[:, :2] - kxy, axis=1) <= self.NEAR] if len(obs) else obs
        block_top = float(near[:, 2].max()) if len(near) else self.DEFAULT_BLOCK
        pull = block_top + self.PULL_MARGIN
        # the board's long axis, towards the knife's side
        bp = np.asarray(board.points, dtype=float).reshape(-1, 3)
        bc = np.asarray(board.center, dtype=float)
        a = np.deg2rad(rectangle_orientation(bp[:, :2]))
        d1, d2 = np.array([np.cos(a), np.sin(a), 0.0]), np.array([-np.sin(a), np.cos(a), 0.0])
        u = d1 if np.ptp(bp @ d1) >= np.ptp(bp @ d2) else d2
        if u[:2] @ (kxy - bc[:2]) < 0:
            u = -u
        # the knife spans from its top (BELOW_TOP behind the TCP) to a tip assumed half-way down its block
        tip_below = (g[2] - block_top) + block_top / 2
        ahead = (tip_below - self.BELOW_TOP) / 2
        surface = float(bp[:, 2].max())
        lay = bc - u * ahead
        lay[2] = surface + self.LAY_HEIGHT
        closing = np.cross(_Z, u)
        return [
            f"# the block's top is at z {block_top:.3f}; the board's long axis ({u[0]:.3f}, {u[1]:.3f})",
            *pick_from_above(g, yaw, knife.name, self.BELOW_TOP + self.PREGRASP,
                             (f"above the handle (knife top z {top:.3f})",
                              f"{self.BELOW_TOP:.3f} m under the top of the handle")),
            move(g + [0, 0, pull], linear=True, note=f"pull {pull:.2f} m straight up, out of the block"),
            move(lay + [0, 0, self.RETREAT], approach=u, closing=closing,
                 note="gripper horizontal along the board: the knife hangs along it"),
            move(lay, linear=True, note=f"the knife's middle over the board's centre, {self.LAY_HEIGHT:.2f} m up"),
            "open",
            move(lay + [0, 0, self.RETREAT], linear=True, note="retreat upwards"),
        ]


PUT_KNIFE = PutKnifeSkill()
