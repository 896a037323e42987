"""Planning and execution: straight segments, RRTConnect around a wall, bad endpoints, linear moves, tracking."""

from __future__ import annotations

import numpy as np
import pytest
from motion_scenes import POSE_A, POSE_B, build_world

from hiwe.errors import ExecutionError, IKError, MotionPlanningError
from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.executor import actuate_gripper, execute_trajectory, time_parameterize
from hiwe.motion.ik import fk, pose_error, solve_ik
from hiwe.motion.planner import plan_joint_path, plan_linear_path
from hiwe.sim.world import HOME_Q
from hiwe.types import Trajectory


@pytest.fixture(scope="module")
def wall_problem():
    world = build_world(wall=True)
    checker = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=checker.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=checker.is_valid)
    return world, checker, qa, qb


def _max_step(q: np.ndarray) -> float:
    return float(np.max(np.abs(np.diff(q, axis=0))))


def test_free_space_uses_the_straight_segment(bare_world):
    c = CollisionChecker(bare_world)
    q_goal = solve_ik(bare_world.model, POSE_A, HOME_Q)
    traj = plan_joint_path(c, HOME_Q, q_goal)
    assert traj.planner == "linear-joint"
    np.testing.assert_array_equal(traj.q[0], HOME_Q)
    np.testing.assert_allclose(traj.q[-1], q_goal, rtol=0, atol=1e-12)  # to the last bit on one CPU, not on another
    assert _max_step(traj.q) <= 0.02 + 1e-12


def test_rrtconnect_goes_around_the_wall(wall_problem):
    world, checker, qa, qb = wall_problem
    assert not checker.is_segment_valid(qa, qb, 0.02)  # the straight segment is blocked
    traj = plan_joint_path(checker, qa, qb, seed=3)
    assert traj.planner == "rrtconnect"
    np.testing.assert_array_equal(traj.q[0], qa)
    np.testing.assert_array_equal(traj.q[-1], qb)
    fresh = CollisionChecker(world)
    assert fresh.is_path_valid(traj.q, resolution=0.01)
    # Reproducible from the seed; another seed explores differently.
    again = plan_joint_path(checker, qa, qb, seed=3)
    np.testing.assert_array_equal(again.q, traj.q)
    other = plan_joint_path(checker, qa, qb, seed=4)
    assert other.q.shape != traj.q.shape or not np.array_equal(other.q, traj.q)


@pytest.mark.parametrize("which", ["start", "goal"])
def test_invalid_endpoint_is_named(wall_problem, which):
    world, checker, qa, qb = wall_problem
    q_in_wall = solve_ik(world.model, pose(gripper_rotation([0, 0, -1]), [0.45, 0.0, 0.2]), HOME_Q)
    start, goal = (q_in_wall, qb) if which == "start" else (qa, q_in_wall)
    with pytest.raises(MotionPlanningError, match=f"^{which} configuration is invalid: .*wall"):
        plan_joint_path(checker, start, goal)


def test_no_path_in_the_time_budget_raises():
    world = build_world(wall=True)
    c = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=c.is_valid)
    with pytest.raises(MotionPlanningError, match="no collision-free path"):
        plan_joint_path(c, qa, qb, timeout_s=1e-6)


def test_time_parameterization_limits_and_rest():
    path = np.array([HOME_Q, HOME_Q + 0.5, HOME_Q + [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, -0.3], HOME_Q])
    dt = 0.002
    q_ref, qd_ref = time_parameterize(path, dt, max_joint_speed=1.0, max_joint_accel=3.0)
    assert np.max(np.abs(qd_ref)) <= 1.0 + 1e-9
    assert np.max(np.abs(np.diff(q_ref, axis=0))) / dt <= 1.0 + 1e-4  # (up to the final rescale to the end)
    np.testing.assert_array_equal(q_ref[-1], path[-1])
    assert np.max(np.abs(q_ref[0] - path[0])) < 1e-3 and np.max(np.abs(qd_ref[0])) < 0.05
    # The interior rows are passed through (not cut) ...
    for p in path[1:-1]:
        assert np.min(np.max(np.abs(q_ref - p), axis=1)) < 2e-3
    # ... without stopping there.
    speed = np.max(np.abs(qd_ref), axis=1)
    assert np.all(speed[200:-200] > 0.01)


