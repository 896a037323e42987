"""Validation: raw steps -> a :class:`hiwe.types.Plan` (workspace, waypoint cap, approach, grasp-then-close)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from hiwe.errors import (
    OutOfWorkspaceError,
    PlanParseError,
    PlanValidationError,
    TooManyWaypointsError,
)
from hiwe.geometry.rotations import APPROACH_DIRECTIONS
from hiwe.planning.protocol.extract import extract_plan_body
from hiwe.planning.protocol.json_form import parse_json_steps
from hiwe.planning.protocol.schema import MAX_WAYPOINTS, STEP_SYNTAX
from hiwe.planning.protocol.text import parse_text_steps
from hiwe.planning.protocol.where import Where
from hiwe.types import GripperCommand, Plan, PlanStep, Waypoint, Workspace


def _approach_vector(v: Iterable[float], where: Where) -> np.ndarray:
    a = np.asarray(list(v), dtype=float)
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise where.fail(PlanValidationError, "approach vector has zero length; give a direction such as (0,0,-1)")
    return a / n


def _approach_name(name: str, where: Where) -> np.ndarray:
    key = name.strip().lower()
    if key not in APPROACH_DIRECTIONS:
        raise where.fail(
            PlanParseError,
            f"unknown approach direction {name!r}; use one of {', '.join(APPROACH_DIRECTIONS)} or a vector (x,y,z)",
        )
    return np.array(APPROACH_DIRECTIONS[key], dtype=float)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _bounds_text(ws: Workspace) -> str:
    return ", ".join(f"{a} in [{lo:.3f}, {hi:.3f}]" for a, lo, hi in zip("xyz", ws.low, ws.high))


def _resolve_name(name: str, object_names: list[str] | None, where: Where) -> str:
    if object_names is None or name in object_names:
        return name
    folded = [o for o in object_names if " ".join(o.split()).casefold() == " ".join(name.split()).casefold()]
    if len(folded) == 1:
        return folded[0]
    known = ", ".join(repr(o) for o in object_names) or "none"
    raise where.fail(
        PlanValidationError, f"grasp names {name!r}, which is not an object in the scene; objects: {known}"
    )


def _make_waypoint(
    fields: dict[str, Any], where: Where, index: int, ws: Workspace, object_names: list[str] | None
) -> Waypoint:
    ap = fields["approach"]
    approach = None
    if isinstance(ap, str):
        approach = _approach_name(ap, where)
    elif ap is not None:
        approach = _approach_vector(ap, where)
    if fields["yaw"] is not None and approach is None:
        raise where.fail(
            PlanValidationError, "yaw is given without approach; give approach= too (yaw turns about the approach axis)"
        )
    pos = np.asarray(fields["position"], dtype=float)
    k = ws.outside_axis(pos, tol=1e-9)
    if k is not None:
        axis = "xyz"[k]
        side, bound = (">=", ws.low[k]) if pos[k] < ws.low[k] else ("<=", ws.high[k])
        raise where.fail(
            OutOfWorkspaceError,
            f"waypoint {index} is outside the workspace: {axis} = {pos[k]:.3f} m but {axis} must be "
            f"{side} {bound:.3f} m (workspace {_bounds_text(ws)})",
        )
    grasp = _resolve_name(fields["grasp"], object_names, where) if fields["grasp"] is not None else None
    return Waypoint(
        position=_readonly(pos),
        approach=None if approach is None else _readonly(approach),
        yaw_deg=fields["yaw"],
        linear=bool(fields["linear"]),
        grasp=grasp,
    )


def parse_plan(
    text: str,
    workspace: Workspace,
    *,
    max_waypoints: int = MAX_WAYPOINTS,
    object_names: Iterable[str] | None = None,
) -> Plan:
    """Parse and validate a plan in the text or the JSON form (see :mod:`hiwe.planning.protocol`).

    Args:
        text: the planner's answer, verbatim (reasoning, fences and a ``PLAN:`` line allowed around the plan).
        workspace: every waypoint's position (world frame, metres) must lie in this box.
        max_waypoints: the most ``move`` steps allowed.
        object_names: the scene's object names; when given, every ``grasp=`` must name one of them (an exact
            match, or the only one equal up to letter case and spacing, which is then used).

    Returns:
        The plan; ``raw_text`` is ``text`` verbatim. Approach vectors are unit length; arrays are read-only.

    Raises:
        PlanParseError: unreadable line, number, JSON or option; ambiguous placement of the plan.
        UnknownCommandError: a command other than move / open / close (e.g. ``rotate``, ``gripper half``).
        NonFiniteValueError: a NaN or infinite number.
        OutOfWorkspaceError: a waypoint outside ``workspace`` (the message names the waypoint and the bound).
        TooManyWaypointsError: more than ``max_waypoints`` moves.
        PlanValidationError: no steps; a zero-length approach vector; yaw without approach; a grasp of an
            unknown object; a grasp waypoint not followed by ``close``.
    """
    if not isinstance(text, str):
        raise PlanParseError(f"the plan must be text, got {type(text).__name__}")
    names = None if object_names is None else list(object_names)
    form, body = extract_plan_body(text)
    raw_steps = parse_json_steps(body) if form == "json" else parse_text_steps(body)
    if not raw_steps:
        raise PlanValidationError(f"the plan has no steps; {STEP_SYNTAX}")

    steps: list[PlanStep] = []
    wheres: list[Where] = []
    n_waypoints = 0
    for where, item in raw_steps:
        if isinstance(item, GripperCommand):
            steps.append(item)
        else:
            n_waypoints += 1
            steps.append(_make_waypoint(item, where, n_waypoints, workspace, names))
        wheres.append(where)

    if n_waypoints > max_waypoints:
        k = 0
        for where, st in zip(wheres, steps):
            k += isinstance(st, Waypoint)
            if k == max_waypoints + 1:
                raise where.fail(
                    TooManyWaypointsError,
                    f"this is waypoint {k}, but a plan may have at most {max_waypoints} waypoints (this one has "
                    f"{n_waypoints}); merge or drop waypoints",
                )
    for i, (where, st) in enumerate(zip(wheres, steps)):
        if isinstance(st, Waypoint) and st.grasp is not None:
            nxt = steps[i + 1] if i + 1 < len(steps) else None
            if nxt != GripperCommand.CLOSE:
                got = "the plan ends" if nxt is None else f"step {i + 2} is {_describe(nxt)}"
                raise where.fail(
                    PlanValidationError,
                    f"the grasp of {st.grasp!r} must be followed directly by 'close', but {got}",
                )
    return Plan(steps=tuple(steps), raw_text=text)


def _describe(step: PlanStep) -> str:
    return f"'{step.value}'" if isinstance(step, GripperCommand) else "a move"
