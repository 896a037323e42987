"""A HiWE plan (waypoints and gripper commands) executed on the real arm, every command through its safety guard.

The whole plan is checked before the arm moves: every waypoint inside the safety box
(:meth:`hiwe.real.safety.SafetyGuard.check_points`), then every waypoint solved by IK from the previous one and
interpolated into joint steps (straight in joint space, or in Cartesian space for ``linear`` waypoints), then every
path point checked (:meth:`hiwe.real.piper.PiperArm.check_path`). Only then are the paths streamed, at a rate that
keeps the joints under ``speed_fraction`` of the speed limit. A plan with one bad waypoint sends nothing.

With a :class:`~hiwe.real.collision.PathChecker` (the sensor world's cloud above the table) every path point's links are
checked against the scene before anything is sent; on free-space moves also the gripper and the object it carries
(the checker follows the plan's gripper commands). A free-space move (a waypoint not ``linear``) whose straight
joint path brings any of them into the scene is re-planned between the same joints with OMPL's RRTConnect in the Piper's
joint box (within the guard's margin; ``replan``); a linear move is a straight line by contract and is not. A move
still colliding is refused, and the plan with it. The safety box, the joint limits and the speed limits bound the arm
in any case.

Orientation: a waypoint's ``approach`` and ``yaw_deg`` give the TCP rotation of
:func:`hiwe.geometry.rotations.gripper_rotation` (columns: finger-closing axis, y, approach); the Piper's TCP frame
is taken to close its fingers along its x axis and to approach along z (check this on your arm before the first
motion; ``closing_axis`` in :class:`RealMotionConfig` swaps it to y). A grasp yaw and the same yaw turned by 180
degrees are the same grasp for a parallel gripper: the one nearer the current joints whose following waypoints (up to
the next orientation) are all within the joint limits is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError, IKError, MotionPlanningError, SafetyError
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
    gripper_s: float = 1.0
    """wait after each gripper command before the next motion, seconds (the fingers take time to close on an
    object; without it the arm lifts away before it holds)"""
    closing_axis: str = "x"
    """the TCP frame's axis the fingers close along: x or y"""
    replan: bool = True
    """re-plan a free-space move whose straight joint path meets the scene (RRTConnect; needs the sensor world)"""
    replan_timeout_s: float = 1.0
    """RRTConnect's time budget per move, wall seconds"""

    def __post_init__(self) -> None:
        if self.closing_axis not in ("x", "y"):
            raise ConfigError(f"closing_axis must be 'x' or 'y', got {self.closing_axis!r}")
        if not (0 < self.speed_fraction <= 1 and self.step_rad > 0 and self.linear_step_m > 0
                and self.gripper_s >= 0 and self.replan_timeout_s > 0):
            raise ConfigError("step_rad, linear_step_m and replan_timeout_s must be > 0, gripper_s >= 0 and "
                              "speed_fraction in (0, 1]")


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