def test_execute_around_the_wall_tracks_and_settles():
    world = build_world(wall=True)
    c = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=c.is_valid)
    world.reset_robot(qa)
    traj = plan_joint_path(CollisionChecker(world), qa, qb, seed=1)
    assert traj.planner == "rrtconnect"
    wall = set(np.flatnonzero(world.geom_entity == world.entity_ids["wall"]).tolist())
    hits = []
    frames = []

    def on_step(w):
        frames.append(w.data.time)
        for g1, g2 in w.data.contact.geom:
            if {int(g1), int(g2)} & wall and 1 in (w.geom_entity[g1], w.geom_entity[g2]):
                hits.append(w.data.time)

    sim_s = execute_trajectory(world, traj, on_step=on_step, frame_every=5)
    assert not hits
    assert np.max(np.abs(world.q - qb)) < 0.02
    assert np.max(np.abs(world.data.qvel[world.arm_dof])) < 1e-2  # at rest
    assert sim_s == pytest.approx(world.data.time, abs=1e-9)
    assert len(frames) >= int(sim_s / world.model.opt.timestep) // 5


def test_top_down_pose_reached_by_ik_plan_execute():
    world = build_world(wall=True)
    target = pose(gripper_rotation([0, 0, -1], 30.0), [0.55, 0.25, 0.05])
    c = CollisionChecker(world)
    q_goal = solve_ik(world.model, target, world.q, allow_flip=True, is_valid=c.is_valid)
    traj = plan_joint_path(c, world.q, q_goal)
    T_goal = fk(world.model, q_goal)  # the target or, with allow_flip, the target turned by pi about its approach
    assert np.linalg.norm(T_goal[:3, 3] - target[:3, 3]) < 1e-3 and T_goal[:3, 2] @ target[:3, 2] > 0.9998
    assert abs(abs(T_goal[:3, 0] @ target[:3, 0]) - 1.0) < 1e-3
    execute_trajectory(world, traj)
    dp, dr = pose_error(world.tcp_pose(), T_goal)
    assert np.linalg.norm(world.tcp_pose()[:3, 3] - target[:3, 3]) < 0.005
    assert dp < 0.005 and dr < 1.0


def test_linear_path_follows_the_line_and_executes(bare_world):
    world = build_world()
    start = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, 0.1, 0.20])
    end = pose(gripper_rotation([0, 0, -1], 20.0), [0.50, 0.1, 0.06])
    q0 = solve_ik(world.model, start, HOME_Q)
    world.reset_robot(q0)
    traj = plan_linear_path(world.model, CollisionChecker(world), q0, end)
    assert traj.planner == "linear-cartesian"
    p0, p1 = start[:3, 3], end[:3, 3]
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    for q in traj.q[::5]:
        p = fk(world.model, q)[:3, 3]
        off = (p - p0) - ((p - p0) @ u) * u
        assert np.linalg.norm(off) < 1e-3
    dp, dr = pose_error(fk(world.model, traj.q[-1]), end)
    assert dp < 1e-3 and dr < 0.5
    execute_trajectory(world, traj)
    dp, _ = pose_error(world.tcp_pose(), end)
    assert dp < 0.003


def test_linear_path_into_the_table_or_out_of_reach_fails(bare_world):
    c = CollisionChecker(bare_world)
    q0 = solve_ik(bare_world.model, pose(gripper_rotation([0, 0, -1]), [0.45, 0.0, 0.10]), HOME_Q)
    with pytest.raises(MotionPlanningError, match="collision .*table"):
        plan_linear_path(bare_world.model, c, q0, pose(gripper_rotation([0, 0, -1]), [0.45, 0.0, -0.05]))
    with pytest.raises(IKError, match="linear move"):
        plan_linear_path(bare_world.model, c, q0, pose(gripper_rotation([0, 0, -1]), [1.5, 0.0, 0.10]))


def test_blocked_execution_raises():
    world = build_world(wall=True)
    c = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=c.is_valid)
    world.reset_robot(qa)
    with pytest.raises(ExecutionError, match="blocked"):
        execute_trajectory(world, Trajectory(q=np.stack([qa, qb]), planner="linear-joint"))


def test_gripper_actuation_keeps_the_arm_still(bare_world):
    world = build_world()
    q0 = world.q
    t_close = actuate_gripper(world, False)
    assert world.finger_width() < 0.01 and 0.0 < t_close < 1.0
    t_open = actuate_gripper(world, True)
    assert world.finger_width() > 0.075 and 0.0 < t_open < 1.0
    assert np.max(np.abs(world.q - q0)) < 1e-3


def test_linear_path_takes_the_flipped_grasp_instead_of_turning_the_wrist(bare_world):
    c = CollisionChecker(bare_world)
    start = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, 0.0, 0.20])
    q0 = solve_ik(bare_world.model, start, HOME_Q)
    end = pose(gripper_rotation([0, 0, -1], 180.0), [0.45, 0.0, 0.10])
    traj = plan_linear_path(bare_world.model, c, q0, end)
    assert np.max(np.abs(traj.q[-1] - q0)) < 0.5  # a 10 cm descent, no half-turn of joint 7
    T = fk(bare_world.model, traj.q[-1])
    assert np.linalg.norm(T[:3, 3] - end[:3, 3]) < 1e-3 and T[:3, 0] @ end[:3, 0] < -0.999
