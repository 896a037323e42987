"""PerceivedChecker: plans in the perceived world are collision-free in the true scene; table, self-collision,
attached objects, ignored objects; checks per second against the MuJoCo checker (printed, not asserted)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hiwe.geometry.camera import frame_to_points
from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.ik import solve_ik
from hiwe.motion.planner import densify, plan_joint_path
from hiwe.sim.world import HOME_Q, WorldBuilder
from hiwe.world.checker import PerceivedChecker
from hiwe.world.occupancy import OccupancyGrid
from hiwe.world.robot_model import RobotModel

BLOCK = (0.35, 0.15, 0.025)  # a free 5 cm cube on the table
A, B = [0.45, -0.2, 0.10], [0.45, 0.2, 0.10]  # top-down TCP positions either side of the wall at x = 0.45


def _top_down(world, xyz, yaw=0.0, is_valid=None):
    return solve_ik(world.model, pose(gripper_rotation([0, 0, -1], yaw), xyz), HOME_Q, is_valid=is_valid)


@pytest.fixture(scope="module")
def scene():
    """The true world (a 30 x 2 x 30 cm wall and the block), the perceived grid built from its rendered depth,
    and the robot's model. Test-only ground truth: the renderer's segmentation drops the robot's pixels (the
    self-filter's job) and labels the block's points (the segmentation stage's job)."""
    b = WorldBuilder()
    b.add_body("wall", pos=[0.45, 0.0, 0.15]).add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.01, 0.15])
    body = b.add_body("block", pos=list(BLOCK))
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025] * 3, mass=0.125)
    world = b.build()
    world.step(50)
    cloud, block = [], []
    for cam in world.cameras:
        f = world.render(cam, segmentation=True)
        p, _, uv = frame_to_points(f)
        ids = f.segmentation[uv[:, 1], uv[:, 0]]
        named = {v: k for k, v in f.id_to_name.items()}
        cloud.append(p[ids != named["robot"]])
        block.append(p[ids == named["block"]])
    grid = OccupancyGrid(np.vstack(cloud), objects={"block": np.vstack(block)}, voxel=0.01)
    yield world, grid, RobotModel()
    world.close()


def _checker(scene, q=None, width=None, **kw):
    world, grid, robot = scene
    return PerceivedChecker(grid, robot, world.q if q is None else q,
                            world.finger_width() if width is None else width, **kw)


def test_plan_around_the_perceived_wall_is_collision_free_in_the_true_scene(scene):
    world = scene[0]
    c = _checker(scene)
    qa, qb = _top_down(world, A, is_valid=c.is_valid), _top_down(world, B, is_valid=c.is_valid)
    assert not c.is_segment_valid(qa, qb)  # the straight joint path goes through the wall
    traj = plan_joint_path(c, qa, qb, timeout_s=5.0, seed=0)
    assert traj.planner == "rrtconnect"
    true = CollisionChecker(world)
    dense = densify(traj.q, 0.005)
    bad = [true.collisions(q) for q in dense if not true.is_valid(q)]
    assert not bad, bad[:3]


def test_never_valid_where_the_true_scene_collides(scene):
    world = scene[0]
    c, true = _checker(scene), CollisionChecker(world)
    lo, hi = world.joint_limits.T
    Q = np.random.default_rng(0).uniform(lo, hi, (600, 7))
    ours = np.array([c.is_valid(q) for q in Q])
    truth = np.array([true.is_valid(q) for q in Q])
    assert 50 < truth.sum() < 550
    assert not np.any(ours & ~truth)  # never valid where the true scene collides
    assert np.mean(~ours & truth) < 0.05  # conservative, but rarely (the infinite plane, the clearance)


def test_arm_in_the_table_or_in_itself_is_invalid(scene):
    world = scene[0]
    c = _checker(scene, q=HOME_Q)
    assert c.is_valid(HOME_Q) and c.collisions(HOME_Q) == []
    q_low = _top_down(world, [0.6, -0.3, -0.02])
    assert not c.is_valid(q_low)
    assert any(what == "the table plane" for _, what, _ in c.collisions(q_low))
    # Self-collision: wherever the true checker sees two robot links touch, ours refuses too.
    true = CollisionChecker(world)
    lo, hi = world.joint_limits.T
    selfhits = 0
    for q in np.random.default_rng(1).uniform(lo, hi, (400, 7)):
        robot_pairs = [(a, b) for a, b, _ in true.collisions(q) if a.startswith("panda/") and b.startswith("panda/")]
        if robot_pairs:
            selfhits += 1
            assert not c.is_valid(q)
            assert any(b.startswith("panda/") for _, b, _ in c.collisions(q))
    assert selfhits >= 5
    q = HOME_Q.copy()
    q[3] = 0.0  # beyond joint 4's upper limit
    assert c.collisions(q)[0][:2] == ("joint4", "limit")


def test_attached_object_moves_with_the_hand_and_detach_restores_the_grid(scene):
    world, grid, robot = scene
    q_grasp = _top_down(world, BLOCK)
    c = _checker(scene, q=q_grasp, width=0.05)
    fresh = _checker(scene, q=q_grasp, width=0.05)
    q_place = _top_down(world, [0.6, -0.3, 0.015])  # fingertips 7 mm above the table: fine for an empty hand
    assert c.is_valid(q_place)
    obj = c.attach("block")
    assert obj.points.shape[0] > 20
    for q in [q_grasp, _top_down(world, [0.4, 0.1, 0.3], yaw=40.0), q_place]:
        robot.set_state(q, 0.05)
        T = robot.hand_pose()
        np.testing.assert_allclose(c.attached_points(q), obj.points @ T[:3, :3].T + T[:3, 3], atol=1e-9)
    # The carried block hangs 2.5 cm below the fingertips' centre: it would go through the table.
    assert not c.is_valid(q_place)
    assert any(a == "held block" and b == "the table plane" for a, b, _ in c.collisions(q_place))
    c.detach()
    lo, hi = world.joint_limits.T
    probes = np.vstack([np.random.default_rng(2).uniform(lo, hi, (150, 7)), [q_grasp, q_place]])
    assert [c.is_valid(q) for q in probes] == [fresh.is_valid(q) for q in probes]


def test_the_gripper_may_touch_ignored_objects_only(scene):
    world = scene[0]
    q_in = _top_down(world, [BLOCK[0], BLOCK[1], 0.03])  # closed fingers inside the block's voxels
    assert not _checker(scene, q=HOME_Q, width=0.0).is_valid(q_in)
    assert _checker(scene, q=HOME_Q, width=0.0, ignore_objects={"block"}).is_valid(q_in)
    with pytest.raises(KeyError):
        _checker(scene, ignore_objects={"no such object"})
