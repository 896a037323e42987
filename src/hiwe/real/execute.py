"""A HiWE plan (waypoints and gripper commands) executed on the real arm, every command through its safety guard.

The whole plan is checked before the arm moves: every waypoint inside the safety box
(:meth:`hiwe.real.safety.SafetyGuard.check_points`), then every waypoint solved by IK from the previous one and
interpolated into joint steps (straight in joint space, or in Cartesian space for ``linear`` waypoints), then every
path point checked (:meth:`hiwe.real.piper.PiperArm.check_path`). Only then are the paths streamed, at a rate that
keeps the joints under ``speed_fraction`` of the speed limit. A plan with one bad waypoint sends nothing.

There is no collision checking against the scene here (the planner's obstacles are not yet modelled for the real
cell): the safety box, the joint limits and the speed limits are what bound the arm.

Orientation: a waypoint's ``approach`` and ``yaw_deg`` give the TCP rotation of
:func:`hiwe.geometry.rotations.gripper_rotation` (columns: finger-closing axis, y, approach); the Piper's TCP frame
is taken to close its fingers along its x axis and to approach along z (check this on your arm before the first
motion; ``closing_axis`` in :class:`RealMotionConfig` swaps it to y). A grasp yaw and the same yaw turned by 180
degrees are the same grasp for a parallel gripper: the one within the joint limits (or nearer the current joints)
is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError, SafetyError
from hiwe.geometry.rotations import gripper_rotation
from hiwe.real.piper import PiperArm
from hiwe.types import GripperCommand, Plan, Waypoint


@dataclass(frozen=True)
class RealMotionConfig:
    """How a plan becomes joint commands on the real arm (``--motion.<field>`` of ``hiwe real``)."""

    step_rad: float = 0.04
    """the largest joint change between streamed points, radians (below the safety step limit)"""
    linear_step_m: float = 0.01
    """Cartesian interpolation step of a linear waypoint, metres"""
    speed_fraction: float = 0.5
    """the streaming rate keeps every joint under this fraction of the safety speed limit"""
    open_width_m: float = 0.07
    """the gripper stroke of an ``open`` command, metres"""
    close_width_m: float = 0.0
    """the stroke an ``close`` command closes to (the effort limits the squeeze), metres"""
    effort: float = 1.0
    """gripper effort of a ``close``, N*m"""
    closing_axis: str = "x"
    """the TCP frame's axis the fingers close along: x or y"""

    def __post_init__(self) -> None:
        if self.closing_axis not in ("x", "y"):
            raise ConfigError(f"closing_axis must be 'x' or 'y', got {self.closing_axis!r}")
        if not (0 < self.speed_fraction <= 1 and self.step_rad > 0 and self.linear_step_m > 0):
            raise ConfigError("step_rad and linear_step_m must be > 0 and speed_fraction in (0, 1]")


def tcp_target(wp: Waypoint, current: np.ndarray, cfg: RealMotionConfig) -> np.ndarray:
    """(4, 4) TCP pose a waypoint asks for (its position, its approach and yaw, else the current rotation)."""
    T = np.eye(4)
    if wp.approach is None:
        T[:3, :3] = current[:3, :3]
    else:
        R = gripper_rotation(np.asarray(wp.approach, dtype=float), float(wp.yaw_deg or 0.0))
        T[:3, :3] = R if cfg.closing_axis == "x" else R @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    T[:3, 3] = np.asarray(wp.position, dtype=float)
    return T


def joint_path(q0: np.ndarray, q1: np.ndarray, step_rad: float) -> np.ndarray:
    """(N, 6) joints from ``q0`` (excluded) to ``q1`` (included), no joint moving more than ``step_rad`` per point."""
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    n = max(1, int(np.ceil(np.max(np.abs(q1 - q0)) / step_rad)))
    return q0 + (q1 - q0) * (np.arange(1, n + 1)[:, None] / n)


