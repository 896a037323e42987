"""CollisionChecker: agrees with MuJoCo's full contact computation, snapshots, ignores, margins, held objects."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from motion_scenes import BLOCK_POS, POSE_A, build_world

from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.executor import actuate_gripper
from hiwe.motion.ik import fk, solve_ik
from hiwe.sim.world import HOME_Q


def _top_down_q(world, xyz, yaw_deg=0.0):
    return solve_ik(world.model, pose(gripper_rotation([0, 0, -1], yaw_deg), xyz), HOME_Q)


def test_home_is_valid_and_limits_are_enforced(bare_world):
    c = CollisionChecker(bare_world)
    assert c.is_valid(HOME_Q)
    q = HOME_Q.copy()
    q[3] = 0.0  # joint 4's upper limit is -0.0698
    assert not c.is_valid(q)
    assert c.collisions(q)[0][:2] == ("joint4", "limit")


def test_gripper_inside_the_table_is_invalid_and_named(bare_world):
    c = CollisionChecker(bare_world)
    q = _top_down_q(bare_world, [0.5, 0.0, -0.03])
    assert not c.is_valid(q)
    assert any("table" in a + b for a, b, _ in c.collisions(q))


def test_agrees_with_mj_forward_on_random_configurations():
    world = build_world(block=True)
    c = CollisionChecker(world)
    m, d = world.model, mujoco.MjData(world.model)
    d.qpos[:] = world.data.qpos
    lo, hi = world.joint_limits.T
    gen = np.random.default_rng(7)
    n_invalid = 0
    for q in gen.uniform(lo, hi, size=(400, 7)):
        d.qpos[world.arm_qpos] = q
        mujoco.mj_forward(m, d)
        robot = world.geom_entity[d.contact.geom] == 1
        colliding = bool(np.any(robot.any(axis=1) & (d.contact.dist < 0)))
        assert c.is_valid(q) == (not colliding)
        n_invalid += colliding
    assert 20 < n_invalid < 380  # both outcomes exercised


def test_snapshot_is_private(bare_world):
    bare_world.reset_robot(HOME_Q)
    qpos = bare_world.data.qpos.copy()
    c = CollisionChecker(bare_world)
    q_bad = _top_down_q(bare_world, [0.5, 0.0, -0.03])
    c.is_valid(q_bad)
    np.testing.assert_array_equal(bare_world.data.qpos, qpos)
    np.testing.assert_array_equal(c.q_snapshot, HOME_Q)


def test_ignore_entities_and_margin(wall_world):
    q_in_wall = _top_down_q(wall_world, [0.45, 0.0, 0.2])
    assert not CollisionChecker(wall_world).is_valid(q_in_wall)
    assert CollisionChecker(wall_world, ignore_entities={"wall"}).is_valid(q_in_wall)
    with pytest.raises(KeyError):
        CollisionChecker(wall_world, ignore_entities={"no such thing"})
    # 4 cm above the top of the wall: clear, but not with 5 cm of clearance demanded.
    q_above = _top_down_q(wall_world, [0.45, 0.0, 0.30 + 0.04 + 0.01])
    assert CollisionChecker(wall_world).is_valid(q_above)
    assert not CollisionChecker(wall_world, margin=-0.05).is_valid(q_above)


def test_ignore_movable_ignores_free_bodies_only():
    world = build_world(block=True)
    world.step(100)
    x, y, _ = BLOCK_POS
    q_in_block = _top_down_q(world, [x, y + 0.04, 0.03])  # fingers closing along y: one finger inside the block
    assert not CollisionChecker(world).is_valid(q_in_block)
    assert CollisionChecker(world, ignore_movable=True).is_valid(q_in_block)
    q_in_table = _top_down_q(world, [0.55, -0.1, -0.03])
    assert not CollisionChecker(world, ignore_movable=True).is_valid(q_in_table)


def test_held_object_is_attached_and_checked():
    world = build_world(block=True)
    x, y, z = BLOCK_POS
    q_grasp = _top_down_q(world, [x, y, z])
    world.reset_robot(q_grasp)
    world.step(100)
    assert CollisionChecker(world).is_valid(q_grasp)
    actuate_gripper(world, False)
    assert 0.04 < world.finger_width() < 0.06  # closed on the 5 cm block
    c = CollisionChecker(world)
    assert c.attached_entities == {world.entity_ids["block"]}
    assert c.is_valid(world.q)  # the fingers' contacts with the held block are initial ones
    block = world.model.body("obj/block/0").id
    q_up = _top_down_q(world, [x, y, z + 0.15])
    assert c.is_valid(q_up)
    assert c.data.xpos[block][2] > z + 0.14  # the block rode along with the hand
    q_down = solve_ik(world.model, fk(world.model, world.q) @ pose(np.eye(3), [0, 0, 0.02]), world.q)
    assert not c.is_valid(q_down)  # pushing the held block 2 cm into the table
    assert any("table" in a + b for a, b, _ in c.collisions(q_down))
    # Unattached, the block would stay behind and the arm could move through where it is carried.
    assert CollisionChecker(world, attach=()).attached_entities == frozenset()


def test_throughput_is_reasonable(wall_world):
    c = CollisionChecker(wall_world)
    q0 = solve_ik(wall_world.model, POSE_A, HOME_Q)
    qs = q0 + np.random.default_rng(0).normal(0.0, 0.2, size=(2000, 7))
    import time

    t = time.perf_counter()
    for q in qs:
        c.is_valid(q)
    rate = len(qs) / (time.perf_counter() - t)
    assert rate > 5000, f"{rate:.0f} checks/s"  # ~30-40 k/s measured; generous for a loaded CI machine
