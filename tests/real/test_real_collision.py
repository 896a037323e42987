"""Scene collision checks of the real arm's paths: an obstacle on the way refuses the plan before any command.

The sweep-wall tests check the links (``gripper=None``: the wall stands where the wrist passes mid-move, which is
also near the gripper at the start pose); the gripper and a carried object have tests of their own below."""

from __future__ import annotations

import numpy as np
import pytest
from test_piper import READY, Clock

from hiwe.errors import MotionPlanningError
from hiwe.planning.protocol import parse_plan
from hiwe.real.collision import CARRIED, GRIPPER, SEGMENT_RADII, PathChecker
from hiwe.real.dryrun import DryRunSDK
from hiwe.real.execute import RealMotionConfig, execute_plan, plan_joint_paths, prepare_plan
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.piper import PiperArm
from hiwe.types import Workspace

#: RRTConnect's wall-time budget in the re-planning tests: it returns as soon as it finds a path (well under the
#: default 1 s here), the slack only keeps a loaded machine from failing them.
SLACK = RealMotionConfig(replan_timeout_s=20.0)

PLAN = """open
move 0.30 0.15 0.10 approach=down yaw=0
move 0.30 -0.15 0.10 approach=down yaw=0"""


def _cube(center, half=0.02, step=0.005) -> np.ndarray:
    g = np.arange(-half, half + 1e-9, step)
    return np.array([(x, y, z) for x in g for y in g for z in g]) + np.asarray(center, dtype=float)


def _arm() -> tuple[PiperArm, DryRunSDK]:
    sdk, clock = DryRunSDK(READY), Clock()
    arm = PiperArm(sdk, clock=clock, sleep=clock.sleep)
    arm.connect()
    return arm, sdk


def test_a_point_on_a_link_collides_and_one_beyond_its_radius_and_clearance_does_not():
    kin = PiperKinematics()
    q = np.array(READY)
    F = kin.frames(q)
    a, b = F[1][:3, 3], F[2][:3, 3]  # the upper arm: frame 2 -> frame 3 (segment 3)
    mid = (a + b) / 2
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    r = SEGMENT_RADII[2]
    assert PathChecker(np.array([mid + side * (r + 0.005)]), clearance=0.01).collision(q)[0] == 3
    assert PathChecker(np.array([mid + side * (r + 0.015)]), clearance=0.01).collision(q) is None
    assert PathChecker(np.zeros((0, 3))).collision(q) is None


