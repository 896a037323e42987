"""Plan refinement by grasps: the grasp waypoint takes HGM's pose, its pre-grasp moves onto the approach line."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.errors import PlanValidationError
from hiwe.geometry.rotations import yaw_of
from hiwe.grasping.hgm import HGM, HGMConfig
from hiwe.grasping.refine import PREGRASP_RANGE, grasp_steps, refine_plan
from hiwe.types import GripperCommand, Plan, SceneDescription, Waypoint, Workspace

RED = (220, 0, 0)
CENTER, SIZE = (0.45, 0.0, 0.025), (0.05, 0.05, 0.05)
DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture
def cube(scenes):
    cloud = scenes.merge(scenes.table_plane(center=CENTER[:2]), scenes.box_surface(CENTER, SIZE, RED),
                         without_table_under=[(CENTER, SIZE)])
    obj = scenes.box_object("cube", CENTER, SIZE)
    scene = SceneDescription("pick up the cube", (obj,), np.zeros((0, 3)), Workspace(), True, np.zeros(3))
    return scene, cloud


def _plan(pre_z: float = 0.15, grasp: str = "cube") -> Plan:
    return Plan((
        GripperCommand.OPEN,
        Waypoint(np.array([0.40, 0.05, pre_z]), DOWN, 0.0),
        Waypoint(np.array([0.45, 0.0, 0.02]), DOWN, 0.0, linear=True, grasp=grasp),
        GripperCommand.CLOSE,
        Waypoint(np.array([0.45, 0.0, 0.15]), linear=True),
    ), raw_text="the planner's text")


def test_grasp_waypoint_and_pregrasp_take_hgm_pose(cube):
    scene, cloud = cube
    plan = _plan()
    refined, grasps = refine_plan(plan, scene, cloud, HGM(), np.random.default_rng(5))
    assert grasp_steps(plan) == [2] and len(grasps) == 1 and refined.raw_text == plan.raw_text
    want = HGM().grasp(scene.objects[0], cloud, preferred_approach=DOWN, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(grasps[0].pose, want.pose)  # the same draws from the same generator
    R, p = want.pose[:3, :3], want.pose[:3, 3]
    g = refined.steps[2]
    np.testing.assert_array_equal(g.position, p)
    np.testing.assert_array_equal(g.approach, R[:, 2])
    assert g.yaw_deg == yaw_of(R) and g.linear and g.grasp == "cube"
    # The pre-grasp: on the approach line, as far back as the planned one was from the planned grasp (clipped).
    d = float(np.clip(np.linalg.norm(plan.steps[1].position - plan.steps[2].position), *PREGRASP_RANGE))
    pre = refined.steps[1]
    np.testing.assert_allclose(pre.position, p - R[:, 2] * d)
    np.testing.assert_array_equal(pre.approach, R[:, 2])
    assert pre.yaw_deg == yaw_of(R)
    assert refined.steps[0] is plan.steps[0] and refined.steps[3:] == plan.steps[3:]  # the rest untouched


def test_a_pregrasp_outside_the_workspace_stays_as_planned(cube):
    scene, cloud = cube
    plan = _plan(pre_z=0.75)  # 0.73 m above the grasp: clipped to 0.20 m back, but kept; then checked
    low_box = SceneDescription(scene.instruction, scene.objects, scene.obstacles,
                               Workspace(high=(0.75, 0.45, 0.10)), True, np.zeros(3))
    refined, _ = refine_plan(plan, low_box, cloud, HGM(), np.random.default_rng(0))
    assert refined.steps[1] is plan.steps[1]


def test_no_grasp_waypoint_leaves_the_plan_and_needs_no_cloud(cube):
    scene, _ = cube
    plan = Plan((GripperCommand.OPEN, Waypoint(np.array([0.4, 0.0, 0.2]))))
    assert refine_plan(plan, scene, None, HGM(), None) == (plan, [])


def test_grasping_an_object_that_is_not_in_the_scene_is_a_plan_error(cube):
    scene, cloud = cube
    with pytest.raises(PlanValidationError):
        refine_plan(_plan(grasp="mug"), scene, cloud, HGM(), np.random.default_rng(0))
    # Without target points HGM needs no object: it grasps whatever stands on the table.
    _, grasps = refine_plan(_plan(grasp="mug"), scene, cloud, HGM(HGMConfig(use_points=False)),
                            np.random.default_rng(0))
    assert len(grasps) == 1
