"""Rules skill ``lamp_on``: press a button down with a closed gripper (Lamp_on), from the scene's points only.

Reads the button (a scene object whose name holds ``button`` or ``switch``). World frame = robot base frame,
metres.

The button's top is the highest of its points, its centre their bounding box's. The depth of the press: down to
5 mm above the surface the button stands on (the highest obstacle points within 4 cm of the button's centre and at
least 1 cm under its top: its housing), or 3 cm when no such surface is seen. Close (a fist); 6 cm above the button,
the fingers side by side across the direction from the robot's base; straight down by the press depth; back up.
No ``grasp=``: pressing is not a grasp.
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.planning.protocol import move_line
from hiwe.planning.rules import RulesPlanner
from hiwe.types import SceneDescription, SceneObject

#: the closed fingertips reach this far beyond the TCP along the approach, m (the Panda's fingers)
TIP = 0.0128


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


class LampOnSkill:
    """Press the button (the lamp's switch) down with a fist."""

    WORDS = frozenset({"light", "lamp", "button", "switch"})
    VERBS = frozenset({"press", "push", "turn", "switch", "close"})
    DEFAULT_DEPTH = 0.03
    ABOVE_BASE = 0.005

    @staticmethod
    def _button(scene: SceneDescription) -> SceneObject | None:
        cands = [o for o in scene.objects if _words(o.name) & {"button", "switch"}]
        return cands[0] if len(cands) == 1 else None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = _words(instruction)
        return bool(w & self.WORDS) and bool(w & self.VERBS) and self._button(scene) is not None

    def press_depth(self, button: SceneObject, scene: SceneDescription) -> tuple[float, str]:
        """How far to press below the button's top, metres, and why."""
        top = float(np.asarray(button.points, dtype=float)[:, 2].max())
        obs = np.asarray(scene.obstacles, dtype=float).reshape(-1, 3)
        c = np.asarray(button.center, dtype=float)[:2]
        if len(obs):
            near = obs[(np.linalg.norm(obs[:, :2] - c, axis=1) < 0.04) & (obs[:, 2] < top - 0.01)]
            if len(near):
                base = float(near[:, 2].max())
                return top - base - self.ABOVE_BASE, f"down to {self.ABOVE_BASE:.3f} m above its base (z {base:.3f})"
        return self.DEFAULT_DEPTH, "no base seen under it"

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        button = self._button(scene)
        if button is None:
            raise PlanningError("rules planner: the scene has no button; objects: "
                                + (", ".join(repr(o.name) for o in scene.objects) or "none"))
        planner._check_inside(button, scene)
        top = float(np.asarray(button.points, dtype=float)[:, 2].max())
        c = np.asarray(button.center, dtype=float)[:2]
        depth, why = self.press_depth(button, scene)
        closing = np.array([-c[1], c[0], 0.0])
        above = np.r_[c, top + TIP + 0.06]
        return [
            f"# button top at z {top:.3f}; press {depth:.3f} m ({why})",
            "close",
            move_line(above, approach=np.array([0.0, 0.0, -1.0]), closing=closing, note="fist above the button"),
            move_line(np.r_[c, top + TIP - depth], linear=True, note="press it down"),
            move_line(above, linear=True, note="let it spring back"),
        ]


LAMP_ON = LampOnSkill()