def _sweep_wall(arm) -> np.ndarray:
    """A cube where the wrist passes halfway along PLAN's straight joint path across (clear of the start and of the
    first move)."""
    across = plan_joint_paths(arm, parse_plan(PLAN, Workspace()), RealMotionConfig(), arm.start_joints())[2]
    F = arm.kin.frames(across[len(across) // 2])
    return _cube((F[3][:3, 3] + F[4][:3, 3]) / 2)


def _sent(sdk) -> list:
    return [c for c in sdk.commands if c["call"] in ("JointCtrl", "GripperCtrl")][1:]  # after the connect's enable


def test_an_obstacle_on_the_sweep_refuses_the_plan_without_replanning_and_nothing_is_sent():
    arm, sdk = _arm()
    with pytest.raises(MotionPlanningError, match="comes"):
        execute_plan(arm, parse_plan(PLAN, Workspace()), RealMotionConfig(replan=False),
                     checker=PathChecker(_sweep_wall(arm), gripper=None))
    assert not _sent(sdk)


def test_a_free_move_that_meets_the_scene_is_replanned_around_it():
    arm, sdk = _arm()
    checker = PathChecker(_sweep_wall(arm), gripper=None)
    plan = parse_plan(PLAN, Workspace())
    straight = plan_joint_paths(arm, plan, RealMotionConfig(), arm.start_joints())
    assert checker.collision(straight[2][len(straight[2]) // 2]) is not None  # the straight way is blocked
    records = execute_plan(arm, plan, SLACK, checker=checker)
    assert [r["kind"] for r in records] == ["open", "move", "move"]
    assert records[2].get("replanned") and "replanned" not in records[1]
    qs = np.array([arm.sent[i]["q"] for i in range(len(arm.sent)) if "q" in arm.sent[i]])
    assert all(checker.collision(q) is None for q in qs)  # every joint target sent keeps the links clear
    assert all(arm.guard.pose_problem(q) is None for q in qs)  # inside the guard's envelope (box, floor, limits)
    assert np.allclose(qs[-1], straight[2][-1])  # the same goal joints
    assert np.max(np.abs(np.diff(qs, axis=0))) <= RealMotionConfig().step_rad + 1e-9


def test_a_linear_move_is_never_replanned_and_a_goal_inside_the_scene_is_refused():
    arm, sdk = _arm()
    wall = _sweep_wall(arm)
    linear = PLAN + " linear"  # the move across as a straight TCP line
    with pytest.raises(MotionPlanningError, match="comes"):
        execute_plan(arm, parse_plan(linear, Workspace()), checker=PathChecker(wall, gripper=None))
    across = plan_joint_paths(arm, parse_plan(PLAN, Workspace()), RealMotionConfig(), arm.start_joints())[2]
    F = arm.kin.frames(across[-1])
    with pytest.raises(MotionPlanningError, match="move 3 of the plan: its goal joints already bring"):
        execute_plan(arm, parse_plan(PLAN, Workspace()), checker=PathChecker(_cube((F[3][:3, 3] + F[4][:3, 3]) / 2),
                                                                                   gripper=None))
    assert not _sent(sdk)


def test_an_obstacle_away_from_the_path_lets_the_plan_run():
    arm, sdk = _arm()
    records = execute_plan(arm, parse_plan(PLAN, Workspace()), checker=PathChecker(_cube((0.3, -0.4, 0.02))))
    assert [r["kind"] for r in records] == ["open", "move", "move"]
    assert len([c for c in sdk.commands if c["call"] == "JointCtrl"]) > 10


def _down(x: float, y: float, z: float) -> np.ndarray:
    from hiwe.geometry.rotations import gripper_rotation

    T = np.eye(4)
    T[:3, :3], T[:3, 3] = gripper_rotation(np.array([0.0, 0.0, -1.0]), 0.0), (x, y, z)
    return T


def test_a_move_rrtconnect_cannot_route_is_refused_and_nothing_is_sent(monkeypatch):
    arm, sdk = _arm()
    monkeypatch.setattr("hiwe.motion.planner.rrtconnect", lambda *a, **kw: None)  # no path found in time
    with pytest.raises(MotionPlanningError, match="move 3 of the plan: its straight joint path .* no way around it"):
        execute_plan(arm, parse_plan(PLAN, Workspace()), checker=PathChecker(_sweep_wall(arm), gripper=None))
    assert not _sent(sdk)


def test_a_stream_slower_than_the_watchdog_allows_is_refused_before_it_starts():
    from hiwe.errors import SafetyError

    arm, sdk = _arm()
    with pytest.raises(SafetyError, match="watchdog"):  # 0.08 rad at 0.25 x 0.6 rad/s: a point every 0.53 s
        execute_plan(arm, parse_plan(PLAN, Workspace()), RealMotionConfig(step_rad=0.08, speed_fraction=0.25))
    assert not _sent(sdk)


def _mid_tcp(arm, plan_text: str, move: int) -> np.ndarray:
    """The TCP pose (4, 4) halfway along step ``move`` of a plan's joint paths."""
    path = plan_joint_paths(arm, parse_plan(plan_text, Workspace()), RealMotionConfig(), arm.start_joints())[move]
    return arm.kin.fk(path[len(path) // 2])


def test_the_gripper_is_checked_on_free_moves_and_not_on_linear_ones():
    arm, sdk = _arm()
    for text in (PLAN, PLAN + " linear"):
        T = _mid_tcp(arm, text, 2)
        tip = _cube(T[:3, 3] + T[:3, 2] * 0.02, half=0.01)  # just beyond the fingertips, far below the flange
        assert PathChecker(tip, gripper=None).collision(arm.kin.ik(T, arm.start_joints())) is None  # links clear
        if text == PLAN:
            with pytest.raises(MotionPlanningError, match="move 3 of the plan: .*the gripper"):
                execute_plan(arm, parse_plan(text, Workspace()), RealMotionConfig(replan=False),
                             checker=PathChecker(tip))
            assert not _sent(sdk)
            # a pointed object is the planner's to come near (a pre-grasp beside it): the gripper may
            prepare_plan(arm, parse_plan(text, Workspace()), RealMotionConfig(replan=False),
                         checker=PathChecker(tip, objects={"thing": tip}))
        else:  # a linear move touches by design (an approach, a pull): links only
            execute_plan(arm, parse_plan(text, Workspace()), checker=PathChecker(tip))
    assert len(_sent(sdk)) > 10  # the refused plan sent nothing; the linear one ran
    # at a move's goal (and start) the gripper stands where the planner put it, next to things on purpose
    goal = plan_joint_paths(arm, parse_plan(PLAN, Workspace()), RealMotionConfig(), arm.start_joints())[1][-1]
    T = arm.kin.fk(goal)
    beside = PathChecker(_cube(T[:3, 3] + T[:3, 0] * 0.041 - T[:3, 2] * 0.01, half=0.004))  # on a finger
    assert beside.collision(goal)[0] == GRIPPER
    assert beside.path_collision(np.array([goal]), arm.start_joints(), free=True) is None
    assert beside.path_collision(np.array([goal, goal]), goal - 0.5, free=True) is None  # within END_ZONE of it


PICK = """open
move 0.28 0.08 0.11 approach=down yaw=0
move 0.28 0.08 0.05 approach=down yaw=0 linear
close
move 0.28 0.08 0.11 approach=down yaw=0 linear
move 0.28 -0.08 0.11 approach=down yaw=0"""


def _block(arm) -> np.ndarray:
    """Points of a 3 x 3 x 7 cm block where PICK grasps it: its top 2 cm above the TCP, its bottom 5 cm below (the
    fingertips reach 0.8 cm below the TCP)."""
    T = plan_joint_paths(arm, parse_plan(PICK, Workspace()), RealMotionConfig(), arm.start_joints())[2][-1]
    G = arm.kin.fk(T)
    g = np.arange(-0.015, 0.0151, 0.005)
    local = np.array([(x, y, z) for x in g for y in g for z in np.arange(-0.02, 0.0501, 0.005)])
    return local @ G[:3, :3].T + G[:3, 3]


def _under_the_carry(arm) -> np.ndarray:
    """Points the carried block's bottom sweeps through halfway along PICK's carry (the gripper 2.7 cm above them)."""
    T = _mid_tcp(arm, PICK, 5)
    return _cube(T[:3, 3] + T[:3, 2] * 0.055, half=0.01)


def test_a_held_object_rides_with_the_gripper_and_must_clear_the_scene():
    arm, sdk = _arm()
    block, wall = _block(arm), _under_the_carry(arm)
    scene = np.vstack([block, wall])
    plan = parse_plan(PICK, Workspace())
    # without knowing the block is an object, nothing is carried: the carry passes above the wall
    execute_plan(arm, plan, checker=PathChecker(scene, objects=None))
    with pytest.raises(MotionPlanningError, match="move 6 of the plan, holding block: .*the carried object"):
        prepare_plan(arm, plan, RealMotionConfig(replan=False), checker=PathChecker(scene, objects={"block": block}))
    records = execute_plan(arm, plan, SLACK, checker=PathChecker(scene, objects={"block": block}))
    assert records[-1].get("replanned")  # routed around with the block hanging below the fingers


def test_grasp_and_release_move_the_object_with_the_tcp():
    arm, _ = _arm()
    block = _block(arm)
    far = _cube((0.3, -0.4, 0.02))
    checker = PathChecker(np.vstack([block, far]), objects={"block": block, "empty": np.zeros((0, 3))})
    steps = plan_joint_paths(arm, parse_plan(PICK, Workspace()), RealMotionConfig(), arm.start_joints())
    q_grasp, q_carry = steps[2][-1], steps[5][-1]
    assert checker.grasp(steps[1][-1]) is None and checker.width == 0.0  # 6 cm above the block: nothing held
    checker.reset()
    assert checker.grasp(q_grasp) == "block" and checker.grasp(q_grasp) == "block"  # a second close keeps it
    assert checker.width == pytest.approx(0.03, abs=1e-6)  # the fingers stand at the block's width
    assert np.array_equal(checker._scene, far)  # the block has left the scene
    checker.release(q_carry)
    assert checker.held is None and checker.width == checker.open_width
    T0, T1 = arm.kin.fk(q_grasp), arm.kin.fk(q_carry)
    moved = (block - T0[:3, 3]) @ T0[:3, :3] @ T1[:3, :3].T + T1[:3, 3]
    assert np.allclose(checker._scene, np.vstack([moved, far]))  # back in the scene where the TCP put it
    assert checker.grasp(q_carry) == "block"  # and a close there takes hold of it again
    checker.reset()
    assert np.array_equal(checker._scene, np.vstack([block, far]))


def test_the_carried_object_and_the_gripper_stay_above_the_table():
    arm, _ = _arm()
    block = _block(arm)
    steps = plan_joint_paths(arm, parse_plan(PICK, Workspace()), RealMotionConfig(), arm.start_joints())
    q_grasp, q_lift = steps[2][-1], steps[4][-1]

    def table(z0):
        return lambda p: np.asarray(p)[:, 2] - z0

    checker = PathChecker(block, objects={"block": block}, table_height=table(0.0))
    assert checker.grasp(q_grasp) == "block"
    assert checker.collision(q_lift) is None  # lifted 6 cm: its bottom (5 cm below the TCP) 6 cm above the table
    high = PathChecker(block, objects={"block": block}, table_height=table(0.08))
    high.grasp(q_grasp)
    part, gap, _ = high.collision(q_lift)
    assert part == CARRIED and gap < 0  # a table 8 cm higher: the block's bottom would be in it, the fingers not
    assert PathChecker(np.zeros((0, 3)), table_height=table(0.2)).collision(q_lift)[0] == GRIPPER  # fingers in it
