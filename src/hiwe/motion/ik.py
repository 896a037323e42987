"""Inverse and forward kinematics of the Panda's tool centre point (TCP).

The robot is found in the model through a :class:`hiwe.sim.robot.RobotSpec` (default :data:`hiwe.sim.robot.PANDA`,
HiWE's own world). The TCP is its ``tcp_site`` moved ``tcp_offset`` along the site's z axis, midway between the
fingertip pads; its frame has x = the finger-closing axis and z = the approach axis (see :mod:`hiwe.types`). All
poses are (4, 4) homogeneous transforms in the world (= robot base) frame, metres, which lies at the spec's
``origin`` in the model's frame; joint vectors are the 7 arm joints, radians, in the order of the spec's
``arm_joints``.

:func:`solve_ik` is damped least squares with Levenberg-Marquardt-style adaptive damping on ``mj_jacSite``,
clamping to the joint limits after every step and pulling, in the Jacobian's null space, towards the initial
guess. It works on a private :class:`mujoco.MjData` (never the live simulation's), so calling it does not disturb
the simulation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from hiwe.errors import IKError
from hiwe.sim.robot import PANDA, RobotSpec

#: Rotation by pi about the TCP's approach (z) axis: a parallel gripper turned this way makes the same grasp.
FLIP_Z = np.diag([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class _ArmIndex:
    qpos: np.ndarray  # (7,) qpos addresses
    dof: np.ndarray  # (7,) dof addresses
    lo: np.ndarray  # (7,) lower joint limits, rad
    hi: np.ndarray  # (7,) upper joint limits, rad
    site: int  # TCP site id
    body: int  # the site's body
    offset: float  # TCP = site origin + offset * site z, metres
    origin: np.ndarray  # (3,) world frame origin in the model frame, metres


def _arm_index(model: mujoco.MjModel, robot: RobotSpec = PANDA) -> _ArmIndex:
    joints = [model.joint(j) for j in robot.arm_joints]
    site = model.site(robot.tcp_site).id
    rng = np.array([model.jnt_range[j.id] for j in joints], dtype=float)
    return _ArmIndex(
        qpos=np.array([j.qposadr[0] for j in joints]),
        dof=np.array([j.dofadr[0] for j in joints]),
        lo=rng[:, 0].copy(),
        hi=rng[:, 1].copy(),
        site=site,
        body=int(model.site_bodyid[site]),
        offset=float(robot.tcp_offset),
        origin=robot.origin_array,
    )


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) (axis * angle, radians, angle in [0, pi]) of the (3, 3) rotation ``R``."""
    R = np.asarray(R, dtype=float)
    c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(c))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return 0.5 * w
    if np.pi - angle < 1e-4:
        # Near pi the antisymmetric part vanishes; read the axis off the symmetric part, (R + R^T) / 2 =
        # cos(angle) I + (1 - cos(angle)) a a^T, and its sign off the antisymmetric part.
        B = ((R + R.T) / 2.0 - c * np.eye(3)) / (1.0 - c)
        i = int(np.argmax(np.diag(B)))
        axis = B[i] / np.sqrt(max(B[i, i], 1e-12))
        axis /= np.linalg.norm(axis)
        if w @ axis < 0:
            axis = -axis
        return axis * angle
    return w * (angle / (2.0 * np.sin(angle)))


