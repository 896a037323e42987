"""Writing plan-protocol ``move`` lines, shared by the rules skills and the tasks' reference plans.

Formatting and vector geometry only; nothing here reads the simulator.
"""

from __future__ import annotations

import numpy as np

from hiwe.geometry.rotations import normalize, yaw_of


def yaw_for(approach: np.ndarray, closing: np.ndarray) -> float:
    """The protocol's ``yaw`` (degrees) of a gripper approaching along ``approach`` with fingers closing along
    ``closing`` (made orthogonal to the approach first)."""
    z = normalize(approach)
    x = normalize(np.asarray(closing, dtype=float) - (np.asarray(closing, dtype=float) @ z) * z)
    return yaw_of(np.column_stack([x, np.cross(z, x), z]))


def _num(x: float, decimals: int = 4) -> str:
    s = f"{float(x):.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def move_line(
    p: np.ndarray,
    *,
    approach: np.ndarray | str | None = None,
    closing: np.ndarray | None = None,
    yaw: float | None = None,
    linear: bool = False,
    grasp: str | None = None,
    note: str = "",
    decimals: int = 4,
) -> str:
    """One ``move`` line of the plan protocol.

    Args:
        p: (3,) TCP position, world frame, metres.
        approach: a direction name (``"down"``) or a vector; None keeps the current orientation.
        closing: finger-closing direction (vector approaches): the yaw is computed from it.
        yaw: degrees, when given directly (instead of ``closing``).
        linear: straight-line TCP motion.
        grasp: object name for a grasp waypoint.
        note: a comment.
        decimals: decimals of the position (metres); vectors always get 4.
    """
    parts = ["move", _num(p[0], decimals), _num(p[1], decimals), _num(p[2], decimals)]
    if approach is not None:
        if isinstance(approach, str):
            parts.append(f"approach={approach}")
        else:
            a = normalize(approach)
            parts.append(f"approach=({_num(a[0])},{_num(a[1])},{_num(a[2])})")
            if closing is not None:
                yaw = yaw_for(a, closing)
        parts.append(f"yaw={0.0 if yaw is None else float(yaw):.1f}")
    if linear:
        parts.append("linear")
    if grasp is not None:
        parts.append(f'grasp="{grasp}"')
    line = " ".join(parts)
    return f"{line}   # {note}" if note else line
