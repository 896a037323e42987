"""Rules skill ``cup`` (Pickup_cup): pinch the named cup's rim and lift it.

It matches a pick-like instruction naming a cup ("pick up the red cup", "grasp the red cup and lift it", "lift the
red cup") and resolves the cup by colour as the built-in skills do. A cup is wider than the open fingers, so its
rim is pinched, one finger inside and one outside, closing radially:

- the rim's height is the cup's top point, the grasp 2 cm under it (the palm stays above the rim);
- the cup's axis is the middle of its points' footprint; its rim radius half their wider horizontal extent;
- of the rim points every 30 degrees around the axis, the one nearest to the side facing the robot's base whose
  outer finger (4 cm beyond the rim) keeps 3 cm from every obstacle point above the table (a neighbouring cup)
  is pinched;
- the lift raises the TCP by 0.15 m (the built-in pick-and-lift's absolute 0.15 m would lift a 14 cm cup 3 cm).

The pinch is tagged ``grasp=``, so HGM replaces it by its own grasp; on a thin-walled cup HGM's antipodal sampler
finds few pairs across the wall and sometimes none that is collision-free (then the episode fails in the grasp
stage).
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.geometry.top_down import top_down_yaw_closing
from hiwe.planning.instruction import PICK_VERBS, mentions, resolve_object
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import move
from hiwe.types import SceneDescription


class PickupCupSkill:
    """Pick up the named cup by its rim (see the module docstring)."""

    PINCH_DEPTH = 0.02
    PREGRASP = 0.07
    LIFT = 0.15
    FINGER_REACH = 0.04
    CLEARANCE = 0.03

    @staticmethod
    def _cup(instruction: str):
        w = re.findall(r"[a-z]+", instruction.lower())
        cups = [m for m in mentions(w) if m.kind == "cup"]
        return cups[0] if cups and set(w) & PICK_VERBS else None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """A pick-like verb and a cup in the instruction, with some cup in the scene."""
        return self._cup(instruction) is not None and any("cup" in o.name.lower() for o in scene.objects)

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        cup = resolve_object(self._cup(scene.instruction), scene)
        planner._check_inside(cup, scene)
        pts = np.asarray(cup.points, dtype=float).reshape(-1, 3)
        top = float(pts[:, 2].max())
        c = np.asarray(cup.center, dtype=float)[:2]
        radius = float(max(np.asarray(cup.extent, dtype=float)[:2])) / 2
        base = -c / np.linalg.norm(c) if np.linalg.norm(c) > 1e-6 else np.array([-1.0, 0.0])
        obs = np.asarray(scene.obstacles, dtype=float).reshape(-1, 3)
        obs = obs[obs[:, 2] > 0.01, :2] if len(obs) else np.zeros((0, 2))
        d = base
        for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6):
            a = np.deg2rad(30.0 * k)
            cand = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ base
            outer = c + cand * (radius + self.FINGER_REACH)
            if not len(obs) or np.min(np.linalg.norm(obs - outer, axis=1)) >= self.CLEARANCE:
                d = cand
                break
        g = np.array([*(c + d * radius), top - self.PINCH_DEPTH])
        yaw = top_down_yaw_closing(d)
        return [
            "open",
            move(g + [0, 0, self.PREGRASP], approach="down", yaw=yaw, note=f"above the rim (top z {top:.3f})"),
            move(g, approach="down", yaw=yaw, linear=True, grasp=cup.name,
                 note=f"pinch the rim {self.PINCH_DEPTH:.2f} m under its top, fingers closing radially"),
            "close",
            move(g + [0, 0, self.LIFT], linear=True, note=f"lift {self.LIFT:.2f} m"),
        ]


PICKUP_CUP = PickupCupSkill()
