"""The action primitives of the program baselines: each call appends plan-protocol lines; nothing moves until the
whole program has run and its plan has been validated.

Geometry (world frame = robot base frame, metres; the table top at z = 0), from the PRIVILEGED object states of
:mod:`hiwe.baselines.objects`, written like the tasks' reference solutions (:meth:`hiwe.tasks.base.Task.pick_lines`):

- ``pick(name)``: open; 8 cm above the object's top, fingers across its faces (top-down, yaw from the object's yaw);
  straight down to the grasp height (2 cm under the top, at least 1.5 cm above the table, at most at the centre);
  close; straight up to 10 cm above the top (at least z = 0.15).
- ``place_at(pos)`` / ``place_on(name)``: across above the spot, straight down until the held object's bottom is
  1 cm above ``pos`` (the other object's top centre); open; straight up 8 cm.
- ``push(name, target)``: closed fingers, leaning 20 degrees into the push, from 5 cm behind the object's back face
  at half its height, one straight line until its centre is over ``target`` (x, y), then up.
- ``move_to(pos, yaw=None, linear=False)``, ``open_gripper()``, ``close_gripper()``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hiwe.baselines.objects import ObjectState
from hiwe.errors import ProgramRuntimeError
from hiwe.planning.protocol import move_line
from hiwe.types import Workspace

#: Degrees the closed fingers lean into a push (the tasks' reference push, :class:`hiwe.tasks.put_block.PushBlock`).
PUSH_TILT_DEG = 20.0


def top_down_yaw(box_yaw_deg: float) -> float:
    """Degrees, for a top-down grasp closing across the faces of a box turned ``box_yaw_deg`` about z (the same
    rule as :meth:`hiwe.tasks.base.Task.top_down_yaw`)."""
    a = 90.0 - box_yaw_deg
    return float((a + 45.0) % 90.0 - 45.0)


def as_point(p: Any, n: int = 3, what: str = "a position") -> np.ndarray:
    """``p`` as ``n`` finite floats, else a ProgramRuntimeError saying what was given."""
    try:
        a = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ProgramRuntimeError(f"{what} must be {n} numbers, got {p!r}") from None
    if a.size < n or not np.all(np.isfinite(a[:n])):
        raise ProgramRuntimeError(f"{what} must be {n} finite numbers, got {p!r}")
    return a[:n]


class ActionLog:
    """The plan a program builds: protocol lines and the object in hand.

    Args:
        objects: the PRIVILEGED object states at the episode's start (by name).
        tcp: (3,) the TCP position at the start, world frame, metres.
        workspace: where waypoints may go (a primitive refuses a point outside, with the program's line).
    """

    def __init__(self, objects: dict[str, ObjectState], tcp: np.ndarray, workspace: Workspace | None = None) -> None:
        self.objects = objects
        self.lines: list[str] = []
        self.tcp = np.asarray(tcp, dtype=float).copy()
        self.held: tuple[str, float] | None = None  # (name, its bottom's depth below the TCP, m)
        self.workspace = workspace or Workspace()

    # -- helpers -------------------------------------------------------------------------------------------------

    def obj(self, name: Any) -> ObjectState:
        if not isinstance(name, str) or name not in self.objects:
            raise ProgramRuntimeError(f"unknown object {name!r}; the objects are: {', '.join(sorted(self.objects))}")
        return self.objects[name]

    def _move(self, p: np.ndarray, *, yaw: float | None = None, approach: Any = None, closing: Any = None,
              linear: bool = False) -> None:
        p = np.asarray(p, dtype=float)
        axis = self.workspace.outside_axis(p)
        if axis is not None:
            raise ProgramRuntimeError(
                f"move to ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) leaves the workspace on {'xyz'[axis]} "
                f"[{self.workspace.low[axis]}, {self.workspace.high[axis]}]")
        if yaw is not None and approach is None:
            approach = "down"
        self.lines.append(move_line(p, approach=approach, closing=closing, yaw=yaw, linear=linear))
        self.tcp = p

    def grasp_yaw(self, o: ObjectState) -> float:
        """Degrees: the top-down yaw :meth:`pick` grasps ``o`` with (across the faces of a box turned
        ``o.yaw_deg``)."""
        return top_down_yaw(o.yaw_deg)

    # -- the primitives -------------------------------------------------------------------------------------------

    def open_gripper(self) -> None:
        """Open the gripper (a held object is released)."""
        self.lines.append("open")
        self.held = None

    def close_gripper(self) -> None:
        """Close the gripper."""
        self.lines.append("close")

    def move_to(self, pos: Sequence[float], yaw: float | None = None, linear: bool = False) -> None:
        """Move the TCP to ``pos`` (x, y, z); a ``yaw`` (degrees) points the gripper straight down with that yaw."""
        p = as_point(pos)
        self._move(p, yaw=None if yaw is None else float(as_point([yaw], 1, "yaw")[0]), linear=bool(linear))

    def pick(self, name: str) -> None:
        """Grasp object ``name`` from above and lift it (see the module docstring)."""
        o = self.obj(name)
        c, top = o.center, float(o.hi[2])
        grasp_z = max(min(top - 0.02, float(c[2])), 0.015)
        yaw = self.grasp_yaw(o)
        above, lift = top + 0.08, max(top + 0.10, 0.15)
        self.open_gripper()
        self._move(np.array([c[0], c[1], above]), yaw=yaw)
        self._move(np.array([c[0], c[1], grasp_z]), yaw=yaw, linear=True)
        self.close_gripper()
        self._move(np.array([c[0], c[1], lift]), linear=True)
        self.held = (o.name, grasp_z - float(o.lo[2]))

    def place_at(self, pos: Sequence[float]) -> None:
        """Put the held object down with its bottom 1 cm above ``pos`` (x, y, z) and release it."""
        if self.held is None:
            raise ProgramRuntimeError("place: nothing is held (pick an object first)")
        t = as_point(pos)
        release = float(t[2]) + 0.01 + self.held[1]
        carry = max(float(self.tcp[2]), release + 0.05)
        self._move(np.array([t[0], t[1], carry]))
        self._move(np.array([t[0], t[1], release]), linear=True)
        self.open_gripper()
        self._move(np.array([t[0], t[1], release + 0.08]), linear=True)

    def place_on(self, name: str) -> None:
        """Put the held object down on the top centre of object ``name`` and release it."""
        o = self.obj(name)
        c = o.center
        self.place_at([c[0], c[1], float(o.hi[2])])

    def push(self, name: str, target: Sequence[float]) -> None:
        """Push object ``name`` along the table until its centre is over ``target`` (x, y; a z is ignored)."""
        o = self.obj(name)
        t = as_point(target, 2, "push target")
        p = o.center
        d = t - p[:2]
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            raise ProgramRuntimeError(f"push: {name!r} is already at {t.tolist()}")
        u = d / dist
        back = o.reach(-u)  # centre to its back face, along u
        top = float(o.hi[2])
        start, end, z = p[:2] - u * (back + 0.05), t - u * (back + 0.01), max(float(o.center[2]), 0.01)
        tilt = np.deg2rad(PUSH_TILT_DEG)
        approach = np.array([u[0] * np.sin(tilt), u[1] * np.sin(tilt), -np.cos(tilt)])
        closing = np.array([-u[1], u[0], 0.0])
        self.close_gripper()
        self._move(np.array([*start, top + 0.05]), approach=approach, closing=closing)
        self._move(np.array([*start, z]), linear=True)
        self._move(np.array([*end, z]), linear=True)
        self._move(np.array([*end, top + 0.10]), linear=True)

    def primitives(self) -> dict[str, Callable[..., Any]]:
        """The action primitives by the names a program calls them."""
        return {"open_gripper": self.open_gripper, "close_gripper": self.close_gripper, "move_to": self.move_to,
                "pick": self.pick, "place_at": self.place_at, "place_on": self.place_on, "push": self.push}
