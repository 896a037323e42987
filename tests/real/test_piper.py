"""The Piper interface and its safety limits, driven through a recording fake of the SDK (no device is opened)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_piper import FakePiperSDK

from hiwe.errors import ConfigError, RobotConnectionError, SafetyError, WatchdogError
from hiwe.real.kinematics import PIPER_JOINT_LIMITS, PiperKinematics, euler_zyx
from hiwe.real.piper import PiperArm
from hiwe.real.safety import SafetyLimits
from hiwe.real.units import effort_to_sdk, m_to_um, mdeg_to_rad, rad_to_mdeg, um_to_m

#: A ready pose (radians): the TCP at about (0.33, 0.00, 0.34) m, inside the default box.
READY = np.array([0.0, 1.0, -1.0, 0.0, 0.5, 0.0])


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def _arm(**kw) -> tuple[PiperArm, FakePiperSDK, Clock]:
    sdk, clock = FakePiperSDK(joints_mdeg=rad_to_mdeg(READY), **kw), Clock()
    arm = PiperArm(sdk, clock=clock, sleep=clock.sleep)
    arm.connect()
    return arm, sdk, clock


def _inside_limits(sdk: FakePiperSDK, limits: SafetyLimits, kin: PiperKinematics) -> None:
    """Every joint command the fake received stays in the joint limits and puts the TCP inside the box."""
    for args in sdk.sent("JointCtrl"):
        q = mdeg_to_rad(args)
        assert kin.within_limits(q, limits.joint_margin_rad - 1e-6)
        p = kin.fk(q)[:3, 3]
        assert np.all(p >= np.array(limits.box_low) - 1e-9) and np.all(p <= np.array(limits.box_high) + 1e-9)
    for mode in sdk.sent("ModeCtrl"):
        assert mode[2] <= limits.speed_percent


def test_units_round_trip():
    q = np.array([0.1, -1.2345678, 2.0, 0.0, -0.5, math.pi / 3])
    assert np.max(np.abs(mdeg_to_rad(rad_to_mdeg(q)) - q)) <= math.radians(0.0005) + 1e-12
    assert rad_to_mdeg(math.radians(90.0)) == [90_000]
    x = np.array([0.25, -0.0000015, 0.07])
    assert m_to_um(x) == [250_000, -2, 70_000] and np.allclose(um_to_m(m_to_um(x)), x, atol=5e-7)
    assert effort_to_sdk(1.5) == 1500 and effort_to_sdk(99) == 5000 and effort_to_sdk(-1) == 0


def test_forward_kinematics_matches_the_sdks_own():
    fk_mod = pytest.importorskip("piper_sdk.kinematics.piper_fk")
    sdk_fk = fk_mod.C_PiperForwardKinematics(0x01)
    kin = PiperKinematics(tcp_offset_m=0.0)
    rng = np.random.default_rng(0)
    for q in rng.uniform(PIPER_JOINT_LIMITS[:, 0], PIPER_JOINT_LIMITS[:, 1], size=(20, 6)):
        ref = sdk_fk.CalFK(list(q))[-1]  # flange: x, y, z mm, rx, ry, rz degrees
        T = kin.fk(q)
        np.testing.assert_allclose(T[:3, 3] * 1000, ref[:3], atol=1e-6)
        np.testing.assert_allclose(np.degrees(euler_zyx(T[:3, :3])), ref[3:], atol=1e-6)


def test_ik_recovers_a_reachable_pose():
    kin = PiperKinematics()
    target = kin.fk(READY + np.array([0.2, -0.1, 0.1, 0.3, -0.2, 0.4]))
    q = kin.ik(target, READY)
    np.testing.assert_allclose(kin.fk(q), target, atol=1e-3)


def test_connect_enables_and_a_valid_path_is_streamed_inside_the_limits():
    arm, sdk, clock = _arm(enable_after=3)
    assert [n for n, _ in sdk.calls[:4]] == ["ConnectPort", "EnableArm", "EnableArm", "EnableArm"]
    path = READY + np.linspace(0.0, 1.0, 11)[:, None] * np.array([0.3, 0.2, -0.2, 0.1, 0.1, 0.2])
    arm.follow(path, dt=0.1)
    sent = sdk.sent("JointCtrl")
    assert len(sent) == 11 and sent[-1] == tuple(rad_to_mdeg(path[-1]))
    assert all(m == (0x01, 0x01, 20, 0x00) for m in sdk.sent("ModeCtrl"))
    _inside_limits(sdk, arm.guard.limits, arm.kin)
    arm.set_gripper(0.05, 1.0)
    assert sdk.sent("GripperCtrl")[-1] == (50_000, 1000, 0x01, 0) and arm.gripper_width() == pytest.approx(0.05)


@pytest.mark.parametrize(("name", "path"), [
    ("NaN", READY + np.array([[0.0, 0.0, 0.0, math.nan, 0.0, 0.0]])),
    ("2 m jump", np.array([READY, READY + np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])])),
    ("outside the box", READY + np.linspace(0, 1, 30)[:, None] * np.array([0.0, 0.0, 1.4, 0.0, 0.0, 0.0])),
    ("outside joint limits", np.array([[3.0, 1.0, -1.0, 0.0, 0.5, 0.0]])),
    ("wrong shape", np.array([[0.0, 1.0, -1.0]])),
])
def test_hostile_paths_are_refused_and_nothing_is_sent(name, path):
    arm, sdk, _ = _arm()
    before = list(sdk.calls)
    with pytest.raises(SafetyError):
        arm.follow(path, dt=0.1)
    assert sdk.calls == before, name  # not one command of the path reached the arm


def test_a_plan_outside_the_box_is_refused_before_the_arm_moves():
    arm, sdk, _ = _arm()
    with pytest.raises(SafetyError, match="waypoint 2 .* outside the safety box"):
        arm.guard.check_points([[0.3, 0.0, 0.2], [0.3, 0.0, -0.1]])
    with pytest.raises(SafetyError, match="not finite"):
        arm.guard.check_points([[0.3, math.inf, 0.2]])
    assert sdk.sent("JointCtrl") == []


def test_too_fast_and_too_large_steps_are_refused():
    arm, sdk, clock = _arm()
    arm.move_joints(READY + 0.02)
    with pytest.raises(SafetyError, match="rad/s"):  # 0.02 rad in 10 ms = 2 rad/s
        clock.t += 0.01
        arm.move_joints(READY + 0.04)
    with pytest.raises(SafetyError, match="in one command"):
        clock.t += 1.0
        arm.move_joints(READY + 0.30)
    assert len(sdk.sent("JointCtrl")) == 1


def test_the_emergency_stop_blocks_every_command_until_resumed():
    arm, sdk, clock = _arm()
    arm.move_joints(READY + 0.02)
    arm.emergency_stop()
    assert sdk.sent("EmergencyStop") == [(0x01,)]
    with pytest.raises(SafetyError, match="emergency stop is active"):
        arm.move_joints(READY + 0.03)
    with pytest.raises(SafetyError, match="emergency stop is active"):
        arm.set_gripper(0.02)
    arm.resume()
    assert sdk.sent("EmergencyStop")[-1] == (0x02,)
    clock.t += 1.0
    arm.move_joints(READY + 0.03)
    assert len(sdk.sent("JointCtrl")) == 2


def test_the_watchdog_stops_a_moving_arm_that_receives_no_command():
    arm, sdk, clock = _arm(lag=True)  # the arm does not reach its target: it is still moving
    arm.move_joints(READY + 0.02)
    clock.t += 0.2
    arm.check_watchdog()  # within the period: nothing happens
    assert sdk.sent("EmergencyStop") == []
    clock.t += 0.5
    with pytest.raises(WatchdogError):
        arm.check_watchdog()
    assert sdk.sent("EmergencyStop") == [(0x01,)] and arm.guard.stopped


def test_the_watchdog_leaves_an_arm_at_rest_alone():
    arm, sdk, clock = _arm()
    arm.move_joints(READY + 0.02)
    clock.t += 10.0
    arm.check_watchdog()
    assert sdk.sent("EmergencyStop") == []


def test_no_command_before_connect_and_a_dead_arm_times_out():
    sdk, clock = FakePiperSDK(), Clock()
    arm = PiperArm(sdk, clock=clock, sleep=clock.sleep)
    with pytest.raises(RobotConnectionError, match="not connected"):
        arm.move_joints(READY)
    dead = FakePiperSDK(enable_after=10**9)
    with pytest.raises(RobotConnectionError, match="not enabled after 1 s"):
        PiperArm(dead, clock=clock, sleep=clock.sleep).connect(timeout_s=1.0)
    assert dead.sent("JointCtrl") == []


def test_bad_limits_are_config_errors():
    with pytest.raises(ConfigError, match="safety box"):
        SafetyLimits(box_low=(0.5, 0, 0), box_high=(0.1, 1, 1))
    with pytest.raises(ConfigError, match="speed_percent"):
        SafetyLimits(speed_percent=150)


def test_the_real_sdk_has_every_method_the_arm_calls():
    sdk_mod = pytest.importorskip("piper_sdk")
    used = {n for n in dir(FakePiperSDK) if n[0].isupper()}
    missing = [n for n in used if not hasattr(sdk_mod.C_PiperInterface_V2, n)]
    assert not missing


def test_a_stream_that_stalls_while_the_arm_moves_is_stopped_not_resumed():
    arm, sdk, clock = _arm(lag=True)  # the arm lags behind its targets: still moving
    stalls = iter([0.02, 0.02, 0.8])  # the third wait overruns the 0.5 s watchdog (a hung host)
    arm.sleep = lambda dt: clock.sleep(next(stalls, dt))
    path = READY + np.linspace(0.0, 0.05, 6)[:, None]
    with pytest.raises(WatchdogError):
        arm.follow(path, dt=0.02)
    assert len(sdk.sent("JointCtrl")) == 3 and sdk.sent("EmergencyStop") == [(0x01,)]


def test_a_stream_on_time_never_trips_the_watchdog():
    arm, sdk, clock = _arm(lag=True)
    arm.follow(READY + np.linspace(0.0, 0.05, 30)[:, None], dt=0.02)
    assert len(sdk.sent("JointCtrl")) == 30 and sdk.sent("EmergencyStop") == []
