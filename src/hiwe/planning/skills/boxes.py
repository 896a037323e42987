"""Rules skills ``close_box`` and ``open_box``: swing a hinged box lid shut or open, from the scene's points only.

Both read two scene objects: the lid (a name with ``lid``, e.g. ``box lid``) and the box (``box``, not ``lid``).
World frame = robot base frame, metres. The lid is not grasped (no ``grasp=``): it is pushed or pinched by
friction, so HGM is not asked.

- **Close** (the lid stands open, flopped outward): the lid is a thin board; the horizontal line of its points'
  least-squares plane is the hinge direction ``e``, and ``p`` the horizontal direction across it from the box's
  centre towards the lid. The lid's points, seen in the vertical plane across the hinge (distance along ``p``,
  height), lie on a line whose slope is the lid's tilt and which meets the box's rim height (the top of the box's
  points) at the hinge. A closed fist (fingers along the lid, pointing at the hinge, their flat side against the
  lid's underside) starts 5 cm under the lid near its free end, comes up to it, and sweeps it along an arc about the
  hinge, 10 degrees a step, until the lid is 35 degrees past vertical and falls shut by itself; then retreats
  upwards.
- **Open** (the lid is shut): the long side of the smallest rectangle around the lid's points' footprint is the
  hinge direction ``e`` (a box's lid hinges along its length, as RLBench's); the hinge is on the lid's long edge on
  the robot's right (-y) side, as in RLBench's box (a convention: a shut lid's points do not show its hinge); its
  free edge on the left. The pointer's points lie inside the lid's outline (about a centimetre in), so its edges are
  taken 6 mm beyond the outermost points. The open gripper, level and pointing at the hinge, fingers closing across
  the board, takes the free edge between its fingertip pads; close; the pinched lid is swung along an arc about the
  hinge (the gripper turning with it) to 108 degrees; open; back off along the lid.
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.planning.protocol import move_line
from hiwe.planning.rules import RulesPlanner
from hiwe.types import SceneDescription, SceneObject

_Z = np.array([0.0, 0.0, 1.0])
#: half thickness of the closed fist across its fingers' flat side, m (the Panda's fingers: 2.1 cm)
FIST_HALF = 0.0105
#: the pointer's points lie this far inside an outline (m): edges are extended by it
EDGE_MARGIN = 0.006


def _words(text: str) -> set[str]:
    return set(re.findall(r"[a-z]+", text.lower()))


def _lid_and_box(scene: SceneDescription) -> tuple[SceneObject, SceneObject] | None:
    lids = [o for o in scene.objects if "lid" in _words(o.name)]
    boxes = [o for o in scene.objects if "box" in _words(o.name) and "lid" not in _words(o.name)]
    return (lids[0], boxes[0]) if len(lids) == 1 and len(boxes) == 1 else None


def _long_axis(xy: np.ndarray) -> np.ndarray:
    """(2,) unit direction of the long side of the smallest-area rectangle around the points ``xy`` (N, 2)."""
    best, axis = np.inf, np.array([1.0, 0.0])
    for a in np.deg2rad(np.arange(0.0, 90.0, 0.5)):
        e = np.array([np.cos(a), np.sin(a)])
        p = np.array([-e[1], e[0]])
        le, lp = np.ptp(xy @ e), np.ptp(xy @ p)
        if le * lp < best:
            best, axis = le * lp, (e if le >= lp else p)
    return axis if axis[0] >= 0 else -axis


def _dirs(u0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Lid direction u and top-face normal n at opening angle ``t`` from the shut direction ``u0`` (horizontal)."""
    return np.cos(t) * u0 + np.sin(t) * _Z, -np.sin(t) * u0 + np.cos(t) * _Z


class _BoxSkill:
    VERBS: frozenset[str] = frozenset()

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = _words(instruction)
        return bool(w & self.VERBS) and bool(w & {"box", "lid"}) and _lid_and_box(scene) is not None

    @staticmethod
    def _objects(scene: SceneDescription) -> tuple[np.ndarray, np.ndarray, SceneObject, SceneObject]:
        pair = _lid_and_box(scene)
        if pair is None:
            raise PlanningError("rules planner: the scene needs one box lid and one box; objects: "
                                + (", ".join(repr(o.name) for o in scene.objects) or "none"))
        lid, box = pair
        lp = np.asarray(lid.points, dtype=float).reshape(-1, 3)
        bp = np.asarray(box.points, dtype=float).reshape(-1, 3)
        if len(lp) < 3 or len(bp) < 1:
            raise PlanningError(f"rules planner: {len(lp)} points on {lid.name!r} cannot give the lid's pose")
        return lp, bp, lid, box


