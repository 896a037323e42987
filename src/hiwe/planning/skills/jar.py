"""Rules skill ``open_jar``: take the lid off a jar (Open_jar), from the scene's points only.

Reads the lid (a scene object whose name holds ``lid``, e.g. ``jar lid``) and, when present, the jar. World frame =
robot base frame, metres.

Open; ``pregrasp_height`` (0.10 m) above the lid's top; down to its mid-height (half its visible height below its
top, at most 1.2 cm, at least 5 mm) with ``grasp=`` (HGM refines the grasp); close; lift 6.5 cm straight up
(RLBench's demo). No twist: the lid has no thread (Manipulate-Anything's jar), and after HGM has chosen the grasp's
yaw the skill could not say how far an absolute yaw would turn the wrist.
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.geometry.top_down import top_down_yaw
from hiwe.planning.protocol import move_line
from hiwe.planning.rules import RulesPlanner
from hiwe.types import SceneDescription, SceneObject


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


class OpenJarSkill:
    """Open the jar: grasp its lid from above and lift it off."""

    VERBS = frozenset({"open", "unscrew", "remove", "twist"})
    LIFT = 0.065

    @staticmethod
    def _lid(scene: SceneDescription) -> SceneObject | None:
        lids = [o for o in scene.objects if "lid" in _words(o.name) and "jar" in _words(o.name)]
        return lids[0] if len(lids) == 1 else None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = _words(instruction)
        return bool(w & self.VERBS) and bool(w & {"jar", "lid"}) and self._lid(scene) is not None

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        lid = self._lid(scene)
        if lid is None:
            raise PlanningError("rules planner: the scene has no jar lid; objects: "
                                + (", ".join(repr(o.name) for o in scene.objects) or "none"))
        planner._check_inside(lid, scene)
        pts = np.asarray(lid.points, dtype=float).reshape(-1, 3)
        top = float(pts[:, 2].max())
        depth = float(np.clip(np.ptp(pts[:, 2]) / 2, 0.005, 0.012))
        xy = np.asarray(lid.center, dtype=float)[:2]
        yaw, width = top_down_yaw(pts)
        g = np.r_[xy, top - depth]
        return [
            f"# lid top at z {top:.3f}, {width:.3f} m across; grasp {depth:.3f} m under it",
            "open",
            move_line(np.r_[xy, top + planner.pregrasp_height], approach="down", yaw=yaw,
                      note=f"{planner.pregrasp_height:.2f} m above the lid"),
            move_line(g, approach="down", yaw=yaw, linear=True, grasp=lid.name, note="fingers around the lid"),
            "close",
            move_line(g + np.array([0.0, 0.0, self.LIFT]), linear=True, note="lift the lid off the jar"),
        ]


OPEN_JAR = OpenJarSkill()
