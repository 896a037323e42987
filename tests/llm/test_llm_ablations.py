"""The planner ablations: ``one_point``, ``no_obstacles`` and ``2d`` (plan in image pixels, then lift)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from llm_server import ok, to_pixels

from hiwe.errors import OutOfWorkspaceError, PlanningError, PlanValidationError
from hiwe.geometry.camera import deproject, project
from hiwe.geometry.image_view import with_view
from hiwe.planning.base import make_planner
from hiwe.planning.image2d import describe_scene_2d, lift_pixel, parse_and_lift, system_prompt_2d
from hiwe.planning.llm import ablate_scene
from hiwe.planning.prompt import build_messages
from hiwe.planning.protocol import parse_plan
from hiwe.types import ImageScene, ImageView, Waypoint

pytest.importorskip("openai")

K = np.array([[351.677, 0.0, 127.5], [0.0, 351.677, 127.5], [0.0, 0.0, 1.0]])
T = np.array([[0.0, 0.4226, -0.9063, 1.37], [1.0, 0.0, 0.0, 0.0], [0.0, -0.9063, -0.4226, 0.828], [0, 0, 0, 1.0]])


def planner(server, **kw):
    return make_planner("openai", **({"model": "m", "base_url": server.base_url, "cache": False,
                                      "retry_backoff_s": 0.01} | kw))


def user_text(server, i=0) -> str:
    return server.bodies[i]["messages"][1]["content"]


# -- one_point, no_obstacles ----------------------------------------------------------------------------------------


def test_one_point_lists_a_single_point_and_no_extent(chat_server, block_scene, good_plan):
    chat_server.script = [ok(good_plan)]
    planner(chat_server, ablation="one_point").plan(block_scene)
    user = user_text(chat_server)
    assert user.count("one point: (") == 2 and "size x" not in user and "points (" not in user
    reduced = ablate_scene(block_scene, "one_point")
    for full, one in zip(block_scene.objects, reduced.objects):
        assert one.points.shape == (1, 3) and np.all(one.extent == 0)
        assert any(np.allclose(one.points[0], p) for p in full.points)  # one of the object's own points
    assert "Obstacles (" in user  # obstacles stay


def test_no_obstacles_drops_the_obstacle_points(chat_server, block_scene, good_plan):
    chat_server.script = [ok(good_plan)]
    planner(chat_server, ablation="no_obstacles").plan(block_scene)
    user = user_text(chat_server)
    assert "Obstacles: none detected." in user
    stripped = replace(block_scene, obstacles=np.zeros((0, 3)))  # the same prompt as the agent's obstacles=False
    assert user == build_messages(stripped)[1]["content"]


# -- 2d ---------------------------------------------------------------------------------------------------------------


def _depth(block_xy=(0.4, -0.15), size=0.05, top=0.05) -> np.ndarray:
    """Depth of a table (z = 0) with a block's top face (z = top), seen by the camera K, T (256 x 256)."""
    vv, uu = np.mgrid[0:256, 0:256].astype(float)
    uv = np.column_stack([uu.ravel(), vv.ravel()])
    ray = deproject(uv, np.ones(len(uv)), K, T) - T[:3, 3]  # world displacement per metre of depth
    d_table = (0.0 - T[2, 3]) / ray[:, 2]
    d_top = (top - T[2, 3]) / ray[:, 2]
    hit = T[:3, 3] + d_top[:, None] * ray
    on_top = (np.abs(hit[:, 0] - block_xy[0]) <= size / 2) & (np.abs(hit[:, 1] - block_xy[1]) <= size / 2)
    depth = np.where(on_top, d_top, d_table)
    return depth.reshape(256, 256).astype(np.float32)


@pytest.fixture
def scene_2d(block_scene):
    depth = _depth()
    depth[:4, :] = np.nan  # a band with no depth (sky): pixels there cannot be lifted
    pts = {o.name: project(np.asarray(o.points), K, T)[0] for o in block_scene.objects}
    return with_view(block_scene, ImageView(camera="front", K=K, T_world_camera=T, depth=depth, points=pts))


