"""Arm motion planning: joint-space paths (straight segment, else OMPL RRTConnect) and straight Cartesian lines.

Every path returned here has been re-checked with the given :class:`~hiwe.motion.collision.CollisionChecker` at
points no more than ``resolution`` radians apart (per joint) along each of its segments. Paths are returned as
:class:`hiwe.types.Trajectory` with consecutive rows at most ``resolution`` apart, ``q[0]`` the start and
``q[-1]`` the goal; they carry no timing (see :mod:`hiwe.motion.executor`).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from hiwe.errors import IKError, MotionPlanningError
from hiwe.motion.collision import CollisionChecker
from hiwe.motion.ik import FLIP_Z, fk, so3_exp, so3_log, solve_ik
from hiwe.sim.robot import PANDA, RobotSpec
from hiwe.types import Trajectory


def densify(path: np.ndarray, resolution: float) -> np.ndarray:
    """Insert points into the piecewise-linear joint path ``path`` ((T, 7) rad) so that consecutive rows differ by
    at most ``resolution`` radians in every joint; the original rows are kept. Returns (T', 7)."""
    path = np.asarray(path, dtype=float)
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:]):
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / resolution)))
        t = (np.arange(1, n + 1) / n)[:, None]
        out.append(a + (b - a) * t)
    return np.concatenate(out, axis=0)


def _describe(checker: CollisionChecker, q: np.ndarray) -> str:
    why = checker.collisions(q)
    if not why:
        return "invalid"
    return "; ".join(
        f"{a} beyond its limit by {d:.4f} rad" if b == "limit" else f"{a} touches {b} ({-d * 1000:.1f} mm deep)"
        for a, b, d in why[:4]
    )


def _first_invalid(checker: CollisionChecker, qa: np.ndarray, qb: np.ndarray, resolution: float) -> np.ndarray:
    n = max(1, int(np.ceil(np.max(np.abs(qb - qa)) / resolution)))
    for i in range(n + 1):
        q = qa + (qb - qa) * (i / n)
        if not checker.is_valid(q):
            return q
    return qb


def _check_endpoints(checker: CollisionChecker, q_start: np.ndarray, q_goal: np.ndarray) -> None:
    for name, q in (("start", q_start), ("goal", q_goal)):
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise MotionPlanningError(f"{name} configuration must be 7 finite joint angles, got {q}")
        if not checker.is_valid(q):
            raise MotionPlanningError(
                f"{name} configuration is invalid: {_describe(checker, q)} (q = {np.round(q, 3).tolist()})"
            )


def _rrtconnect(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    timeout_s: float,
    seed: int,
    resolution: float,
    simplify: str,
) -> np.ndarray | None:
    """OMPL RRTConnect + simplification in the Panda's 7-D joint box; (K, 7) vertices or None."""
    return rrtconnect(checker.is_valid, checker.world.joint_limits, q_start, q_goal, timeout_s=timeout_s, seed=seed,
                      resolution=resolution, simplify=simplify)


def rrtconnect(
    is_valid,
    limits: np.ndarray,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    timeout_s: float = 1.0,
    seed: int = 0,
    resolution: float = 0.02,
    simplify: str = "rope",
) -> np.ndarray | None:
    """OMPL RRTConnect + simplification in any arm's joint box (the Panda's here, the Piper's in
    :mod:`hiwe.real.execute`); OMPL objects stay local.

    Args:
        is_valid: joints (D,) radians -> bool (collision-free and within the limits).
        limits: (D, 2) joint limits, radians (the search box).
        q_start, q_goal: (D,) radians, both valid.
        timeout_s: RRTConnect's time budget, wall seconds.
        seed: OMPL's seed (a plan is reproducible from it).
        resolution: motion-check spacing, radians (Euclidean in joint space).
        simplify: ``"rope"`` (shortcutting + vertex reduction) or ``"max"`` (OMPL's full simplifier).

    Returns:
        (K, D) path vertices from ``q_start`` to ``q_goal`` (not densified, not re-checked), or None: none found.
    """
    from ompl import util as ou

    level = ou.getLogLevel()
    try:
        # OMPL complains (at error level) that reseeding after the first plan "will not lead to deterministic
        # sampling"; it does reseed the generator that every new RNG draws its seed from, and every OMPL object
        # here is created after it, so a plan is reproducible from its seed (tested). Silence that one message.
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed) + 1)  # OMPL rejects seed 0
        ou.setLogLevel(ou.LOG_WARN)  # OMPL informs about every solve() otherwise
        return _rrtconnect_seeded(is_valid, np.asarray(limits, dtype=float), np.asarray(q_start, dtype=float),
                                  np.asarray(q_goal, dtype=float), timeout_s, resolution, simplify)
    finally:
        ou.setLogLevel(level)


