"""Rules skill ``open_wine``: unscrew a bottle's cap and lift it off (Open_wine), from the scene's points only.

Reads the cap (a scene object whose name holds ``cap``) and, when present, the bottle. World frame = robot base
frame, metres.

- **The cap's axis.** The pointer's points on a small round cap lie on its top face, on the part nearer the camera
  (the mask also covers the cap's camera-facing side, and points keep off the silhouette): when the scene carries
  the pointed view, the estimate is moved half the cap's radius away from the camera; the radius is taken from
  the points' spread across the line of sight, plus the margin by which points keep inside an outline.
- **The grasp.** Top-down, fingers across the cap 4 mm under its top. No ``grasp=``: the turns that follow must
  rotate the gripper about the cap's own axis, so the skill fixes the grasp pose itself (HGM would choose its yaw).
- **The turn.** Anticlockwise seen from above (the gripper's yaw decreases), in three phases of 70 degrees, each in
  35-degree steps; between them the gripper opens, turns back and closes again, so that the wrist never needs more
  than 70 degrees of its last joint and no single move turns it by 90 degrees or more (a parallel gripper turned
  by more than 90 degrees is reached the other way round). Then a lift of 7.5 cm (RLBench's demo).
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.geometry.image_view import view_of
from hiwe.planning.protocol import move_line
from hiwe.planning.rules import RulesPlanner
from hiwe.types import SceneDescription, SceneObject

#: points keep this far inside an object's outline, m
EDGE_MARGIN = 0.006


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


class OpenWineSkill:
    """Open the wine bottle: grasp the cap, turn it 210 degrees anticlockwise in three phases, lift it off."""

    VERBS = frozenset({"open", "unscrew", "screw", "remove", "uncork"})
    PHASES = 3
    PHASE_DEG = 70.0
    GRASP_DEPTH = 0.004
    LIFT = 0.075

    @staticmethod
    def _cap(scene: SceneDescription) -> SceneObject | None:
        caps = [o for o in scene.objects if "cap" in _words(o.name)]
        return caps[0] if len(caps) == 1 else None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = _words(instruction)
        return bool(w & self.VERBS) and bool(w & {"wine", "bottle", "cap"}) and self._cap(scene) is not None

    @staticmethod
    def axis(cap: SceneObject, scene: SceneDescription) -> tuple[np.ndarray, str]:
        """(2,) estimated xy of the cap's axis and a note on how it was found."""
        pts = np.asarray(cap.points, dtype=float).reshape(-1, 3)
        top = float(pts[:, 2].max())
        face = pts[pts[:, 2] >= top - 0.003]
        xy = face[:, :2].mean(axis=0)
        view = view_of(scene)
        if view is None:
            return xy, "centre of the cap's top-face points"
        away = xy - np.asarray(view.T_world_camera, dtype=float)[:2, 3]
        n = float(np.linalg.norm(away))
        if n < 1e-6:
            return xy, "centre of the cap's top-face points"
        away /= n
        across = np.array([-away[1], away[0]])
        radius = float(np.ptp(pts[:, :2] @ across)) / 2 + EDGE_MARGIN
        return xy + 0.5 * radius * away, f"top-face points moved {0.5 * radius:.4f} m away from the camera"

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        cap = self._cap(scene)
        if cap is None:
            raise PlanningError("rules planner: the scene has no (bottle) cap; objects: "
                                + (", ".join(repr(o.name) for o in scene.objects) or "none"))
        planner._check_inside(cap, scene)
        xy, how = self.axis(cap, scene)
        top = float(np.asarray(cap.points, dtype=float)[:, 2].max())
        g = np.r_[xy, top - self.GRASP_DEPTH]
        # fingers across the line from the robot's base (a comfortable wrist), yaw in [-90, 90)
        y0 = float((np.rad2deg(np.arctan2(-xy[1], xy[0])) + 90.0) % 180.0 - 90.0)
        lines = [f"# cap axis at ({xy[0]:.4f}, {xy[1]:.4f}) ({how}), top z {top:.3f}", "open",
                 move_line(g + np.array([0, 0, 0.08]), approach="down", yaw=y0, note="above the cap"),
                 move_line(g, approach="down", yaw=y0, linear=True, note="fingers around the cap"),
                 "close"]
        for ph in range(self.PHASES):
            lines.append(move_line(g, approach="down", yaw=y0 - self.PHASE_DEG / 2, linear=True,
                                   note=f"unscrew, phase {ph + 1} (anticlockwise seen from above)"))
            lines.append(move_line(g, approach="down", yaw=y0 - self.PHASE_DEG, linear=True))
            if ph < self.PHASES - 1:
                lines += ["open", move_line(g, approach="down", yaw=y0, linear=True, note="turn back, open"),
                          "close"]
        lines.append(move_line(g + np.array([0.0, 0.0, self.LIFT]), linear=True, note="lift the cap off"))
        return lines


OPEN_WINE = OpenWineSkill()
