"""Writing plans: the one writer of ``move`` lines, and whole plans in the text and the JSON form.

:func:`move_line` is how every scripted plan (the ``rules`` planner's skills, the tasks' reference solutions) writes
a waypoint; :func:`plan_to_text` writes a parsed :class:`hiwe.types.Plan` back through the same line layout.
Formatting and vector geometry only; nothing here reads the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np

from hiwe.geometry.rotations import APPROACH_DIRECTIONS, normalize, yaw_of
from hiwe.types import GripperCommand, Plan


def _fmt(x: float, decimals: int | None) -> str:
    """``x`` with ``decimals`` digits after the point (no ``-`` on a zero), or its exact repr when None."""
    x = float(x)
    if decimals is None:
        return repr(x)
    s = f"{x:.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def _quote(name: str) -> str:
    if '"' not in name:
        return f'"{name}"'
    if "'" not in name:
        return f"'{name}'"
    raise ValueError(f"object name {name!r} holds both quote characters and cannot be written in the text form")


def _move_text(
    xyz: Sequence[str], approach: str | None, yaw: str | None, linear: bool, grasp: str | None, note: str = ""
) -> str:
    """The layout of a ``move`` line from its already formatted parts (None / False leaves an option out)."""
    parts = ["move", *xyz]
    if approach is not None:
        parts.append(f"approach={approach}")
    if yaw is not None:
        parts.append(f"yaw={yaw}")
    if linear:
        parts.append("linear")
    if grasp is not None:
        parts.append(f"grasp={_quote(grasp)}")
    line = " ".join(parts)
    return f"{line}   # {note}" if note else line


def yaw_for(approach: np.ndarray, closing: np.ndarray) -> float:
    """The protocol's ``yaw`` (degrees) of a gripper approaching along ``approach`` with fingers closing along
    ``closing`` (both (3,) world-frame vectors; ``closing`` is made orthogonal to the approach first)."""
    z = normalize(approach)
    x = normalize(np.asarray(closing, dtype=float) - (np.asarray(closing, dtype=float) @ z) * z)
    return yaw_of(np.column_stack([x, np.cross(z, x), z]))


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
    yaw_decimals: int = 1,
) -> str:
    """One ``move`` line of the plan protocol, as scripted plans write it.

    Args:
        p: (3,) TCP position, world frame, metres.
        approach: a direction name (``"down"``) or a (3,) vector (normalised, written with 4 decimals); None keeps
            the current orientation (and writes no yaw).
        closing: finger-closing direction (vector approaches): the yaw is computed from it (:func:`yaw_for`).
        yaw: degrees, when given directly (instead of ``closing``); with an approach and no yaw, 0.
        linear: straight-line TCP motion.
        grasp: object name for a grasp waypoint.
        note: a comment written after the step.
        decimals: decimals of the position (metres).
        yaw_decimals: decimals of the yaw (degrees).
    """
    ap = yaw_text = None
    if approach is not None:
        if isinstance(approach, str):
            ap = approach
        else:
            a = normalize(approach)
            ap = f"({_fmt(a[0], 4)},{_fmt(a[1], 4)},{_fmt(a[2], 4)})"
            if closing is not None:
                yaw = yaw_for(a, closing)
        yaw_text = f"{0.0 if yaw is None else float(yaw):.{yaw_decimals}f}"
    xyz = [_fmt(p[0], decimals), _fmt(p[1], decimals), _fmt(p[2], decimals)]
    return _move_text(xyz, ap, yaw_text, linear, grasp, note)


def _approach_to_name(a: np.ndarray) -> str | None:
    a = np.asarray(a, dtype=float)
    for name, v in APPROACH_DIRECTIONS.items():
        if np.array_equal(a, np.asarray(v, dtype=float)):
            return name
    return None


def plan_to_steps(plan: Plan) -> list[dict[str, Any]]:
    """The plan's steps as JSON-ready dicts (the ``"steps"`` list of the JSON form, every key present)."""
    steps: list[dict[str, Any]] = []
    for st in plan.steps:
        if isinstance(st, GripperCommand):
            steps.append({"gripper": st.value})
            continue
        ap: Any = None
        if st.approach is not None:
            ap = _approach_to_name(st.approach) or [float(v) for v in st.approach]
        steps.append(
            {
                "move": [float(v) for v in st.position],
                "approach": ap,
                "yaw": None if st.yaw_deg is None else float(st.yaw_deg),
                "linear": bool(st.linear),
                "grasp": st.grasp,
            }
        )
    return steps


def plan_to_text(plan: Plan, *, decimals: int | None = None) -> str:
    """Write ``plan`` in the text form; ``parse_plan`` of the result gives the same steps.

    Args:
        plan: the plan.
        decimals: digits after the point for positions and yaw (e.g. 3 = millimetres); None writes each number
            exactly (shortest round-tripping repr), so the round trip is exact. Approach vectors get at least 6.
    """
    out = []
    for s in plan_to_steps(plan):
        if "gripper" in s:
            out.append(s["gripper"])
            continue
        ap = s["approach"]
        if isinstance(ap, list):
            ap = "(" + ",".join(_fmt(v, None if decimals is None else max(decimals, 6)) for v in ap) + ")"
        yaw = None if s["yaw"] is None else _fmt(s["yaw"], decimals)
        out.append(_move_text([_fmt(v, decimals) for v in s["move"]], ap, yaw, s["linear"], s["grasp"]))
    return "\n".join(out) + "\n"


def plan_to_json(plan: Plan) -> str:
    """Write ``plan`` in the JSON form (one step per line); ``parse_plan`` of the result gives the same steps."""
    rows = ",\n".join("  " + json.dumps(s, allow_nan=False) for s in plan_to_steps(plan))
    return '{"steps": [\n' + rows + "\n]}\n"
