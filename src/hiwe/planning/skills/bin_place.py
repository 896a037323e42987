"""Rules skill ``bin_place``: put an object into a bin, on the marker that shows where it goes ("put the can into
the bin, on the can marker"; robosuite's PickPlace tasks draw such markers in the target bin).

It matches an instruction that says ``bin`` and names a scene object ``X`` for which the scene also holds
``X marker``. The object is grasped from above as the built-in skills do, lifted over the obstacle points on the
way (the bins' walls), carried to the reachable point nearest the marker's centre, lowered until its bottom is
``drop`` above the bin's floor (the object rests at z = 0, as the marker does; ``drop`` is larger than the
built-in skills' clearance because HGM may grasp lower than the planned grasp height, which the plan cannot know),
released, and the gripper retreats upwards. "Reachable" is the scene's workspace, shrunk by ``margin``, and a horizontal
reach radius from the robot base: a top-down Panda TCP ~0.1 m above the support is not reachable beyond
~0.77 m (``reach``).
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import move
from hiwe.types import SceneDescription, SceneObject


class BinPlaceSkill:
    """Pick the named object and place it as near its marker's centre as the robot reaches.

    Args:
        reach: horizontal distance from the base beyond which a low top-down TCP is not reachable, metres.
        margin: distance kept inside the workspace's x/y bounds, metres.
        drop: height of the object's planned bottom above the floor when released, metres.
    """

    def __init__(self, reach: float = 0.765, margin: float = 0.01, drop: float = 0.04) -> None:
        self.reach = reach
        self.margin = margin
        self.drop = drop

    @staticmethod
    def _pair(instruction: str, scene: SceneDescription) -> tuple[SceneObject, SceneObject] | None:
        words = re.findall(r"[a-z]+", instruction.lower())
        if "bin" not in words:
            return None
        names = {o.name: o for o in scene.objects}
        text = " ".join(words)
        for name, obj in names.items():
            marker = names.get(f"{name} marker")
            if marker is not None and re.search(rf"\b{re.escape(name)}\b", text):
                return obj, marker
        return None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """True when the instruction says ``bin`` and names an object whose ``<name> marker`` is in the scene."""
        return self._pair(instruction, scene) is not None

    def place_point(self, marker: SceneObject, scene: SceneDescription) -> np.ndarray:
        """(2,) the point nearest the marker's centre inside the shrunk workspace and the reach disc."""
        ws = scene.workspace
        lo = np.array(ws.low[:2]) + self.margin
        hi = np.array(ws.high[:2]) - self.margin
        c = np.asarray(marker.center, dtype=float)[:2]
        p = np.clip(c, lo, hi)
        for _ in range(50):  # alternate projections onto the box and the disc (both convex)
            r = float(np.linalg.norm(p))
            if r > self.reach:
                p = p * (self.reach / r)
            q = np.clip(p, lo, hi)
            if np.allclose(q, p, atol=1e-6) and np.linalg.norm(q) <= self.reach + 1e-6:
                return q
            p = q
        raise PlanningError(f"rules planner: no reachable place point near the marker at {np.round(c, 3).tolist()}")

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        """Pick, carry over the obstacles, place near the marker, open, retreat."""
        obj, marker = self._pair(scene.instruction, scene)
        planner._check_inside(obj, scene)
        g = planner._grasp(obj)
        place = self.place_point(marker, scene)
        place_z = self.drop + g.z  # the object's bottom rests g.z below the TCP
        carry = max(planner._carry_height(g.xy, place, g.z, scene), place_z)
        moved = float(np.linalg.norm(place - np.asarray(marker.center)[:2]))
        return [f"# put {obj.name!r} into the bin on {marker.name!r} (place point {moved:.3f} m from its centre)"] + \
            planner._pick(obj, g, carry) + [
                move((*place, carry), note=f"above the place point, carry height {carry:.3f}"),
                move((*place, place_z), linear=True, note=f"bottom {self.drop:.3f} m above the bin floor"),
                "open",
                move((*place, place_z + planner.retreat_height), linear=True, note="retreat upwards"),
            ]


BIN_PLACE = BinPlaceSkill()
