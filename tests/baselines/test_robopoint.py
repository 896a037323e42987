"""The RoboPoint-style baseline: the pointer's lifted points, one fixed primitive, the same motion stack."""

from __future__ import annotations

import numpy as np
import pytest
from episodes import run

from hiwe.baselines.robopoint import PrimitivePlanner, RoboPointAgent, pointed_state
from hiwe.errors import PlanningError
from hiwe.pipeline import AgentConfig, make_agent
from hiwe.types import GripperCommand, SceneDescription, SceneObject, Workspace


def _scene(instruction: str) -> SceneDescription:
    block = np.array([[0.40, 0.00, 0.05], [0.42, 0.02, 0.05], [0.44, 0.00, 0.05], [0.42, -0.02, 0.05]])
    target = np.array([[0.40, -0.20, 0.001], [0.45, -0.20, 0.001], [0.42, -0.17, 0.001]])
    objs = tuple(SceneObject(name=n, points=p, center=(p.min(0) + p.max(0)) / 2, extent=p.max(0) - p.min(0))
                 for n, p in (("block", block), ("target", target)))
    return SceneDescription(instruction=instruction, objects=objs, obstacles=np.zeros((0, 3)),
                            workspace=Workspace(), gripper_open=True, tcp_position=np.array([0.3, 0.0, 0.3]))


def _kinds(plan) -> list[str]:
    return [s.value if isinstance(s, GripperCommand) else "move" for s in plan.steps]


def test_the_instruction_picks_one_fixed_primitive_over_the_pointed_points():
    planner = PrimitivePlanner()
    pick = planner.plan(_scene("pick up the block"))
    assert pick.raw_text.startswith("# robopoint fixed primitive: pick 'block'")
    assert _kinds(pick) == ["open", "move", "move", "close", "move"]
    # the grasp: the centre of the box of the pointed points (bottom on the table), at half its height
    grasp = pick.steps[2]
    np.testing.assert_allclose(grasp.position, [0.42, 0.0, 0.025], atol=1e-4)
    place = planner.plan(_scene("put the block on the target"))
    assert "place it on 'target'" in place.raw_text.splitlines()[0]
    push = planner.plan(_scene("slide the block onto the target"))
    assert "push 'block' onto 'target'" in push.raw_text.splitlines()[0]
    assert _kinds(push)[0] == "close"
    with pytest.raises(PlanningError, match="no fixed primitive"):
        planner.plan(_scene("open the box lid"))


def test_a_pointed_object_rests_on_the_table():
    s = pointed_state(_scene("x").objects[0])
    assert s.lo[2] == 0.0 and s.hi[2] == pytest.approx(0.05)
    assert s.reach([1.0, 0.0]) == pytest.approx(0.02)  # the farthest pointed point ahead of the centre


@pytest.mark.slow
@pytest.mark.parametrize("task", ["put_block", "push_block"])
def test_robopoint_completes_a_task_with_the_lite_pointer(task):
    agent = make_agent(AgentConfig(policy="robopoint"))
    assert isinstance(agent, RoboPointAgent)
    res, art = run(agent, task, 0)
    assert res.success, res.failure_reason
    assert res.info["policy"] == "robopoint" and res.info["plan_text"].startswith("# robopoint fixed primitive")
    assert art.grasps == []  # no HGM: the primitive grasps where the points are


@pytest.mark.slow
def test_a_task_without_a_primitive_fails_in_the_plan_stage():
    res, _ = run(make_agent(AgentConfig(policy="robopoint")), "open_box", 1)
    assert not res.success and res.failure.stage == "plan"
    assert "no fixed primitive" in res.failure.message