def _rrtconnect_seeded(
    is_valid,
    limits: np.ndarray,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    timeout_s: float,
    resolution: float,
    simplify: str,
) -> np.ndarray | None:
    from ompl import base as ob
    from ompl import geometric as og

    dim = len(limits)
    lo, hi = limits[:, 0], limits[:, 1]
    space = ob.RealVectorStateSpace(dim)
    bounds = ob.RealVectorBounds(dim)
    for i in range(dim):
        bounds.setLow(i, float(lo[i]))
        bounds.setHigh(i, float(hi[i]))
    space.setBounds(bounds)
    # Motions are checked at (Euclidean) steps of `resolution`, no coarser than the final per-joint re-check.
    space.setLongestValidSegmentFraction(resolution / space.getMaximumExtent())
    ss = og.SimpleSetup(space)
    buf = np.empty(dim)

    def valid(state) -> bool:
        for i in range(dim):
            buf[i] = state[i]
        return is_valid(buf)

    ss.setStateValidityChecker(valid)
    start, goal = space.allocState(), space.allocState()
    qs, qg = np.clip(q_start, lo, hi), np.clip(q_goal, lo, hi)
    for i in range(dim):
        start[i] = float(qs[i])
        goal[i] = float(qg[i])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    solved = ss.solve(float(timeout_s))
    if not solved or not ss.haveExactSolutionPath():
        return None
    path = ss.getSolutionPath()
    if simplify == "max":
        ss.simplifySolution()  # OMPL's full simplifier: ~5x the collision checks of "rope", similar lengths
        path = ss.getSolutionPath()
    else:
        ps = ss.getPathSimplifier()
        ps.ropeShortcutPath(path)  # deterministic, cheap
        ps.reduceVertices(path)
    states = path.getStates()
    verts = np.array([[s[i] for i in range(dim)] for s in states], dtype=float)
    verts[0], verts[-1] = q_start, q_goal
    return verts


def plan_joint_path(
    checker: CollisionChecker,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    *,
    timeout_s: float = 1.0,
    seed: int = 0,
    resolution: float = 0.02,
    simplify: str = "rope",
) -> Trajectory:
    """A collision-free joint-space path from ``q_start`` to ``q_goal``.

    The straight joint-space segment is tried first; when any point of it (checked every ``resolution`` rad) is
    invalid, OMPL's RRTConnect searches the 7-D joint box (seeded by ``seed``, reproducible), the solution is
    simplified (OMPL's rope shortcutting + vertex reduction, or ``simplifySolution()``), and the result is
    re-checked densely. A path that fails the re-check is replanned (up to three
    tries, with finer OMPL motion checks) before giving up.

    Args:
        checker: validity of configurations (its snapshot is the scene planned in).
        q_start, q_goal: (7,) joint angles, radians.
        timeout_s: RRTConnect time budget per try, wall seconds.
        seed: planner seed.
        resolution: collision-check spacing along the path, radians (max over joints).
        simplify: ``"rope"`` (default: ``ropeShortcutPath`` + ``reduceVertices``, deterministic and cheap) or
            ``"max"`` (``SimpleSetup.simplifySolution()``, OMPL's full simplifier, ~5x the checks).

    Returns:
        :class:`~hiwe.types.Trajectory` with ``q`` of shape (T, 7) (rows at most ``resolution`` apart) and
        ``planner`` ``"linear-joint"`` or ``"rrtconnect"``.

    Raises:
        MotionPlanningError: the start or the goal is invalid (the message says which and what it touches), or no
            path was found in time.
    """
    t0 = time.perf_counter()
    if simplify not in ("rope", "max"):
        raise ValueError(f"simplify must be 'rope' or 'max', got {simplify!r}")
    q_start = np.asarray(q_start, dtype=float).reshape(-1)
    q_goal = np.asarray(q_goal, dtype=float).reshape(-1)
    _check_endpoints(checker, q_start, q_goal)
    if checker.is_segment_valid(q_start, q_goal, resolution):
        return Trajectory(q=densify(np.stack([q_start, q_goal]), resolution), planner="linear-joint",
                          planning_time_s=time.perf_counter() - t0)
    for attempt in range(3):
        verts = _rrtconnect(checker, q_start, q_goal, timeout_s, seed + 7919 * attempt, resolution / (1 + attempt),
                            simplify)
        if verts is None:
            raise MotionPlanningError(
                f"RRTConnect found no collision-free path in {timeout_s:.2f} s from {np.round(q_start, 3).tolist()} "
                f"to {np.round(q_goal, 3).tolist()}"
            )
        if checker.is_path_valid(verts, resolution):
            return Trajectory(q=densify(verts, resolution), planner="rrtconnect",
                              planning_time_s=time.perf_counter() - t0)
    raise MotionPlanningError("RRTConnect paths kept failing the dense re-check; the scene may be too tight")


