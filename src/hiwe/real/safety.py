"""The safety limits every real-arm command passes, below any planner.

:class:`SafetyGuard` is the only way :class:`hiwe.real.piper.PiperArm` sends a motion: each joint target is
checked against the joint limits (shrunk by a margin), the largest joint step and TCP displacement per command, the
joint speed implied by the time since the previous command, and, by forward kinematics, the workspace box: the TCP
inside it, no link origin (elbow, wrist, flange) below its floor. A whole plan's waypoints are checked against the
box before the arm moves at all. A refused command raises :class:`~hiwe.errors.SafetyError` and nothing of it is
sent. The watchdog sends the emergency stop when a moving arm receives no command within ``watchdog_s``; after an
emergency stop every command is refused until :meth:`hiwe.real.piper.PiperArm.resume`.

Frames: the arm's base frame, metres and radians.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError, SafetyError
from hiwe.real.kinematics import PIPER_GRIPPER_RANGE, PiperKinematics


@dataclass(frozen=True)
class SafetyLimits:
    """The envelope of the real arm (``--safety.<field>``; the cell file sets the box)."""

    box_low: tuple[float, float, float] = (0.05, -0.35, 0.005)
    """workspace box minimum corner, base frame, metres (z: the table top plus a clearance)"""
    box_high: tuple[float, float, float] = (0.55, 0.35, 0.50)
    """workspace box maximum corner, base frame, metres"""
    joint_margin_rad: float = 0.02
    """how far inside the SDK's joint limits every target must stay, radians"""
    max_joint_step_rad: float = 0.10
    """the largest change of any joint in one command, radians"""
    max_tcp_step_m: float = 0.03
    """the largest TCP displacement in one command, metres"""
    max_joint_speed_rad_s: float = 0.6
    """the fastest any joint may be commanded to move (step / time since the previous command), rad/s"""
    speed_percent: int = 20
    """the SDK's motion speed percentage (move_spd_rate_ctrl), at most this"""
    watchdog_s: float = 0.5
    """a moving arm that receives no command for this long is emergency-stopped, seconds"""
    gripper_range_m: tuple[float, float] = PIPER_GRIPPER_RANGE
    """the gripper stroke allowed, metres"""
    max_gripper_effort: float = 2.0
    """the largest gripper effort, N*m (the SDK allows 5)"""

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.box_low, dtype=float), np.asarray(self.box_high, dtype=float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(lo < hi):
            raise ConfigError(f"safety box must be 3 finite low < high values, got {self.box_low} .. {self.box_high}")
        for name in ("joint_margin_rad", "max_joint_step_rad", "max_tcp_step_m", "max_joint_speed_rad_s",
                     "watchdog_s", "max_gripper_effort"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0 or (name == "joint_margin_rad" and v == 0)):
                raise ConfigError(f"safety limit {name} must be > 0, got {v!r}")
        if not 1 <= int(self.speed_percent) <= 100:
            raise ConfigError(f"safety limit speed_percent must be 1..100, got {self.speed_percent!r}")


class SafetyGuard:
    """Checks commands against :class:`SafetyLimits` (see the module docstring).

    Args:
        limits: the envelope.
        kinematics: the arm's model (forward kinematics of every target).
        clock: monotonic seconds (a fake clock in the tests).
    """

    def __init__(self, limits: SafetyLimits | None = None, kinematics: PiperKinematics | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.limits = limits or SafetyLimits()
        self.kin = kinematics or PiperKinematics()
        self.clock = clock
        self.last_q: np.ndarray | None = None
        self.last_t: float | None = None
        self.stopped = False

    def inside_box(self, p: np.ndarray) -> bool:
        """True when base-frame point(s) ``p`` (3,) or (N, 3) lie inside the workspace box."""
        p = np.atleast_2d(np.asarray(p, dtype=float))
        lo, hi = np.asarray(self.limits.box_low), np.asarray(self.limits.box_high)
        return bool(np.all(np.isfinite(p)) and np.all(p >= lo) and np.all(p <= hi))

    def check_points(self, points: np.ndarray, what: str = "plan") -> None:
        """Refuse a plan whose base-frame waypoints (N, 3), metres, leave the box (before the arm moves).

        Raises:
            SafetyError: a non-finite waypoint or one outside the box, naming it.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        for i, p in enumerate(pts):
            if not np.all(np.isfinite(p)):
                raise SafetyError(f"{what}: waypoint {i + 1} is not finite ({p.tolist()})")
            if not self.inside_box(p):
                raise SafetyError(f"{what}: waypoint {i + 1} at {np.round(p, 4).tolist()} m is outside the safety "
                                  f"box {list(self.limits.box_low)} .. {list(self.limits.box_high)}")

    def check_joints(self, q: np.ndarray, q_now: np.ndarray) -> np.ndarray:
        """The joint target ``q`` (6,) radians as it may be sent, measured from ``q_now`` (the arm's joints) or the
        previous command; records it as sent.

        Raises:
            SafetyError: after an emergency stop, a non-finite target, one outside the joint limits (less the
                margin), a step or TCP displacement over the limit, a speed over the limit, or a TCP / link origin
                outside the box.
        """
        lim = self.limits
        if self.stopped:
            raise SafetyError("the emergency stop is active: resume the arm before commanding it")
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise SafetyError(f"joint target must be 6 finite radians, got {q.tolist()}")
        if not self.kin.within_limits(q, lim.joint_margin_rad):
            raise SafetyError(self.pose_problem(q))
        ref = self.last_q if self.last_q is not None else np.asarray(q_now, dtype=float).reshape(6)
        step = float(np.max(np.abs(q - ref)))
        if step > lim.max_joint_step_rad:
            raise SafetyError(f"a joint would move {step:.3f} rad in one command (limit {lim.max_joint_step_rad})")
        moved = float(np.linalg.norm(self.kin.fk(q)[:3, 3] - self.kin.fk(ref)[:3, 3]))
        if moved > lim.max_tcp_step_m:
            raise SafetyError(f"the TCP would move {moved * 1000:.1f} mm in one command "
                              f"(limit {lim.max_tcp_step_m * 1000:.0f} mm)")
        problem = self.pose_problem(q)
        if problem is not None:
            raise SafetyError(problem)
        now = self.clock()
        if self.last_t is not None and step > 0:
            dt = now - self.last_t
            if dt <= 0 or step / dt > lim.max_joint_speed_rad_s:
                raise SafetyError(f"a joint would move at {step / max(dt, 1e-9):.2f} rad/s "
                                  f"(limit {lim.max_joint_speed_rad_s} rad/s)")
        self.last_q, self.last_t = q.copy(), now
        return q

    def pose_problem(self, q: np.ndarray) -> str | None:
        """What is wrong with joints ``q`` (6,) radians as a pose, whatever came before (no state is read or
        changed): outside the joint limits less the margin, the TCP outside the box, or a link origin (elbow, wrist,
        flange) below the box floor; None when nothing is."""
        lim = self.limits
        q = np.asarray(q, dtype=float).reshape(6)
        if not self.kin.within_limits(q, lim.joint_margin_rad):
            bad = [i + 1 for i in range(6) if not (self.kin.limits[i, 0] + lim.joint_margin_rad <= q[i]
                                                     <= self.kin.limits[i, 1] - lim.joint_margin_rad)]
            return f"joint target {np.round(q, 4).tolist()} rad is outside the limits of joint(s) {bad}"
        frames = self.kin.frames(q)
        tcp = frames[-1][:3, 3]
        if not self.inside_box(tcp):
            return (f"joint target {np.round(q, 4).tolist()} puts the TCP at {np.round(tcp, 4).tolist()} m, "
                    f"outside the safety box {list(lim.box_low)} .. {list(lim.box_high)}")
        low_link = min(float(T[2, 3]) for T in frames[2:-1])  # elbow, wrist and flange origins
        if low_link < lim.box_low[2]:
            return (f"joint target {np.round(q, 4).tolist()} puts a link origin at z = {low_link:.3f} m, below the "
                    f"box floor {lim.box_low[2]} m")
        return None

    def check_gripper(self, width_m: float, effort: float) -> tuple[float, float]:
        """The gripper command (stroke metres, effort N*m) as it may be sent.

        Raises:
            SafetyError: non-finite, or outside the gripper range / effort limit.
        """
        if self.stopped:
            raise SafetyError("the emergency stop is active: resume the arm before commanding it")
        lo, hi = self.limits.gripper_range_m
        if not (np.isfinite(width_m) and lo <= width_m <= hi):
            raise SafetyError(f"gripper stroke {width_m!r} m is outside {lo} .. {hi} m")
        if not (np.isfinite(effort) and 0 <= effort <= self.limits.max_gripper_effort):
            raise SafetyError(f"gripper effort {effort!r} is outside 0 .. {self.limits.max_gripper_effort}")
        return float(width_m), float(effort)

    def watchdog_expired(self, moving: bool) -> bool:
        """True when the arm is ``moving`` and the last command is older than ``watchdog_s``."""
        return bool(moving and self.last_t is not None and self.clock() - self.last_t > self.limits.watchdog_s)
