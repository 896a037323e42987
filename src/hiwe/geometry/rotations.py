"""Rotations: quaternions (w, x, y, z), matrices, and the gripper orientation a language model writes.

The plan protocol describes a gripper orientation by an *approach direction* (where the fingers point) and a
*yaw* in degrees about it. :func:`gripper_rotation` turns that into a rotation matrix whose columns are
(finger-closing axis, z cross x, approach axis), the convention of :mod:`hiwe.types`.
"""

from __future__ import annotations

import numpy as np

#: Named approach directions (world frame) a plan may use instead of a vector.
APPROACH_DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "down": (0.0, 0.0, -1.0),
    "up": (0.0, 0.0, 1.0),
    "forward": (1.0, 0.0, 0.0),
    "backward": (-1.0, 0.0, 0.0),
    "left": (0.0, 1.0, 0.0),
    "right": (0.0, -1.0, 0.0),
}


def normalize(v: np.ndarray) -> np.ndarray:
    """v / |v|; ValueError for a (near-)zero vector."""
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"cannot normalise vector {v}")
    return v / n


def rot_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about the unit ``axis`` (right-hand rule), Rodrigues' formula."""
    a = normalize(axis)
    x, y, z = a
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def gripper_rotation(approach: np.ndarray, yaw_deg: float = 0.0) -> np.ndarray:
    """Rotation matrix of a gripper approaching along ``approach`` with the given yaw.

    At yaw 0 the finger-closing axis is world +y projected onto the plane normal to the approach (world +x when
    the approach is along +-y); ``yaw_deg`` rotates it about the approach axis by the right-hand rule. So a
    top-down grasp (approach ``down``) at yaw 0 closes the fingers along world y, and at yaw 90 along world x
    (rotation about -z turns +y towards +x).

    Args:
        approach: (3,) approach direction, world frame (any length > 0).
        yaw_deg: degrees.

    Returns:
        (3, 3) rotation, columns (closing x, y = z cross x, approach z).
    """
    z = normalize(approach)
    ref = np.array([0.0, 1.0, 0.0])
    if abs(z @ ref) > 0.95:
        ref = np.array([1.0, 0.0, 0.0])
    x = normalize(ref - (ref @ z) * z)
    x = rot_about(z, np.deg2rad(yaw_deg)) @ x
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def yaw_of(rotation: np.ndarray) -> float:
    """Inverse of :func:`gripper_rotation` for the yaw: degrees in (-180, 180] for the rotation's approach axis."""
    R = np.asarray(rotation, dtype=float)
    x0 = gripper_rotation(R[:, 2], 0.0)[:, 0]
    x = R[:, 0]
    return float(np.rad2deg(np.arctan2(np.cross(x0, x) @ R[:, 2], x0 @ x)))


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion -> (3, 3) rotation matrix."""
    w, x, y, z = normalize(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (w, x, y, z) unit quaternion with w >= 0."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[i + 1] = 0.25 * s
        q[j + 1] = (R[j, i] + R[i, j]) / s
        q[k + 1] = (R[k, i] + R[i, k]) / s
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rotation_angle(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle (radians, in [0, pi]) of the relative rotation R1^T R2."""
    c = (np.trace(np.asarray(R1).T @ np.asarray(R2)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def yaw_quat(yaw_rad: float) -> np.ndarray:
    """(w, x, y, z) quaternion of a rotation about world z."""
    return np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])


def pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) homogeneous transform from a rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T