def _segment_paths(kin, segment: list, q: np.ndarray, R: np.ndarray | None, cfg: RealMotionConfig) -> list:
    """Joint paths (or gripper commands) of ``segment`` from joints ``q``: its waypoints that set an orientation
    are given ``R`` (None: their own), the others keep the current one.

    Raises:
        IKError: a waypoint the arm cannot reach.
    """
    out, q = [], np.asarray(q, dtype=float)
    for step in segment:
        if isinstance(step, GripperCommand):
            out.append(step)
            continue
        start = kin.fk(q)
        goal = tcp_target(step, start, cfg)
        if R is not None and step.approach is not None:
            goal[:3, :3] = R
        if step.linear:
            n = max(1, int(np.ceil(np.linalg.norm(goal[:3, 3] - start[:3, 3]) / cfg.linear_step_m)))
            qs = [q]
            for k in range(1, n + 1):
                T = goal.copy()
                T[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / n
                qs.append(kin.ik(T, qs[-1], restarts=False))  # a straight line: no jump to another branch
        else:
            qs = [q, kin.ik(goal, q)]
        path = _densify(qs, cfg.step_rad)
        out.append(path)
        q = path[-1]
    return out


def guarded_kinematics(arm: PiperArm):
    """The arm's kinematics with its joint limits shrunk by the safety margin: IK solutions the guard accepts."""
    import dataclasses

    m, lim = arm.guard.limits.joint_margin_rad, arm.kin.limits
    return dataclasses.replace(arm.kin, joint_limits=tuple(map(tuple, np.c_[lim[:, 0] + m, lim[:, 1] - m])))


def _same_orientation(a: Waypoint, b: Waypoint) -> bool:
    """True when both waypoints set the same TCP orientation (approach and yaw)."""
    return (b.approach is not None and a.approach is not None
            and np.allclose(np.asarray(a.approach, dtype=float), np.asarray(b.approach, dtype=float), atol=1e-9)
            and abs(float(a.yaw_deg or 0.0) - float(b.yaw_deg or 0.0)) < 1e-9)


def plan_joint_paths(arm: PiperArm, plan: Plan, cfg: RealMotionConfig, q0: np.ndarray) -> list:
    """Each step of ``plan`` as a joint path (N, 6) radians or a gripper command, from joints ``q0``.

    A waypoint that sets the orientation (``approach``) starts a segment that runs to the next one setting another
    orientation (a pre-grasp and its grasp share one); of its yaw and
    the same yaw turned by 180 degrees (the same grasp for a parallel gripper), the one nearer the current joints
    whose whole segment is reachable is used (a grasp whose carry would drive the wrist past its limit is not).

    Raises:
        SafetyError: a waypoint outside the box (before any IK).
        IKError: a waypoint the arm cannot reach.
    """
    arm.guard.check_points([np.asarray(w.position, dtype=float) for w in plan.waypoints])
    kin = guarded_kinematics(arm)
    q, out, steps = np.asarray(q0, dtype=float), [], list(plan.steps)
    i = 0
    while i < len(steps):
        head, j = steps[i], i + 1
        while j < len(steps) and (isinstance(steps[j], GripperCommand) or steps[j].approach is None
                                  or (isinstance(head, Waypoint) and _same_orientation(head, steps[j]))):
            j += 1
        options: list[np.ndarray | None] = [None]
        if isinstance(head, Waypoint) and head.approach is not None:
            R = tcp_target(head, kin.fk(q), cfg)[:3, :3]
            options = sorted([R, R @ _FLIP], key=lambda Rk: _distance(kin, head, Rk, q))
        last: IKError | None = None
        for R in options:
            try:
                seg = _segment_paths(kin, steps[i:j], q, R, cfg)
                break
            except IKError as e:
                last = e
        else:
            raise last  # type: ignore[misc]
        out += seg
        paths = [p for p in seg if not isinstance(p, GripperCommand)]
        q = paths[-1][-1] if paths else q
        i = j
    return out


def _distance(kin, wp: Waypoint, R: np.ndarray, q: np.ndarray) -> float:
    """The largest joint change from ``q`` to the waypoint ``wp`` at rotation ``R`` (inf when unreachable)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, np.asarray(wp.position, dtype=float)
    try:
        return float(np.max(np.abs(kin.ik(T, q) - q)))
    except IKError:
        return float("inf")


def prepare_plan(arm: PiperArm, plan: Plan, cfg: RealMotionConfig | None = None, *, checker=None) -> list:
    """Every check of ``plan`` on ``arm`` before anything is sent: the box, IK, every path point against the guard,
    ``checker`` (a :class:`~hiwe.real.collision.PathChecker`) against the scene, both gripper commands against the
    gripper limits. Returns the steps :func:`send_plan` streams (joint paths (N, 6) radians and gripper commands).

    Raises:
        SafetyError: the plan, a point of it or a gripper command is refused.
        IKError: a waypoint is unreachable.
        MotionPlanningError: a path point brings an arm link into the scene.
    """
    cfg = cfg or RealMotionConfig()
    lim = arm.guard.limits
    if cfg.step_rad > lim.max_joint_step_rad:
        raise SafetyError(f"motion step {cfg.step_rad} rad is over the safety step limit {lim.max_joint_step_rad}")
    dt = cfg.step_rad / (cfg.speed_fraction * lim.max_joint_speed_rad_s)
    if dt > 0.8 * lim.watchdog_s:
        raise SafetyError(f"streaming one point every {dt:.2f} s (step_rad / (speed_fraction x the speed limit)) "
                          f"leaves too little of the {lim.watchdog_s:g} s watchdog: a smaller --motion.step_rad or a "
                          f"larger --motion.speed_fraction")
    arm.guard.check_gripper(cfg.open_width_m, 0.0)
    arm.guard.check_gripper(cfg.close_width_m, cfg.effort)
    steps = plan_joint_paths(arm, plan, cfg, arm.start_joints())
    if checker is not None and cfg.replan:
        steps = _around_the_scene(arm, plan, steps, checker, cfg)
    paths = [s for s in steps if not isinstance(s, GripperCommand)]
    if paths:
        arm.check_path(np.concatenate(paths))
        if checker is not None:
            checker.check_steps(steps, [isinstance(s, Waypoint) and s.linear for s in plan.steps], arm.start_joints())
    return steps


class ReplannedPath(np.ndarray):
    """A joint path (N, 6) radians that RRTConnect re-planned around the scene (a plain array otherwise)."""


def _around_the_scene(arm: PiperArm, plan: Plan, steps: list, checker, cfg: RealMotionConfig) -> list:
    """``steps`` with every free-space path that meets the scene re-planned between its end joints (see the module
    docstring); linear paths and clear ones unchanged. The checker follows the plan's gripper commands (a close
    takes hold of an object, an open lets go: :class:`~hiwe.real.collision.PathChecker`), so a carry is re-planned
    with its object. Re-planned poses are also kept inside the guard's envelope (joint limits less the margin, the
    TCP in the box, link origins above its floor) and densified so that no joint moves more than ``step_rad`` and
    the TCP no more than the guard's TCP step between points.

    Raises:
        MotionPlanningError: a free-space move that meets the scene and that RRTConnect cannot route around it, or
            whose start or goal joints are themselves in the scene.
    """
    out, q = [], np.asarray(arm.start_joints(), dtype=float)
    checker.reset()
    try:
        for n, (step, path) in enumerate(zip(plan.steps, steps, strict=True)):
            if isinstance(path, GripperCommand):
                checker.follow(path, q)
            elif not step.linear and checker.path_collision(path, q, free=True) is not None:
                path = _replanned(n, q, path, arm, checker, cfg)
            out.append(path)
            if not isinstance(path, GripperCommand):
                q = path[-1]
    finally:
        checker.reset()
    return out


def _replanned(n: int, q: np.ndarray, path: np.ndarray, arm: PiperArm, checker, cfg: RealMotionConfig
               ) -> np.ndarray:
    """Move ``n`` of the plan (``path`` from joints ``q``, which meets the scene) routed around it by RRTConnect, in
    the checker's present state."""
    from hiwe.motion.planner import rrtconnect
    from hiwe.real.collision import part_name

    kin, guard = guarded_kinematics(arm), arm.guard
    ends = checker.end_points(q, path[-1])
    for end, qe in (("start", q), ("goal", path[-1])):
        hit = checker.collision(qe, gripper=False)  # the gripper is the planner's business at a move's ends
        if hit is not None:
            raise MotionPlanningError(f"move {n + 1} of the plan: its {end} joints already bring {part_name(hit[0])} "
                                      "into the scene (nothing to re-plan around): nothing was sent")

    def valid(x: np.ndarray) -> bool:
        return guard.pose_problem(x) is None and checker.collision(x, gripper=not checker.near_ends(x, ends)) is None

    verts = rrtconnect(valid, kin.limits, q, path[-1], timeout_s=cfg.replan_timeout_s, seed=n,
                       resolution=cfg.step_rad / 2)
    new = None if verts is None else _fine(kin, verts, cfg.step_rad, guard.limits.max_tcp_step_m)
    if new is None or not all(valid(p) for p in new):
        raise MotionPlanningError(f"move {n + 1} of the plan: its straight joint path brings the arm into the scene "
                                  f"and RRTConnect found no way around it in {cfg.replan_timeout_s:g} s: nothing "
                                  "was sent")
    return new.view(ReplannedPath)