def _densify(qs: list[np.ndarray], step_rad: float) -> np.ndarray:
    """(N, 6) joints through ``qs[1:]`` from ``qs[0]`` (excluded), in steps of at most ``step_rad``."""
    return np.concatenate([joint_path(a, b, step_rad) for a, b in zip(qs[:-1], qs[1:])])


#: A half turn about the TCP's approach axis: the same grasp for a symmetric parallel gripper.
_FLIP = np.diag([-1.0, -1.0, 1.0])


def _reachable(kin, goal: np.ndarray, q: np.ndarray, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """``goal``, or its half turn about the approach axis (a parallel gripper's fingers are interchangeable) when
    only that one is within the joint limits; of two reachable ones, the one nearer the joints ``q``. Returns the
    pose and its IK solution from ``q``.

    Raises:
        IKError: neither is reachable.
    """
    from hiwe.errors import IKError

    options = [goal]
    if flip:
        twin = goal.copy()
        twin[:3, :3] = goal[:3, :3] @ _FLIP
        options.append(twin)
    found, last = [], None
    for T in options:
        try:
            qT = kin.ik(T, q)
        except IKError as e:
            last = e
            continue
        found.append((float(np.max(np.abs(qT - q))), T, qT))
    if not found:
        raise last  # type: ignore[misc]
    _, T, qT = min(found, key=lambda f: f[0])
    return T, qT


def plan_joint_paths(arm: PiperArm, plan: Plan, cfg: RealMotionConfig, q0: np.ndarray) -> list:
    """Each step of ``plan`` as a joint path (N, 6) radians or a gripper command, from joints ``q0``.

    Raises:
        SafetyError: a waypoint outside the box (before any IK).
        IKError: a waypoint the arm cannot reach.
    """
    arm.guard.check_points([np.asarray(w.position, dtype=float) for w in plan.waypoints])
    kin, q, out = arm.kin, np.asarray(q0, dtype=float), []
    for step in plan.steps:
        if isinstance(step, GripperCommand):
            out.append(step)
            continue
        start, goal = kin.fk(q), tcp_target(step, kin.fk(q), cfg)
        goal, q_goal = _reachable(kin, goal, q, flip=step.approach is not None)
        if step.linear:
            n = max(1, int(np.ceil(np.linalg.norm(goal[:3, 3] - start[:3, 3]) / cfg.linear_step_m)))
            qs = [q]
            for k in range(1, n + 1):
                T = goal.copy()
                T[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / n
                qs.append(kin.ik(T, qs[-1]))
        else:
            qs = [q, q_goal]
        path = _densify(qs, cfg.step_rad)
        out.append(path)
        q = path[-1]
    return out


def execute_plan(arm: PiperArm, plan: Plan, cfg: RealMotionConfig | None = None) -> list[dict]:
    """Run ``plan`` on ``arm`` (see the module docstring); returns one record per step (kind, points, seconds).

    Raises:
        SafetyError: the plan, or a point of it, is refused; nothing is sent when this happens before the motion.
        IKError: a waypoint is unreachable (nothing is sent).
    """
    cfg = cfg or RealMotionConfig()
    lim = arm.guard.limits
    if cfg.step_rad > lim.max_joint_step_rad:
        raise SafetyError(f"motion step {cfg.step_rad} rad is over the safety step limit {lim.max_joint_step_rad}")
    steps = plan_joint_paths(arm, plan, cfg, arm.start_joints())
    paths = [s for s in steps if not isinstance(s, GripperCommand)]
    if paths:
        arm.check_path(np.concatenate(paths))
    dt = cfg.step_rad / (cfg.speed_fraction * lim.max_joint_speed_rad_s)
    records = []
    for s in steps:
        if isinstance(s, GripperCommand):
            if s is GripperCommand.OPEN:
                arm.set_gripper(cfg.open_width_m, 0.0)
            else:
                arm.set_gripper(cfg.close_width_m, cfg.effort)
            records.append({"kind": s.value})
        else:
            arm.follow(s, dt)
            records.append({"kind": "move", "points": int(len(s)), "seconds": round(len(s) * dt, 3)})
    return records
