"""Rules skill ``mustard`` (Sort_mustard): put the mustard bottle into the container.

It reads the bottle (a name with ``mustard`` or ``bottle``) and the container (``container``, ``tray``, ``box``,
``basket``):

- **grasp**: top-down, 2 cm under the bottle's top point, at the middle of its points; the fingers close across
  the narrower side of the rectangle fitted to the points' footprint (HGM refines the grasp);
- **carry**: the bottle rests on the table, so its bottom is the grasp height below the TCP; it is lifted until
  that bottom clears the container's rim (its top point) by 3 cm, and carried above the container's centre;
- **place**: lowered until the planned bottom is ``drop`` above the container's floor (its lowest point; ``drop``
  allows for HGM grasping higher than planned, which the plan cannot know), released, and the gripper retreats.
"""

from __future__ import annotations

import numpy as np

from hiwe.geometry.top_down import top_down_yaw_closing
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import find_object, move, rectangle_orientation, words
from hiwe.types import SceneDescription

_BOTTLE = {"mustard", "bottle"}
_CONTAINER = {"container", "tray", "box", "basket"}
_VERBS = {"put", "place", "drop", "sort", "move", "set", "pick", "bring"}


class SortMustardSkill:
    """Put the mustard bottle into the container (see the module docstring)."""

    BELOW_TOP = 0.02
    PREGRASP = 0.08
    RIM_CLEARANCE = 0.03
    DROP = 0.04
    RETREAT = 0.10

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """"put / place / drop / sort the mustard (bottle) in(to) the container" with both in the scene."""
        w = set(words(instruction))
        names = {x for o in scene.objects for x in words(o.name)}
        return bool(w & _BOTTLE and w & _CONTAINER and w & _VERBS and names & _BOTTLE and names & _CONTAINER)

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        bottle = find_object(scene, _BOTTLE, "mustard bottle")
        cont = find_object(scene, _CONTAINER, "container")
        planner._check_inside(bottle, scene)
        planner._check_inside(cont, scene)
        bp = np.asarray(bottle.points, dtype=float).reshape(-1, 3)
        top = float(bp[:, 2].max())
        xy = np.asarray(bottle.center, dtype=float)[:2]
        a = np.deg2rad(rectangle_orientation(bp[:, :2]))
        d1, d2 = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
        closing = d1 if np.ptp(bp[:, :2] @ d1) <= np.ptp(bp[:, :2] @ d2) else d2
        yaw = top_down_yaw_closing(closing)
        gz = max(top - self.BELOW_TOP, planner.min_grasp_z)
        g = np.array([xy[0], xy[1], gz])
        cp = np.asarray(cont.points, dtype=float).reshape(-1, 3)
        rim, floor = float(cp[:, 2].max()), float(cp[:, 2].min())
        carry = max(rim + self.RIM_CLEARANCE + gz, planner.lift_z)
        c = np.asarray(cont.center, dtype=float)
        place = np.array([c[0], c[1], floor + self.DROP + gz])
        return [
            "open",
            move(g + [0, 0, self.PREGRASP], approach="down", yaw=yaw, note=f"above the bottle (top z {top:.3f})"),
            move(g, approach="down", yaw=yaw, linear=True, grasp=bottle.name,
                 note="fingers across the bottle's narrower side"),
            "close",
            move([g[0], g[1], carry], linear=True, note=f"lift: the bottle's bottom {self.RIM_CLEARANCE:.2f} m over "
                 f"the rim (z {rim:.3f})"),
            move([c[0], c[1], carry], note="above the container's centre"),
            move(place, linear=True, note=f"the bottle's bottom {self.DROP:.2f} m above the floor (z {floor:.3f})"),
            "open",
            move(place + [0, 0, self.RETREAT], linear=True, note="retreat upwards"),
        ]


SORT_MUSTARD = SortMustardSkill()
