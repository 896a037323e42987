"""Rules skill ``stack``: two named blocks and a stacking verb -> pick the first, place it on the second."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.errors import PlanningError
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills.stack import STACK
from hiwe.types import GripperCommand


@pytest.mark.parametrize("instruction", ["stack the red cube on the green cube",
                                         "put the red cube on top of the green cube",
                                         "place the red cube onto the green cube"])
def test_stack_places_the_first_block_on_the_second(scenes, instruction):
    red, green = scenes.cube("red cube", (0.50, -0.05), 0.04), scenes.cube("green cube", (0.58, 0.05), 0.05)
    sc = scenes.scene(instruction, (red, green))
    assert STACK.matches(instruction, sc)
    plan = RulesPlanner().plan(sc)
    assert "skill stack" in plan.raw_text
    wps = plan.waypoints
    assert wps[1].grasp == "red cube"
    np.testing.assert_allclose(wps[1].position[:2], red.center[:2], atol=1e-3)
    opens = [i for i, s in enumerate(plan.steps) if s == GripperCommand.OPEN]
    place = plan.steps[opens[-1] - 1]
    np.testing.assert_allclose(place.position[:2], green.center[:2], atol=1e-3)
    # the carried block's bottom (grasp height below the TCP) ends 1 cm above the green block's top
    grasp_z = wps[1].position[2]
    assert place.position[2] - grasp_z == pytest.approx(0.05 + 0.01, abs=1e-3)


def test_stack_leaves_other_instructions_alone(scenes):
    sc = scenes.scene("put the red block on the target", (scenes.cube("red block", (0.5, 0.0)),))
    assert not STACK.matches(sc.instruction, sc)
    assert not STACK.matches("pick up the red cube", sc)


def test_stack_names_a_missing_block(scenes):
    sc = scenes.scene("stack the red cube on the blue cube", (scenes.cube("red cube", (0.5, 0.0)),))
    with pytest.raises(PlanningError, match="blue cube"):
        RulesPlanner().plan(sc)
