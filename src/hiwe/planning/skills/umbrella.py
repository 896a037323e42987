"""Rules skill ``umbrella`` (Take_umbrella): lift the umbrella by its handle up and out of its stand.

It reads the umbrella (an object named ``umbrella``) and, when pointed at, its stand (a name with ``stand``):

- the grasp is top-down on the handle, 2.2 cm under the umbrella's top point (the palm, 2.7 cm behind the TCP,
  clears the handle's end), at the middle of its points; the fingers close along the direction from the robot's
  base to the umbrella, across which the points (all on the side facing the camera) are least certain;
- the lift raises the TCP by the stand's height (its top point; 0.20 m when there is no stand) plus 2 cm, so that
  an umbrella resting on the stand's floor comes out of it.
"""

from __future__ import annotations

import numpy as np

from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import move, top_down_yaw_closing, words
from hiwe.types import SceneDescription


class TakeUmbrellaSkill:
    """Take the umbrella out of the umbrella stand (see the module docstring)."""

    BELOW_TOP = 0.022
    PREGRASP = 0.06
    CLEARANCE = 0.02
    DEFAULT_STAND = 0.20

    @staticmethod
    def _umbrella(scene: SceneDescription):
        cands = [o for o in scene.objects if "umbrella" in words(o.name) and "stand" not in words(o.name)]
        return cands[0] if len(cands) == 1 else None

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """An instruction about the umbrella ("take / remove / get / lift the umbrella ...") with it in the scene."""
        return "umbrella" in words(instruction) and self._umbrella(scene) is not None

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        umb = self._umbrella(scene)
        planner._check_inside(umb, scene)
        pts = np.asarray(umb.points, dtype=float).reshape(-1, 3)
        top = float(pts[:, 2].max())
        xy = np.asarray(umb.center, dtype=float)[:2]
        stands = [o for o in scene.objects if "stand" in words(o.name)]
        stand_top = float(np.asarray(stands[0].points)[:, 2].max()) if stands else self.DEFAULT_STAND
        radial = xy / np.linalg.norm(xy) if np.linalg.norm(xy) > 1e-6 else np.array([1.0, 0.0])
        yaw = top_down_yaw_closing(radial)
        g = np.array([xy[0], xy[1], top - self.BELOW_TOP])
        lift = stand_top + self.CLEARANCE
        return [
            "open",
            move(g + [0, 0, self.BELOW_TOP + self.PREGRASP], approach="down", yaw=yaw,
                 note=f"above the handle (umbrella top z {top:.3f})"),
            move(g, approach="down", yaw=yaw, linear=True, grasp=umb.name,
                 note=f"{self.BELOW_TOP:.3f} m under the top, fingers closing towards the robot"),
            "close",
            move(g + [0, 0, lift], linear=True, note=f"lift {lift:.2f} m: the stand is {stand_top:.2f} m tall"),
        ]


TAKE_UMBRELLA = TakeUmbrellaSkill()
