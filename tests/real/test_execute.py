"""A plan executed on the arm through the dry-run SDK: the command stream, the limits, and refused plans."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_piper import READY, Clock

from hiwe.errors import SafetyError
from hiwe.planning.protocol import parse_plan
from hiwe.real.dryrun import DryRunSDK
from hiwe.real.execute import RealMotionConfig, execute_plan
from hiwe.real.piper import PiperArm
from hiwe.types import GripperCommand, Plan, Waypoint, Workspace

#: Top-down, low: with its 0.13 m TCP the Piper points straight down only up to about z = 0.11 m at x = 0.3 m
#: (joint 5's +-70 degrees; the model's IK).
PICK = """open
move 0.30 0.05 0.10 approach=down yaw=0
move 0.30 0.05 0.04 approach=down yaw=0 linear
close
move 0.30 0.05 0.10 linear"""


def _arm(sdk: DryRunSDK) -> PiperArm:
    clock = Clock()
    arm = PiperArm(sdk, clock=clock, sleep=clock.sleep)
    arm.connect()
    return arm


def test_a_pick_plan_becomes_a_guarded_command_stream(tmp_path):
    sdk = DryRunSDK(READY)
    arm = _arm(sdk)
    plan = parse_plan(PICK, Workspace())
    records = execute_plan(arm, plan)
    assert [r["kind"] for r in records] == ["open", "move", "move", "close", "move"]
    joints = [c for c in sdk.commands if c["call"] == "JointCtrl"]
    assert len(joints) == sum(r.get("points", 0) for r in records) > 10
    lim, kin = arm.guard.limits, arm.kin
    qs = np.array([c["joints_rad"] for c in joints])
    assert np.max(np.abs(np.diff(qs, axis=0))) <= RealMotionConfig().step_rad + 1e-6
    for q in qs:
        p = kin.fk(q)[:3, 3]
        assert np.all(p >= np.array(lim.box_low) - 1e-9) and np.all(p <= np.array(lim.box_high) + 1e-9)
    # the arm ends where the plan's last waypoint is, pointing down
    T = arm.tcp_pose()
    np.testing.assert_allclose(T[:3, 3], [0.30, 0.05, 0.10], atol=1e-3)
    assert T[2, 2] == pytest.approx(-1.0, abs=1e-3)
    grip = [c["stroke_m"] for c in sdk.commands if c["call"] == "GripperCtrl"][1:]  # after the enable at connect
    assert grip == [0.07, 0.0]
    lines = sdk.write(tmp_path / "commands.jsonl").read_text().splitlines()
    assert len(lines) == len(sdk.commands) and json.loads(lines[-1])["call"] == "JointCtrl"


@pytest.mark.parametrize("bad", [
    Waypoint(position=np.array([0.30, 0.0, -0.20])),  # under the table
    Waypoint(position=np.array([2.30, 0.0, 0.20])),  # 2 m away
    Waypoint(position=np.array([0.30, np.nan, 0.20])),
])
def test_a_plan_with_a_waypoint_outside_the_box_sends_nothing(bad):
    sdk = DryRunSDK(READY)
    arm = _arm(sdk)
    before = len(sdk.commands)
    plan = Plan(steps=(GripperCommand.OPEN, Waypoint(position=np.array([0.30, 0.05, 0.10]),
                                                     approach=np.array([0, 0, -1.0])), bad))
    with pytest.raises(SafetyError):
        execute_plan(arm, plan)
    assert len(sdk.commands) == before  # not even the gripper opened


def test_every_check_runs_before_the_first_command(tmp_path):
    from hiwe.real.execute import prepare_plan

    sdk = DryRunSDK(READY)
    arm = _arm(sdk)
    sent = len(sdk.commands)
    with pytest.raises(SafetyError, match="effort"):  # the close comes after two moves: refused before them
        prepare_plan(arm, parse_plan(PICK, Workspace()), RealMotionConfig(effort=2.5))
    assert len(sdk.commands) == sent


def test_the_operator_is_asked_only_about_a_plan_that_passed_every_check():
    from hiwe.real.episode import run_real_episode
    from hiwe.types import CameraFrame, ObjectPoints2D

    class Camera:
        def read(self):
            depth = np.full((48, 64), 0.5, dtype=np.float32)
            T = np.eye(4)
            T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down from 0.5 m
            T[:3, 3] = (0.3, 0.0, 0.5)
            return CameraFrame(name="cam", rgb=np.zeros((48, 64, 3), dtype=np.uint8), depth=depth,
                               K=np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), T_world_camera=T)

    class Pointer:
        def point(self, frame, instruction):
            pts = {"block": np.array([[30.0, 22.0], [33.0, 22.0], [31.0, 25.0]])}
            return ObjectPoints2D(camera="cam", points=pts, raw_text="{block: (30, 22), (33, 22), (31, 25)}")

    class Planner:  # a waypoint the Piper cannot reach pointing down
        def plan(self, scene, rng=None):
            return parse_plan("open\nmove 0.30 0.0 0.30 approach=down yaw=0", Workspace())

    asked = []
    sdk = DryRunSDK(READY)
    arm = _arm(sdk)
    ep = run_real_episode(Camera(), arm, Pointer(), Planner(), "pick up the block",
                          approve=lambda **kw: asked.append(kw) or True)
    assert ep.failure["error_type"] == "IKError" and asked == []
    assert not [c for c in sdk.commands if c["call"] == "JointCtrl"]
