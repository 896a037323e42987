"""The yaw of a top-down grasp (approach ``down``), from a finger-closing direction or from an object's points.

With approach ``down``, yaw A closes the fingers along (sin A, cos A, 0), world frame (see
:func:`hiwe.geometry.rotations.gripper_rotation`); closing along c and along -c is the same grasp, so the yaws here
are folded into [-90, 90) degrees. Used by the ``rules`` planner and its skills.
"""

from __future__ import annotations

import numpy as np


def top_down_yaw_closing(closing: np.ndarray) -> float:
    """Top-down yaw (degrees, folded into [-90, 90)) whose fingers close along the horizontal ``closing``
    ((2,) or (3,) world-frame vector; its z is ignored)."""
    return float((np.rad2deg(np.arctan2(closing[0], closing[1])) + 90.0) % 180.0 - 90.0)


def top_down_yaw(points: np.ndarray, step_deg: float = 1.0) -> tuple[float, float]:
    """Yaw (degrees, [-90, 90)) of a top-down grasp whose fingers close across the points' narrowest horizontal side.

    With approach ``down``, yaw A closes the fingers along (sin A, cos A, 0) (see
    :func:`hiwe.geometry.rotations.gripper_rotation`). The closing direction chosen minimises the points' extent
    along it (a rotating-calipers width over a ``step_deg`` grid); for an elongated object this is its minor axis,
    and unlike the principal axes it is well defined for a square block. Ties go to the yaw nearest 0.

    Args:
        points: (N, 3) world-frame points, metres.

    Returns:
        ``(yaw_deg, width)``: the yaw and the points' extent along the closing direction, metres.
    """
    xy = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2]
    xy = xy - xy.mean(axis=0)
    yaws = np.arange(-90.0, 90.0, step_deg)
    dirs = np.column_stack([np.sin(np.deg2rad(yaws)), np.cos(np.deg2rad(yaws))])
    proj = xy @ dirs.T
    widths = proj.max(axis=0) - proj.min(axis=0)
    ties = np.flatnonzero(widths <= widths.min() + 1e-4)
    best = ties[np.argmin(np.abs(yaws[ties]))]
    return float(yaws[best]), float(widths[best])
