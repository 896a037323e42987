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
from hiwe.planning.skills._tabletop import move, pick_from_above, radial_grasp, words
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
        g, yaw, top = radial_grasp(umb, self.BELOW_TOP)
        stands = [o for o in scene.objects if "stand" in words(o.name)]
        stand_top = float(np.asarray(stands[0].points)[:, 2].max()) if stands else self.DEFAULT_STAND
        lift = stand_top + self.CLEARANCE
        return [
            *pick_from_above(g, yaw, umb.name, self.BELOW_TOP + self.PREGRASP,
                             (f"above the handle (umbrella top z {top:.3f})",
                              f"{self.BELOW_TOP:.3f} m under the top, fingers closing towards the robot")),
            move(g + [0, 0, lift], linear=True, note=f"lift {lift:.2f} m: the stand is {stand_top:.2f} m tall"),
        ]


TAKE_UMBRELLA = TakeUmbrellaSkill()