def _fine(kin, verts: np.ndarray, step_rad: float, tcp_step_m: float) -> np.ndarray:
    """(N, 6) joints through the path vertices ``verts[1:]`` from ``verts[0]`` (excluded): no joint changes more
    than ``step_rad`` and the TCP moves at most 90 % of ``tcp_step_m`` between consecutive points."""
    out = []
    for a, b in zip(verts[:-1], verts[1:]):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / step_rad)))
        while True:
            seg = a + (b - a) * (np.arange(1, n + 1)[:, None] / n)
            tcp = np.array([kin.fk(x)[:3, 3] for x in np.vstack([a, seg])])
            if np.max(np.linalg.norm(np.diff(tcp, axis=0), axis=1)) <= 0.9 * tcp_step_m or n > 1000:
                break
            n *= 2
        out.append(seg)
    return np.concatenate(out)


def send_plan(arm: PiperArm, steps: list, cfg: RealMotionConfig | None = None) -> list[dict]:
    """Stream :func:`prepare_plan`'s steps (every joint target through the guard again as it is sent); returns one
    record per step (kind, points, seconds).

    Raises:
        SafetyError: a command refused as it is sent (the arm stops there).
    """
    cfg = cfg or RealMotionConfig()
    dt = cfg.step_rad / (cfg.speed_fraction * arm.guard.limits.max_joint_speed_rad_s)
    records = []
    for s in steps:
        if isinstance(s, GripperCommand):
            if s is GripperCommand.OPEN:
                arm.set_gripper(cfg.open_width_m, 0.0)
            else:
                arm.set_gripper(cfg.close_width_m, cfg.effort)
            arm.sleep(cfg.gripper_s)
            records.append({"kind": s.value, "seconds": cfg.gripper_s})
        else:
            arm.follow(np.asarray(s), dt)
            records.append({"kind": "move", "points": int(len(s)), "seconds": round(len(s) * dt, 3)}
                           | ({"replanned": True} if isinstance(s, ReplannedPath) else {}))
    return records


def execute_plan(arm: PiperArm, plan: Plan, cfg: RealMotionConfig | None = None, *, checker=None) -> list[dict]:
    """:func:`prepare_plan` then :func:`send_plan` (see the module docstring): nothing is sent unless every check
    passed.

    Raises:
        SafetyError, IKError, MotionPlanningError: as :func:`prepare_plan` (nothing is sent) or :func:`send_plan`.
    """
    return send_plan(arm, prepare_plan(arm, plan, cfg, checker=checker), cfg)
