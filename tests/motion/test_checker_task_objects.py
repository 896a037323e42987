"""CollisionChecker on a task scene: static (mocap) objects are where the episode put them, and a held object may
slide along what it touched when grasped but not into anything new."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.motion import collision
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.ik import solve_ik
from hiwe.motion.plan_executor import execute_plan
from hiwe.sim.world import WorldConfig
from hiwe.tasks.base import Task
from hiwe.types import Plan


@pytest.fixture(scope="module")
def jenga():
    env = TaskEnv("play_jenga", WorldConfig(grasp_mode="attach"))
    yield env
    env.close()


def test_static_mocap_objects_are_checked_at_their_episode_pose(jenga):
    jenga.reset(1)
    w = jenga.world
    tower, _ = jenga.task.pose_of(w, "jenga tower")  # the root, placed per episode (not the model's default pose)
    T = w.tcp_pose()
    T[:3, 3] = tower + np.array([0.0, 0.0, 0.12])  # the TCP inside the tower
    q = solve_ik(w.model, T, w.q, rng=0, allow_flip=True)
    why = CollisionChecker(w).collisions(q)
    assert any("jenga tower" in a + b for a, b, _ in why), why


def _held_brick(env):
    """The brick welded in the hand (attach mode), lifted 0.3 mm off the layer it rested on."""
    env.reset(1)
    w = env.world
    plan = env.task.reference_plan(w)
    execute_plan(w, Plan(plan.steps[:4]), rng=np.random.default_rng(0))  # open, pre-grasp, grasp, close
    p = w.tcp_pose()[:3, 3] + [0.0, 0.0, 0.0003]
    execute_plan(w, Task.plan_from_lines([f"move {p[0]:.5f} {p[1]:.5f} {p[2]:.5f} linear"]),
                 rng=np.random.default_rng(0))
    assert w.attached == "protruding block"
    return w


def _moved(w, dz):
    T = w.tcp_pose()
    T[2, 3] += dz
    return solve_ik(w.model, T, w.q, rng=0)


def test_a_held_brick_may_slide_on_the_layer_it_rests_on_but_not_rise_into_the_one_above(jenga, monkeypatch):
    w = _held_brick(jenga)
    c = CollisionChecker(w, ignore_movable=True)
    brick = w.entity_ids["protruding block"]
    assert c.attached_entities == {brick}
    assert c.is_valid(_moved(w, -0.002))  # pressed 2 mm into layer 3, 0.3 mm below it
    up = _moved(w, 0.007)  # layer 5 is 4.6 mm above the brick
    assert not c.is_valid(up)
    assert any("jenga tower" in a + b for a, b, _ in c.collisions(up))
    monkeypatch.setattr(collision, "HELD_TOUCH", 0.0)  # without the rule, a brick just off layer 3 may not touch it
    assert not CollisionChecker(w, ignore_movable=True).is_valid(_moved(w, -0.002))