def _interp_pose(T0: np.ndarray, T1: np.ndarray, s: float) -> np.ndarray:
    """Pose a fraction ``s`` of the way from T0 to T1: position lerp, orientation slerp (geodesic)."""
    T = np.eye(4)
    T[:3, 3] = (1.0 - s) * T0[:3, 3] + s * T1[:3, 3]
    T[:3, :3] = T0[:3, :3] @ so3_exp(s * so3_log(T0[:3, :3].T @ T1[:3, :3]))
    return T


def plan_linear_path(
    model: mujoco.MjModel,
    checker: CollisionChecker,
    q_start: np.ndarray,
    target_pose: np.ndarray,
    *,
    step_m: float = 0.005,
    step_deg: float = 2.0,
    resolution: float = 0.02,
    max_joint_step: float = 0.25,
    allow_flip: bool = True,
    pos_tol: float = 2e-4,
    rot_tol_deg: float = 0.2,
    robot: RobotSpec = PANDA,
) -> Trajectory:
    """A straight-line TCP motion from the pose at ``q_start`` to ``target_pose``.

    The TCP position moves along the segment and its orientation along the shortest rotation (slerp), in steps of
    at most ``step_m`` metres and ``step_deg`` degrees; each step is solved by IK warm-started from the previous
    one (no restarts, so the arm stays on one branch), and each step's configuration and the joint segment to it
    are collision-checked.

    Args:
        model: the world's model.
        checker: validity of configurations (use ``ignore_movable=True`` / ``ignore_entities`` for contact moves).
        q_start: (7,) start joint angles, radians.
        target_pose: (4, 4) final TCP pose, world frame, metres.
        step_m: Cartesian step, metres.
        step_deg: orientation step, degrees.
        resolution: joint-space collision-check spacing between steps, radians.
        max_joint_step: largest joint change allowed between consecutive steps, radians (a bigger jump means a
            singularity or a branch switch, and the line is not followed).
        allow_flip: move to ``target_pose`` turned 180 degrees about its approach axis when that is the smaller
            rotation from the start orientation (the same pose for the parallel gripper). On by default: the
            segment before a linear move usually came from ``solve_ik(..., allow_flip=True)``, and without the
            flip a descent onto the unflipped grasp would turn the wrist by ~180 degrees on the way down.
        pos_tol, rot_tol_deg: IK tolerance per step (metres, degrees).
        robot: the robot's names and placement (default: HiWE's own world's Panda).

    Returns:
        :class:`~hiwe.types.Trajectory` with ``q`` (T, 7) radians, ``planner="linear-cartesian"``.

    Raises:
        IKError: a step along the line has no IK solution (e.g. the line leaves the reachable space).
        MotionPlanningError: the start is invalid, a step collides, or the joints jump.
    """
    t0 = time.perf_counter()
    q_start = np.asarray(q_start, dtype=float).reshape(-1)
    target_pose = np.asarray(target_pose, dtype=float)
    if not checker.is_valid(q_start):
        raise MotionPlanningError(f"start configuration is invalid: {_describe(checker, q_start)}")
    d = mujoco.MjData(model)
    T0 = fk(model, q_start, data=d, robot=robot)
    T1 = target_pose.copy()
    if allow_flip:
        flipped = T1.copy()
        flipped[:3, :3] = T1[:3, :3] @ FLIP_Z
        if np.linalg.norm(so3_log(T0[:3, :3].T @ flipped[:3, :3])) < np.linalg.norm(
                so3_log(T0[:3, :3].T @ T1[:3, :3])):
            T1 = flipped
    dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    ang = float(np.rad2deg(np.linalg.norm(so3_log(T0[:3, :3].T @ T1[:3, :3]))))
    n = max(1, int(np.ceil(max(dist / step_m, ang / step_deg))))
    qs = [q_start]
    q = q_start
    for k in range(1, n + 1):
        Tk = _interp_pose(T0, T1, k / n)
        try:
            q_next = solve_ik(model, Tk, q, max_restarts=0, data=d, pos_tol=pos_tol, rot_tol_deg=rot_tol_deg,
                              robot=robot)
        except IKError as e:
            raise IKError(f"linear move: step {k}/{n} at {np.round(Tk[:3, 3], 4).tolist()} m unreachable: {e}") from e
        jump = float(np.max(np.abs(q_next - q)))
        if jump > max_joint_step:
            raise MotionPlanningError(
                f"linear move: joints jump {jump:.2f} rad at step {k}/{n} near {np.round(Tk[:3, 3], 3).tolist()} m "
                "(singularity or joint limit); the straight line cannot be followed"
            )
        if not checker.is_segment_valid(q, q_next, resolution):
            bad = _first_invalid(checker, q, q_next, resolution)
            raise MotionPlanningError(
                f"linear move: collision at step {k}/{n} near {np.round(Tk[:3, 3], 3).tolist()} m: "
                f"{_describe(checker, bad)}"
            )
        qs.append(q_next)
        q = q_next
    return Trajectory(q=densify(np.stack(qs), resolution), planner="linear-cartesian",
                      planning_time_s=time.perf_counter() - t0)