def test_only_the_2d_ablation_declares_that_it_reads_the_image(chat_server):
    assert planner(chat_server, ablation="2d").reads_image
    assert not any(planner(chat_server, ablation=a).reads_image for a in ("none", "one_point", "no_obstacles"))


def test_an_image_scene_is_the_scene_plus_its_view(block_scene, scene_2d):
    assert isinstance(scene_2d, ImageScene) and scene_2d.view.camera == "front"
    assert scene_2d.objects is block_scene.objects and scene_2d.instruction == block_scene.instruction
    assert build_messages(scene_2d) == build_messages(block_scene)  # the 3D prompt ignores the view


def test_2d_prompt_has_pixels_not_3d_points(chat_server, scene_2d, good_plan):
    chat_server.script = [ok("PLAN:\n" + to_pixels(good_plan, scene_2d))]
    planner(chat_server, ablation="2d").plan(scene_2d)
    system, user = (m["content"] for m in chat_server.bodies[0]["messages"])
    assert "move U V Z" in system and system == system_prompt_2d()
    assert "256 x 256 pixels" in user and user.count("pixels (") == 2 and "points (" not in user
    for o in scene_2d.objects:  # no 3D coordinate of an object appears
        assert f"({o.points[0][0]:.3f}, {o.points[0][1]:.3f}" not in user
    assert "Obstacles (pixels" in user


def test_2d_plan_is_lifted_back_to_the_3d_plan(chat_server, scene_2d, good_plan):
    pixel_plan = to_pixels(good_plan, scene_2d)
    chat_server.script = [ok("PLAN:\n" + pixel_plan)]
    plan = planner(chat_server, ablation="2d").plan(scene_2d)
    want = parse_plan(good_plan, scene_2d.workspace)
    assert plan.raw_text == "PLAN:\n" + pixel_plan and len(plan.steps) == len(want.steps)
    for a, b in zip(plan.steps, want.steps):
        assert type(a) is type(b)
        if isinstance(a, Waypoint):
            np.testing.assert_allclose(a.position, b.position, atol=0.006)  # pixel rounding and depth sampling
            assert (a.linear, a.grasp, a.yaw_deg) == (b.linear, b.grasp, b.yaw_deg)


def test_lift_pixel_inverts_projection(scene_2d):
    p = np.array([0.30, 0.10, 0.0])
    uv = project(p[None], K, T)[0][0]
    np.testing.assert_allclose(lift_pixel(scene_2d.view, uv), p, atol=2e-3)
    assert lift_pixel(scene_2d.view, np.array([100.0, 1.0])) is None  # no depth there


@pytest.mark.parametrize(("answer", "error", "match"), [
    ("move 300 100 0.2", OutOfWorkspaceError, "outside the 256 x 256 image"),
    ("move 100 1 0.2", PlanValidationError, "sees no surface"),
    ("open\nmove 128 200 0.9", OutOfWorkspaceError, "after lifting the pixels to 3D: step 2.*z = 0.900"),
])
def test_2d_bad_pixels_are_typed_errors(scene_2d, answer, error, match):
    with pytest.raises(error, match=match) as info:
        parse_and_lift(answer, scene_2d)
    assert info.value.step == answer.count("\n") + 1


def test_2d_error_is_fed_back_then_corrected(chat_server, scene_2d, good_plan):
    chat_server.script = [ok("PLAN:\nmove 400 100 0.2"), ok("PLAN:\n" + to_pixels(good_plan, scene_2d))]
    plan = planner(chat_server, ablation="2d").plan(scene_2d)
    assert len(plan.waypoints) == 6
    assert "outside the 256 x 256 image" in chat_server.bodies[1]["messages"][3]["content"]


def test_2d_needs_the_view(block_scene):
    assert not isinstance(block_scene, ImageScene)
    with pytest.raises(PlanningError):
        describe_scene_2d(block_scene)
    with pytest.raises(PlanningError):
        parse_and_lift("move 128 200 0.1", block_scene)
    from hiwe.errors import ConfigError

    with pytest.raises(ConfigError, match="text protocol"):
        make_planner("openai", model="m", base_url="http://127.0.0.1:9/v1", ablation="2d",
                     response_format="json_object")
