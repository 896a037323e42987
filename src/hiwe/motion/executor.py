"""Executing arm paths and gripper commands in the simulation.

:func:`execute_trajectory` time-parameterises a joint path (per-joint speed and acceleration limits, smooth start
and stop, no stop at intermediate rows), streams the set-points to the arm's position servos at every physics
step, then holds the final set-point until the arm is at rest. Every call therefore ends with the arm still,
which is what makes keyframes (rest points and gripper changes) recoverable from a recorded rollout.

The world's servos are PD controllers with gravity compensation (``tau = kp (ctrl - q) - kv qdot``). Streaming
``ctrl = q_ref`` alone would make the arm lag ``(kv + damping) / kp * qdot`` (~0.1 s) behind the reference and cut
corners; with ``feedforward=True`` the set-point leads by that amount, which turns the servo into a PD tracker of
(q_ref, qdot_ref).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import mujoco
import numpy as np

from hiwe.errors import ExecutionError
from hiwe.sim.world import World
from hiwe.types import Trajectory


def time_parameterize(
    path: np.ndarray,
    dt: float,
    *,
    max_joint_speed: float = 1.0,
    max_joint_accel: float = 3.0,
    corner_speed_jump: float = 0.1,
    smoothing_s: float = 0.08,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample a piecewise-linear joint path in time.

    Every joint stays under ``max_joint_speed`` and (before smoothing) ``max_joint_accel``. The arm starts and
    ends at rest and passes the path's interior rows without stopping; at a corner it slows down so that no
    joint's velocity jumps by more than ``corner_speed_jump`` there (collinear rows cost nothing). The speed
    profile along the path is then smoothed over ``smoothing_s`` (a jerk limit: smooth start and stop).

    Args:
        path: (T, 7) joint positions, radians (T >= 1).
        dt: sample period, seconds.
        max_joint_speed: rad/s, per joint.
        max_joint_accel: rad/s^2, per joint.
        corner_speed_jump: largest instantaneous change of a joint's velocity at a corner, rad/s.
        smoothing_s: width of the moving average applied to the path speed, seconds (0: none).

    Returns:
        (q_ref, qd_ref): (N, 7) positions (radians) and velocities (rad/s) at t = dt, 2 dt, ..., N dt; the last
        row of q_ref is exactly ``path[-1]`` and its velocity zero. N = 0 for a path that does not move.
    """
    path = np.asarray(path, dtype=float)
    dof = path.shape[1]
    # Path phase s is measured in "seconds at full speed": a segment takes max_j |dq_j| / v_max at phase speed 1.
    seg = np.max(np.abs(np.diff(path, axis=0)), axis=1) / max_joint_speed if len(path) > 1 else np.zeros(0)
    keep = np.concatenate([[True], seg > 1e-12])
    path, seg = path[keep], seg[seg > 1e-12]
    if len(seg) == 0:
        return np.zeros((0, dof)), np.zeros((0, dof))
    S = float(seg.sum())
    s_knots = np.concatenate([[0.0], np.cumsum(seg)])
    u = np.diff(path, axis=0) / seg[:, None]  # joint velocity (rad/s) per unit phase speed, per segment
    a = max_joint_accel / max_joint_speed  # largest phase acceleration, 1/s^2
    # Phase-speed caps at the vertices: rest at both ends, bounded velocity jumps at corners.
    cap = np.ones(len(path))
    cap[0] = cap[-1] = 0.0
    if len(seg) > 1:
        jump = np.max(np.abs(u[1:] - u[:-1]), axis=1)
        cap[1:-1] = np.minimum(1.0, corner_speed_jump / np.maximum(jump, 1e-12))
    # Backward pass: the speed at each vertex from which the arm can still brake to every later cap.
    vb = cap.copy()
    for k in range(len(seg) - 1, -1, -1):
        vb[k] = min(vb[k], np.sqrt(vb[k + 1] ** 2 + 2.0 * a * seg[k]))
    # Forward integration in time: accelerate at `a` while braking limits and the cruise speed allow.
    s_list, v_list = [], []
    s_cur, v_cur, k = 0.0, 0.0, 0
    end_eps = 2.0 * a * dt * dt
    for _ in range(int(1e7)):
        while k < len(seg) - 1 and s_cur >= s_knots[k + 1]:
            k += 1
        brake = np.sqrt(vb[k + 1] ** 2 + 2.0 * a * max(s_knots[k + 1] - s_cur, 0.0))
        v_cur = min(v_cur + a * dt, 1.0, brake)
        if k == len(seg) - 1 and S - s_cur <= max(v_cur * dt, end_eps):
            s_list.append(S)
            v_list.append(0.0)
            break
        v_cur = max(v_cur, 1e-6)
        s_cur = min(s_cur + v_cur * dt, S)
        s_list.append(s_cur)
        v_list.append(v_cur)
    sdot = np.asarray(v_list)
    width = int(round(smoothing_s / dt))
    if width > 1:
        sdot = np.convolve(sdot, np.ones(width) / width)  # "full": the profile grows by width - 1 samples
    s = np.cumsum(sdot) * dt
    s *= S / s[-1]
    q_ref = np.column_stack([np.interp(s, s_knots, path[:, j]) for j in range(dof)])
    q_ref[-1] = path[-1]
    idx = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, len(seg) - 1)
    qd_ref = u[idx] * sdot[:, None]
    qd_ref[-1] = 0.0
    return q_ref, qd_ref


