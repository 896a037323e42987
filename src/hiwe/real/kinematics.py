"""The AgileX Piper's kinematic model: forward kinematics and damped-least-squares IK.

From the arm's published modified (Craig) Denavit-Hartenberg parameters, link i's transform is
``RotX(alpha_i) @ TransX(a_i) @ RotZ(theta_i + q_i) @ TransZ(d_i)``; the table below is the one the piper_sdk's
forward kinematics uses with its default ``dh_is_offset=1`` (joints 2 and 3 offset by 2 degrees), in metres.
The TCP is ``tcp_offset_m`` along the flange's z axis (the gripper's fingertip centre; measure it for your
gripper and put it in the cell file). Frames: the arm's ``base_link`` (z up), metres, radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.errors import IKError

#: Modified DH table (alpha rad, a m, theta offset rad, d m), joints 1..6.
PIPER_DH = np.array([
    [0.0, 0.0, 0.0, 0.123],
    [-np.pi / 2, 0.0, np.deg2rad(-172.22), 0.0],
    [0.0, 0.28503, np.deg2rad(-102.78), 0.0],
    [np.pi / 2, -0.02198, 0.0, 0.25075],
    [-np.pi / 2, 0.0, 0.0, 0.0],
    [np.pi / 2, 0.0, 0.0, 0.091],
])
#: Joint limits, radians (the piper_sdk's defaults), joints 1..6.
PIPER_JOINT_LIMITS = np.array([
    [-2.6179, 2.6179], [0.0, 3.14], [-2.967, 0.0], [-1.745, 1.745], [-1.22, 1.22], [-2.09439, 2.09439],
])
#: A ready pose over the table, radians: the TCP about (0.33, 0, 0.34) m (the dry runs' and the twin's start).
READY_JOINTS = (0.0, 1.0, -1.0, 0.0, 0.5, 0.0)
#: IK restarts (radians) after a stalled descent: the ready pose, the arm turned to either side.
IK_SEEDS = (np.array(READY_JOINTS), np.array([0.6, 1.2, -1.0, 0.0, 0.8, 0.0]),
            np.array([-0.6, 1.2, -1.0, 0.0, 0.8, 0.0]))
#: The gripper's stroke range, metres (the piper_sdk's default).
PIPER_GRIPPER_RANGE = (0.0, 0.07)


def _link(alpha: float, a: float, theta: float, d: float) -> np.ndarray:
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


def euler_zyx(R: np.ndarray) -> np.ndarray:
    """(3,) (rx, ry, rz) radians with ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (the SDK's end-pose convention)."""
    ry = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    return np.array([np.arctan2(R[2, 1], R[2, 2]), ry, np.arctan2(R[1, 0], R[0, 0])])


@dataclass(frozen=True)
class PiperKinematics:
    """Forward and inverse kinematics of the Piper (see the module docstring).

    Attributes:
        tcp_offset_m: TCP distance from the flange along its z axis, metres.
        joint_limits: (6, 2) radians.
    """

    tcp_offset_m: float = 0.13
    joint_limits: tuple[tuple[float, float], ...] = tuple(map(tuple, PIPER_JOINT_LIMITS))

    @property
    def limits(self) -> np.ndarray:
        """(6, 2) joint limits, radians."""
        return np.asarray(self.joint_limits, dtype=float)

    def frames(self, q: np.ndarray) -> list[np.ndarray]:
        """The (4, 4) base-frame poses of links 1..6 and the TCP (7 poses) at joints ``q`` (6,) radians."""
        q = np.asarray(q, dtype=float).reshape(6)
        T, out = np.eye(4), []
        for (alpha, a, theta, d), qi in zip(PIPER_DH, q):
            T = T @ _link(alpha, a, theta + qi, d)
            out.append(T)
        tcp = np.eye(4)
        tcp[2, 3] = self.tcp_offset_m
        out.append(T @ tcp)
        return out

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(4, 4) TCP pose in the base frame at joints ``q`` (6,) radians."""
        return self.frames(q)[-1]

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True when every joint of ``q`` lies inside its limits shrunk by ``margin`` radians."""
        q, lim = np.asarray(q, dtype=float).reshape(6), self.limits
        return bool(np.all(q >= lim[:, 0] + margin) and np.all(q <= lim[:, 1] - margin))

    def ik(self, target: np.ndarray, q0: np.ndarray, *, iters: int = 200, tol_m: float = 1e-4,
           tol_rad: float = 1e-3, damping: float = 0.05, restarts: bool = True) -> np.ndarray:
        """Joints (6,) radians reaching the (4, 4) TCP ``target`` from the start ``q0``, within the joint limits.

        Damped least squares on the position and rotation error, with a numerical Jacobian; joints clipped to their
        limits each step. When the descent from ``q0`` stalls (a joint held at its limit), it is restarted from
        ``q0`` with the forearm and wrist rolls (joints 4 and 6) unwound, then from :data:`IK_SEEDS` (unless
        ``restarts`` is False: a step along a straight line must stay on its branch).

        Raises:
            IKError: no solution within ``tol_m`` / ``tol_rad`` after ``iters`` steps from any start (the message
                gives the residual from ``q0``).
        """
        q0 = np.asarray(q0, dtype=float).reshape(6)
        unwound = q0.copy()
        unwound[[3, 5]] = 0.0
        first: IKError | None = None
        for start in (q0, unwound, *IK_SEEDS) if restarts else (q0,):
            try:
                return self._descend(target, start, iters, tol_m, tol_rad, damping)
            except IKError as e:
                first = first or e
        raise first  # type: ignore[misc]

    def _descend(self, target: np.ndarray, q0: np.ndarray, iters: int, tol_m: float, tol_rad: float,
                 damping: float) -> np.ndarray:
        lim = self.limits
        q = np.clip(np.asarray(q0, dtype=float).reshape(6), lim[:, 0], lim[:, 1])

        def err(qq: np.ndarray) -> np.ndarray:
            T = self.fk(qq)
            dR = target[:3, :3] @ T[:3, :3].T
            angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0))
            axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
            rot = axis * (angle / (2 * np.sin(angle))) if angle > 1e-9 else axis / 2
            return np.concatenate([target[:3, 3] - T[:3, 3], rot])

        for _ in range(iters):
            e = err(q)
            if np.linalg.norm(e[:3]) < tol_m and np.linalg.norm(e[3:]) < tol_rad:
                return q
            J = np.empty((6, 6))
            for j in range(6):
                dq = np.zeros(6)
                dq[j] = 1e-6
                J[:, j] = (e - err(q + dq)) / 1e-6
            step = J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), e)
            q = np.clip(q + step, lim[:, 0], lim[:, 1])
        e = err(q)
        raise IKError(f"Piper IK: no solution for the TCP at {np.round(target[:3, 3], 4).tolist()} m "
                      f"(left {np.linalg.norm(e[:3]) * 1000:.1f} mm, {np.degrees(np.linalg.norm(e[3:])):.2f} deg off)")
