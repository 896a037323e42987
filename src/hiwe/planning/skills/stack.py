"""Rules skill ``stack``: put one block on another ("stack the red cube on the green cube").

It matches an instruction with a stacking or placing verb that names two blocks (cubes, bricks), the first to move
and the second to put it on, and writes the rules planner's pick-and-place onto the second block: grasp the first
from above, lift, carry above the second block's centre, lower until the carried block's bottom is
``place_clearance`` above the second block's top points, open, retreat upwards.
"""

from __future__ import annotations

import re

from hiwe.planning.instruction import mentions, resolve_object
from hiwe.planning.rules import RulesPlanner
from hiwe.types import SceneDescription

#: verbs that put one thing on another
STACK_VERBS = frozenset("stack put place set pile".split())


class StackSkill:
    """Two blocks in the instruction, a stacking verb: pick the first and place it on the second."""

    def _blocks(self, instruction: str):
        words = re.findall(r"[a-z]+", instruction.lower())
        blocks = [m for m in mentions(words) if m.kind == "block"]
        if not (set(words) & STACK_VERBS) or len(blocks) != 2 or not ({"on", "onto", "atop"} & set(words)):
            return None
        return blocks

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """True for "stack / put / place the <block> on (top of) the <other block>"."""
        return self._blocks(instruction) is not None

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        """The pick-and-place lines (PlanningError when either block is missing or ambiguous in the scene)."""
        first, second = self._blocks(scene.instruction)
        obj, target = resolve_object(first, scene), resolve_object(second, scene)
        planner._check_inside(obj, scene)
        planner._check_inside(target, scene)
        return [f"# stack {obj.name!r} on {target.name!r}"] + planner._pick_and_place(obj, target, scene)


STACK = StackSkill()