def _explicit_damping_ratio(world: World) -> float:
    """Largest ``dt * (kv + damping) / M_jj`` over the arm joints (M's diagonal with armature, at the current
    configuration): explicit (Euler) integration of the servos' damping diverges past 2 and rings past ~1.
    HiWE's world (no armature) is ~2; robosuite's Panda (armature 0.7-5 kg m^2) is ~0.4."""
    m, d = world.model, world.data
    kv = -m.actuator_biasprm[world.arm_act, 2] + m.dof_damping[world.arm_dof]
    M = d.qM[m.dof_Madr[world.arm_dof]]
    with np.errstate(divide="ignore"):
        return float(np.max(m.opt.timestep * kv / np.where(M > 0, M, 0.0)))


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average along axis 0 (edges padded with the end values)."""
    if width <= 1 or len(x) == 0:
        return x
    pad = width // 2
    xp = np.concatenate([np.repeat(x[:1], pad, 0), x, np.repeat(x[-1:], pad, 0)], axis=0)
    c = np.cumsum(np.concatenate([np.zeros((1, x.shape[1])), xp], axis=0), axis=0)
    return (c[width:] - c[:-width])[: len(x)] / width


def execute_trajectory(
    world: World,
    traj: Trajectory,
    *,
    max_joint_speed: float = 1.0,
    max_joint_accel: float = 3.0,
    settle_tol: float = 1e-2,
    settle_timeout_s: float = 2.0,
    on_step: Callable[[World], None] | None = None,
    frame_every: int = 10,
    feedforward: bool = True,
    max_tracking_error: float = 0.3,
    max_final_error: float = 0.05,
) -> float:
    """Track ``traj`` with the arm, then hold its last configuration until the arm is at rest.

    The path starts from the arm's current configuration (``world.q`` is prepended when ``traj.q[0]`` differs);
    the gripper set-point is left as it is.

    Args:
        world: the simulation (stepped in place).
        traj: the path; ``traj.q`` (T, 7) radians.
        max_joint_speed: rad/s per joint.
        max_joint_accel: rad/s^2 per joint (ramps at the start and the end).
        settle_tol: the arm is at rest when every joint speed stays below this (rad/s) for 10 steps.
        settle_timeout_s: longest hold after the path, simulated seconds.
        on_step: called as ``on_step(world)`` every ``frame_every`` physics steps (and once at the end), e.g. to
            record video frames.
        frame_every: physics steps between ``on_step`` calls.
        feedforward: lead the servo set-points by the servo's velocity lag (see the module docstring).
        max_tracking_error: abort when a joint falls this far (radians) behind the reference while moving.
        max_final_error: after the hold, the largest joint error (radians) accepted.

    Returns:
        Simulated seconds spent (moving and settling).

    Raises:
        ExecutionError: the arm was blocked or diverged (tracking error too large during or after the path).
    """
    q_path = np.asarray(traj.q, dtype=float)
    if q_path.ndim != 2 or q_path.shape[1] != 7 or len(q_path) == 0 or not np.all(np.isfinite(q_path)):
        raise ExecutionError(f"trajectory must be a finite (T, 7) array, got shape {q_path.shape}")
    m, d = world.model, world.data
    if m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER and _explicit_damping_ratio(world) > 1.0:
        warnings.warn(
            "the world uses MuJoCo's Euler integrator: the arm servos' velocity gain is integrated explicitly and, "
            "without enough joint inertia (armature), the wrist joints chatter (~0.4 rad/s) at rest, so the arm "
            "never settles; build the world with option.integrator = implicitfast",
            RuntimeWarning,
            stacklevel=2,
        )
    dt = float(m.opt.timestep)
    q_now = world.q
    if np.max(np.abs(q_path[0] - q_now)) > 1e-6:
        q_path = np.vstack([q_now, q_path])
    q_ref, qd_ref = time_parameterize(q_path, dt, max_joint_speed=max_joint_speed, max_joint_accel=max_joint_accel)
    ctrl = q_ref
    if feedforward and len(q_ref):
        kp = m.actuator_gainprm[world.arm_act, 0]
        kv = -m.actuator_biasprm[world.arm_act, 2] + m.dof_damping[world.arm_dof]
        ctrl = q_ref + _smooth(qd_ref, max(1, int(round(0.02 / dt)))) * (kv / kp)
        ctrl[-1] = q_ref[-1]
    steps = 0

    def tick() -> None:
        nonlocal steps
        world.step(1)
        steps += 1
        if on_step is not None and steps % frame_every == 0:
            on_step(world)

    for i in range(len(ctrl)):
        world.set_arm_target(ctrl[i])
        tick()
        if i % 10 == 0:
            err = np.abs(d.qpos[world.arm_qpos] - q_ref[i])
            if float(err.max()) > max_tracking_error:
                j = int(err.argmax())
                world.set_arm_target(d.qpos[world.arm_qpos].copy())
                raise ExecutionError(
                    f"arm blocked or diverging: joint {j + 1} is {err[j]:.3f} rad off the reference "
                    f"{i * dt:.2f} s into a {len(ctrl) * dt:.2f} s {traj.planner} motion"
                )
    q_goal = q_path[-1]
    world.set_arm_target(q_goal)
    still = 0
    for _ in range(int(np.ceil(settle_timeout_s / dt))):
        tick()
        still = still + 1 if float(np.max(np.abs(d.qvel[world.arm_dof]))) < settle_tol else 0
        if still >= 10:
            break
    if on_step is not None and steps % frame_every != 0:
        on_step(world)
    err = np.abs(world.q - q_goal)
    if float(err.max()) > max_final_error:
        j = int(err.argmax())
        raise ExecutionError(
            f"arm did not reach the end of the {traj.planner} motion: joint {j + 1} is {err[j]:.3f} rad off "
            f"(limit {max_final_error} rad) after {settle_timeout_s:.1f} s of holding; blocked?"
        )
    return steps * dt


def actuate_gripper(
    world: World,
    open_: bool,
    *,
    timeout_s: float = 1.0,
    on_step: Callable[[World], None] | None = None,
    frame_every: int = 10,
    speed_tol: float = 1e-3,
    min_time_s: float = 0.04,
) -> float:
    """Open or close the gripper and step until the fingers stop moving (the arm keeps its set-point).

    Args:
        world: the simulation (stepped in place).
        open_: True to open (0.08 m), False to close (force-limited squeeze).
        timeout_s: longest wait, simulated seconds.
        on_step: called as ``on_step(world)`` every ``frame_every`` physics steps (and once at the end).
        frame_every: physics steps between ``on_step`` calls.
        speed_tol: the fingers are still when both joint speeds stay below this (m/s) for 10 steps.
        min_time_s: simulated seconds always stepped first (the fingers need a moment to start moving).

    Returns:
        Simulated seconds spent.
    """
    m, d = world.model, world.data
    dt = float(m.opt.timestep)
    finger_dof = np.array([m.jnt_dofadr[m.jnt_qposadr.tolist().index(a)] for a in world.finger_qpos])
    world.set_gripper(open_)
    steps, still = 0, 0
    n_min = int(np.ceil(min_time_s / dt))
    for _ in range(int(np.ceil(timeout_s / dt))):
        world.step(1)
        steps += 1
        if on_step is not None and steps % frame_every == 0:
            on_step(world)
        still = still + 1 if float(np.max(np.abs(d.qvel[finger_dof]))) < speed_tol else 0
        if steps >= n_min and still >= 10:
            break
    if on_step is not None and steps % frame_every != 0:
        on_step(world)
    return steps * dt


def hold(world: World, seconds: float, *, on_step: Callable[[World], None] | None = None,
         frame_every: int = 10) -> None:
    """Step ``world`` for ``seconds`` of simulated time with the arm and gripper set-points unchanged, calling
    ``on_step(world)`` every ``frame_every`` physics steps (no-op for 0 s)."""
    n = int(np.ceil(seconds / float(world.model.opt.timestep) - 1e-9)) if seconds > 0 else 0
    for i in range(1, n + 1):
        world.step(1)
        if on_step is not None and i % frame_every == 0:
            on_step(world)
