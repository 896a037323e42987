"""Rules skills of the object tasks (jenga, umbrella, knife, mustard, cup): footprint fitting, instruction routing
among all registered skills, and plans written from scenes lifted out of the tasks' own renders."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.planning.rules import RULE_SKILLS, RulesPlanner
from hiwe.planning.skills._tabletop import rectangle_orientation, snap_direction
from hiwe.types import SceneDescription, SceneObject, Workspace

SKILL_OF = {"play_jenga": "jenga_pull", "insert_block": "jenga_insert", "take_umbrella": "umbrella",
            "put_knife": "knife", "sort_mustard": "mustard", "pickup_cup": "cup"}


def _outline(rng, angle_deg, size=(0.2, 0.12), per_side=3, noise=0.0005):
    """Points on each side of a rectangle turned by ``angle_deg`` (as a pointer's points on a box's outline)."""
    hx, hy = size[0] / 2, size[1] / 2
    pts = []
    for _ in range(per_side):
        sx, sy = rng.uniform(-hx, hx), rng.uniform(-hy, hy)
        pts += [(sx, -hy), (sx, hy), (-hx, sy), (hx, sy)]
    a = np.deg2rad(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.asarray(pts) @ R.T + [0.4, 0.1] + rng.normal(0, noise, (len(pts), 2))


def test_rectangle_orientation_recovers_a_turned_box_from_outline_points():
    rng = np.random.default_rng(0)
    for angle in rng.uniform(-180, 180, 20):
        got = rectangle_orientation(_outline(rng, angle))
        err = (got - angle + 45.0) % 90.0 - 45.0  # sides repeat every 90 degrees
        assert abs(err) < 2.0, (angle, got)
    u = snap_direction(np.array([0.9, 0.5]), 30.0)  # sides at 30 + k 90 degrees: 30 is nearest to atan2(.5, .9)
    assert np.allclose(u, [np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0])


def _scene(instruction: str, names: tuple[str, ...]) -> SceneDescription:
    objs = tuple(SceneObject(n, np.array([[0.4, 0.0, 0.05 + 0.01 * i]]), np.array([0.4, 0.0, 0.05]),
                             np.zeros(3)) for i, n in enumerate(names))
    return SceneDescription(instruction, objs, np.zeros((0, 3)), Workspace(), True, np.zeros(3))


@pytest.mark.parametrize("task", sorted(SKILL_OF))
def test_every_instruction_reaches_its_tasks_skill_first(task):
    from hiwe.tasks import TASKS

    t = TASKS.get(task)
    names = t.relevant_objects
    for instruction in t.instructions:
        scene = _scene(instruction, names)
        first = next((n for n in RULE_SKILLS.names() if RULE_SKILLS.get(n).matches(instruction, scene)), None)
        assert first == SKILL_OF[task], f"{instruction!r} -> {first}"


@pytest.mark.parametrize("task", sorted(SKILL_OF))
def test_skills_plan_from_the_tasks_lifted_scenes(task):
    from hiwe.env import TaskEnv
    from hiwe.geometry.lifting import lift_scene
    from hiwe.perception.oracle import OraclePointer

    env = TaskEnv(task)
    try:
        instruction = env.reset(0)
        obs = env.world.observe(instruction)
        pointed = OraclePointer(env.task.relevant_objects).point(obs.cameras["front"], instruction)
        scene = lift_scene(obs, pointed, Workspace())
        text = RulesPlanner().plan_text(scene)
        plan = RulesPlanner().plan(scene)
    finally:
        env.close()
    assert text.startswith(f"# rules planner: skill {SKILL_OF[task]}")
    grasps = [w.grasp for w in plan.waypoints if w.grasp]
    if task == "insert_block":
        assert grasps == []  # a push with closed fingers
    else:
        assert grasps == [env.task.relevant_objects[0]]