class CloseBoxSkill(_BoxSkill):
    """Close an open box lid with a fist swept about the hinge (see the module docstring)."""

    VERBS = frozenset({"close", "shut"})
    #: the fist's distance from the hinge is the lid's length less this, m (the hand clears the lid's end)
    END_INSET = 0.012
    STOP_DEG = 55.0

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        lp, bp, lid, box = self._objects(scene)
        # the lid's plane (its points' least-squares plane); its horizontal line is the hinge direction
        _, sv, vt = np.linalg.svd(lp - lp.mean(axis=0))
        normal = vt[2]
        if sv[1] < 1e-3 or abs(normal[2]) > 0.97:
            raise PlanningError(f"rules planner: {lid.name!r} lies flat or its points are collinear: it does not "
                                "stand open")
        e2 = np.array([-normal[1], normal[0]]) / np.hypot(normal[0], normal[1])
        p2 = np.array([-e2[1], e2[0]])
        out = np.asarray(lid.center, dtype=float)[:2] - np.asarray(box.center, dtype=float)[:2]
        if p2 @ out < 0:
            p2 = -p2
        e, p = np.r_[e2, 0.0], np.r_[p2, 0.0]
        rim = float(bp[:, 2].max())
        s, z = lp[:, :2] @ p2, lp[:, 2]
        slope, icpt = np.polyfit(s, z, 1)
        if slope < 0.2:
            raise PlanningError(f"rules planner: {lid.name!r} does not rise outward from the box (slope {slope:.2f}); "
                                "it is not standing open beside it")
        s_h = (rim - icpt) / slope
        hinge = s_h * p + float(np.mean(lp[:, :2] @ e2)) * e + rim * _Z
        t0 = float(np.pi - np.arctan(slope))
        length = float(np.max(np.hypot(s - s_h, z - rim))) + EDGE_MARGIN
        r = length - self.END_INSET
        u0 = -p
        off = 0.01 + FIST_HALF  # the lid's underside passes through the hinge; a lid of <= 1 cm

        def at(t: float, gap: float) -> tuple[np.ndarray, np.ndarray]:
            u, n = _dirs(u0, t)
            return hinge + r * u + (off + gap) * n, -u

        lines = [f"# hinge at {np.round(hinge, 3).tolist()} along ({e[0]:.3f}, {e[1]:.3f}); lid open "
                 f"{np.rad2deg(t0):.0f} deg, {length:.3f} m long; the fist sweeps it at {r:.3f} m from the hinge",
                 "close"]
        pt, a = at(t0, 0.05)
        lines.append(move_line(pt, approach=a, closing=e, note="fist under the lid, clear of it"))
        pt, a = at(t0, 0.004)
        lines.append(move_line(pt, approach=a, closing=e, linear=True, note="up to the lid's underside"))
        for deg in np.arange(np.rad2deg(t0) - 10.0, self.STOP_DEG - 1.0, -10.0):
            pt, a = at(np.deg2rad(deg), -0.002)
            lines.append(move_line(pt, approach=a, closing=e, linear=True))
        lines.append(move_line(pt + 0.08 * _Z, linear=True, note="retreat up; the lid falls shut"))
        return lines


class OpenBoxSkill(_BoxSkill):
    """Open a shut box lid by pinching its free edge and swinging it about the hinge (see the module docstring)."""

    VERBS = frozenset({"open", "lift", "raise"})
    STOP_DEG = 108
    #: the board is taken this far below its top face (half of a 1 cm lid), m
    MID_DEPTH = 0.005

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        lp, bp, lid, box = self._objects(scene)
        e2 = _long_axis(lp[:, :2])
        p2 = np.array([-e2[1], e2[0]])
        if p2[1] < 0:
            p2 = -p2  # towards the free edge: the robot's left (+y)
        e, p = np.r_[e2, 0.0], np.r_[p2, 0.0]
        s = lp[:, :2] @ p2
        s_free, s_hinge = float(s.max()) + EDGE_MARGIN, float(s.min()) - EDGE_MARGIN
        top = float(lp[:, 2].max())
        if np.ptp(lp[:, 2]) > 0.03:
            raise PlanningError(f"rules planner: {lid.name!r} is not level (heights span {np.ptp(lp[:, 2]):.3f} m); "
                                "it does not look shut")
        z_mid = top - self.MID_DEPTH
        hinge = s_hinge * p + float(np.mean(lp[:, :2] @ e2)) * e + (top - 2 * self.MID_DEPTH) * _Z
        r = s_free - s_hinge
        u0 = p

        def at(t: float, rr: float = r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            u, n = _dirs(u0, t)
            return hinge + rr * u + self.MID_DEPTH * n, -u, n

        lines = [f"# free edge at {s_free:.3f} m along ({p[0]:.3f}, {p[1]:.3f}), hinge {r:.3f} m behind it at "
                 f"z {hinge[2]:.3f}; the lid's board is taken at z {z_mid:.3f}", "open"]
        pt, a, n = at(0.0, r + 0.06)
        lines.append(move_line(pt, approach=a, closing=n, note="level with the lid, beyond its free edge"))
        pt, a, n = at(0.0)
        lines.append(move_line(pt, approach=a, closing=n, linear=True, note="fingertips around the edge"))
        lines.append("close")
        for deg in (5, *range(12, self.STOP_DEG + 1, 12)):
            pt, a, n = at(np.deg2rad(deg))
            lines.append(move_line(pt, approach=a, closing=n, linear=True))
        lines.append("open")
        lines.append(move_line(pt - 0.06 * a, linear=True, note="back off along the lid"))
        return lines


CLOSE_BOX = CloseBoxSkill()
OPEN_BOX = OpenBoxSkill()