def so3_exp(w: np.ndarray) -> np.ndarray:
    """(3, 3) rotation of the rotation vector ``w`` (3,), radians (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-9:
        return np.eye(3) + k
    return np.eye(3) + (np.sin(th) / th) * k + ((1.0 - np.cos(th)) / th**2) * (k @ k)


def pose_error(T: np.ndarray, target: np.ndarray) -> tuple[float, float]:
    """(position error in metres, rotation error in degrees) between two (4, 4) poses."""
    dp = float(np.linalg.norm(np.asarray(target)[:3, 3] - np.asarray(T)[:3, 3]))
    dr = float(np.linalg.norm(so3_log(np.asarray(T)[:3, :3].T @ np.asarray(target)[:3, :3])))
    return dp, float(np.rad2deg(dr))


def _tcp_model(data: mujoco.MjData, idx: _ArmIndex) -> tuple[np.ndarray, np.ndarray]:
    """(TCP position in the model frame (3,), TCP rotation (3, 3)) from the kinematics in ``data``."""
    R = data.site_xmat[idx.site].reshape(3, 3)
    p = data.site_xpos[idx.site]
    return (p + idx.offset * R[:, 2] if idx.offset else p.copy()), R


def _tcp(data: mujoco.MjData, idx: _ArmIndex) -> np.ndarray:
    p, R = _tcp_model(data, idx)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p - idx.origin
    return T


def fk(
    model: mujoco.MjModel, q: np.ndarray, *, data: mujoco.MjData | None = None, robot: RobotSpec = PANDA
) -> np.ndarray:
    """TCP pose for the arm configuration ``q``.

    Args:
        model: the world's model (must contain the robot ``robot`` describes).
        q: (7,) arm joint angles, radians.
        data: optional scratch :class:`mujoco.MjData` for ``model`` (its arm qpos is overwritten); by default a
            fresh one. Never pass the live simulation's data.
        robot: the robot's names and placement (default: HiWE's own world's Panda).

    Returns:
        (4, 4) TCP pose in the world frame, metres.
    """
    idx = _arm_index(model, robot)
    d = mujoco.MjData(model) if data is None else data
    d.qpos[idx.qpos] = np.asarray(q, dtype=float)
    mujoco.mj_kinematics(model, d)
    return _tcp(d, idx)


def _solve_local(
    model: mujoco.MjModel,
    d: mujoco.MjData,
    idx: _ArmIndex,
    target: np.ndarray,
    q0: np.ndarray,
    q_ref: np.ndarray,
    pos_tol: float,
    rot_tol: float,
    max_iters: int,
) -> tuple[np.ndarray, float, float]:
    """One damped-least-squares descent from ``q0``. Returns (q, position error m, rotation error rad)."""
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    p_t, R_t = target[:3, 3] + idx.origin, target[:3, :3]  # solved in the model frame
    q = np.clip(q0, idx.lo, idx.hi)
    lam = 1e-2
    rot_w = 0.5  # metres per radian: weight of rotation errors against position errors
    null_gain = 0.05
    err_norm = np.inf
    ep = er = np.inf
    e = np.zeros(6)
    eye6 = np.eye(6)
    for _ in range(max_iters):
        d.qpos[idx.qpos] = q
        mujoco.mj_kinematics(model, d)
        mujoco.mj_comPos(model, d)
        p, R = _tcp_model(d, idx)
        e[:3] = p_t - p
        e[3:] = R @ so3_log(R.T @ R_t)  # world-frame rotation vector
        ep, er = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        if ep < pos_tol and er < rot_tol:
            return q, ep, er
        cur = ep + rot_w * er
        # Levenberg-Marquardt: shrink the damping after progress, grow it after a stall.
        lam = max(lam * 0.5, 1e-5) if cur < err_norm else min(lam * 4.0, 1.0)
        err_norm = min(err_norm, cur)
        mujoco.mj_jac(model, d, jacp, jacr, p, idx.body)  # at the TCP (mj_jacSite when the offset is 0)
        Jw = np.vstack([jacp[:, idx.dof], rot_w * jacr[:, idx.dof]])
        ew = np.concatenate([e[:3], rot_w * e[3:]])
        pull = null_gain * (q_ref - q)
        free = np.ones(7, dtype=bool)
        for _pass in range(2):
            Jf = Jw * free
            Jpinv = Jf.T @ np.linalg.solve(Jf @ Jf.T + (lam**2) * eye6, eye6)
            # Null-space pull towards the reference (the initial guess), on the free joints only.
            dq = Jpinv @ ew + (np.eye(7) - Jpinv @ Jf) @ (pull * free)
            # Joints at a limit that the step pushes further out are locked and the step is recomputed.
            blocked = ((q <= idx.lo + 1e-9) & (dq < 0)) | ((q >= idx.hi - 1e-9) & (dq > 0))
            if not np.any(blocked & free):
                break
            free &= ~blocked
        step = float(np.max(np.abs(dq)))
        if step > 0.4:
            dq *= 0.4 / step
        q = np.clip(q + dq, idx.lo, idx.hi)
    d.qpos[idx.qpos] = q
    mujoco.mj_kinematics(model, d)
    ep, er_deg = pose_error(_tcp(d, idx), target)
    return q, ep, np.deg2rad(er_deg)


def solve_ik(
    model: mujoco.MjModel,
    target: np.ndarray,
    q_init: np.ndarray,
    *,
    rng: np.random.Generator | int | None = None,
    pos_tol: float = 1e-3,
    rot_tol_deg: float = 1.0,
    max_restarts: int = 8,
    data: mujoco.MjData | None = None,
    allow_flip: bool = False,
    max_iters: int = 150,
    is_valid: Callable[[np.ndarray], bool] | None = None,
    robot: RobotSpec = PANDA,
) -> np.ndarray:
    """Arm joint angles that put the TCP at ``target``.

    Starts from ``q_init``, then (when that fails) from up to ``max_restarts`` random configurations drawn
    uniformly within the joint limits. Every iterate is clamped to the joint limits.

    Args:
        model: the world's model.
        target: (4, 4) desired TCP pose in the world frame (rotation columns: closing, y, approach), metres.
        q_init: (7,) initial guess, radians; the null-space term pulls towards it and, with ``allow_flip``, the
            solution closer to it (max-abs joint distance) is returned.
        rng: generator or seed for the restarts (default: seed 0, so results are reproducible).
        pos_tol: position tolerance, metres.
        rot_tol_deg: orientation tolerance, degrees.
        max_restarts: random restarts after the attempt from ``q_init``.
        data: optional scratch :class:`mujoco.MjData` of ``model`` (arm qpos overwritten); never the live one.
        allow_flip: also accept ``target`` rotated by 180 degrees about its approach (z) axis, the same grasp for
            a parallel gripper; both are solved and the one closer to ``q_init`` is returned.
        max_iters: iterations per attempt.
        is_valid: optional predicate on (7,) configurations (e.g. ``CollisionChecker.is_valid``); solutions it
            rejects count as failures and the search goes on.
        robot: the robot's names and placement (default: HiWE's own world's Panda).

    Returns:
        (7,) joint angles, radians, within the joint limits.

    Raises:
        IKError: no solution within tolerance; the message gives the best residual.
    """
    target = np.asarray(target, dtype=float)
    if target.shape != (4, 4) or not np.all(np.isfinite(target)):
        raise IKError(f"IK target must be a finite 4x4 pose, got shape {target.shape}")
    q_init = np.asarray(q_init, dtype=float)
    if q_init.shape != (7,):
        raise IKError(f"q_init must have shape (7,), got {q_init.shape}")
    idx = _arm_index(model, robot)
    d = mujoco.MjData(model) if data is None else data
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
    rot_tol = np.deg2rad(rot_tol_deg)
    q_ref = np.clip(q_init, idx.lo, idx.hi)

    targets = [target]
    if allow_flip:
        flipped = target.copy()
        flipped[:3, :3] = target[:3, :3] @ FLIP_Z
        targets.append(flipped)

    best_ep, best_er = np.inf, np.inf
    n_rejected = 0
    solutions: list[np.ndarray] = []
    for k, tgt in enumerate(targets):
        starts = [q_ref]
        if k == 1:
            # The flipped grasp is usually the same arm pose with the last joint turned by pi.
            for s in (np.pi, -np.pi):
                q7 = q_ref.copy()
                q7[6] += s
                if idx.lo[6] <= q7[6] <= idx.hi[6]:
                    starts.append(q7)
        n_random = 0
        while True:
            if starts:
                q0 = starts.pop(0)
            elif n_random < max_restarts:
                q0 = gen.uniform(idx.lo, idx.hi)
                n_random += 1
            else:
                break
            q, ep, er = _solve_local(model, d, idx, tgt, q0, q_ref, pos_tol, rot_tol, max_iters)
            if ep < pos_tol and er < rot_tol:
                if is_valid is None or is_valid(q):
                    solutions.append(q)
                    break
                n_rejected += 1
            elif ep + 0.1 * er < best_ep + 0.1 * best_er:
                best_ep, best_er = ep, er
    if not solutions:
        detail = f"; {n_rejected} solution(s) within tolerance were rejected by is_valid" if n_rejected else ""
        raise IKError(
            f"no IK solution for TCP target at {np.round(target[:3, 3], 4).tolist()} m: best residual "
            f"{best_ep * 1000:.1f} mm / {np.rad2deg(best_er):.2f} deg after {max_restarts} restarts "
            f"(tolerance {pos_tol * 1000:.1f} mm / {rot_tol_deg:.2f} deg){detail}"
        )
    return min(solutions, key=lambda s: float(np.max(np.abs(s - q_init))))
