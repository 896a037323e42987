"""Attach mode welds only after the fingers have closed on the object (as RLBench does), never on the command."""

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.motion.plan_executor import execute_plan
from hiwe.sim.world import WorldConfig
from hiwe.types import Plan


@pytest.fixture()
def at_grasp():
    """pick_and_lift in attach mode, seed 0, the fingers open around the block (the reference plan's first 3 steps)."""
    env = TaskEnv("pick_and_lift", WorldConfig(grasp_mode="attach"))
    env.reset(0)
    plan = env.task.reference_plan(env.world)
    execute_plan(env.world, Plan(plan.steps[:3]), rng=np.random.default_rng(0))
    yield env
    env.close()


def test_the_weld_waits_until_the_fingers_have_closed_on_the_object(at_grasp):
    w = at_grasp.world
    assert w.finger_width() > 0.07
    w.set_gripper(False)
    assert w.attached is None  # not at the moment close is commanded
    w.step(5)
    assert w.attached is None and w.finger_width() > 0.06  # still closing
    for _ in range(500):
        w.step(1)
        if w.attached:
            break
    assert w.attached == "red block"
    # welded with the fingers on the block: closed to about its width (not 0, not open)
    assert 0.02 < w.finger_width() < 0.06


def test_an_object_the_fingers_did_not_close_on_is_not_welded(at_grasp):
    w = at_grasp.world
    p, _ = at_grasp.task.pose_of(w, "red block")
    w.set_gripper(False)
    at_grasp.task.place(w, "red block", p + np.array([0.15, 0.0, 0.0]))  # out of the hand before they close
    w.step(600)  # the fingers close on nothing and stop
    assert w.finger_width() < 0.01
    assert w.attached is None
