"""Helpers of the rules skills for the tabletop-object tasks (jenga, umbrella, knife, mustard, cup).

They read only a :class:`~hiwe.types.SceneDescription` (named 3D points in the robot base frame, metres) and write
plan-protocol lines; they never see the simulator.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

from hiwe.errors import PlanningError
from hiwe.geometry.top_down import top_down_yaw_closing
from hiwe.planning.protocol import move_line
from hiwe.types import SceneDescription, SceneObject


def words(text: str) -> list[str]:
    """Lower-case words of ``text``."""
    return re.findall(r"[a-z]+", text.lower())


def find_object(scene: SceneDescription, nouns: Iterable[str], what: str) -> SceneObject:
    """The one scene object whose name holds one of ``nouns`` (a word of it).

    Raises:
        PlanningError: none or several match (the message lists the scene's objects).
    """
    nouns = set(nouns)
    cands = [o for o in scene.objects if nouns & set(words(o.name))]
    if len(cands) == 1:
        return cands[0]
    known = ", ".join(repr(o.name) for o in scene.objects) or "none"
    if not cands:
        raise PlanningError(f"rules planner: the scene has no {what} (objects: {known})")
    raise PlanningError(f"rules planner: {[o.name for o in cands]} could each be the {what}")


def move(p: np.ndarray, **options) -> str:
    """One ``move`` line with positions to the millimetre (3 decimals), as
    :func:`hiwe.planning.protocol.move_line` writes it: TCP ``p`` in the world frame, metres; ``approach`` a
    name or a vector; the yaw from ``closing`` (the finger-closing direction) or in degrees; None for both keeps
    the current orientation."""
    return move_line(p, decimals=3, **options)


def radial_grasp(obj: SceneObject, below_top: float) -> tuple[np.ndarray, float, float]:
    """A top-down grasp of an upright object ``below_top`` metres under its highest point, above its centre, the
    fingers closing radially (along the horizontal line from the robot base through the centre).

    Returns:
        ``(g, yaw, top)``: the (3,) TCP, world frame, metres; the yaw, degrees; the top point's z, metres.
    """
    pts = np.asarray(obj.points, dtype=float).reshape(-1, 3)
    top = float(pts[:, 2].max())
    xy = np.asarray(obj.center, dtype=float)[:2]
    radial = xy / np.linalg.norm(xy) if np.linalg.norm(xy) > 1e-6 else np.array([1.0, 0.0])
    return np.array([xy[0], xy[1], top - below_top]), top_down_yaw_closing(radial), top


def pick_from_above(g: np.ndarray, yaw: float, name: str, above: float, notes: tuple[str, str]) -> list[str]:
    """``open``, a top-down pre-grasp ``above`` metres over the (3,) TCP ``g``, the linear descent to ``g`` that
    grasps ``name``, ``close``; ``notes`` are the two moves' comments."""
    return [
        "open",
        move(g + [0, 0, above], approach="down", yaw=yaw, note=notes[0]),
        move(g, approach="down", yaw=yaw, linear=True, grasp=name, note=notes[1]),
        "close",
    ]


def rectangle_orientation(xy: np.ndarray, step_deg: float = 0.25) -> float:
    """Orientation (degrees in [0, 90)) of a box-shaped object's footprint from points on its outline.

    Points a pointer places on a box's silhouette lie on its footprint's boundary once lifted (vertical faces
    project onto the footprint's edges, top and bottom edges onto them too). For each candidate angle the points'
    bounding rectangle in that frame is taken; the cost is the points' summed distance to its nearest side (zero
    when every point lies on the boundary) plus a small area term that prefers the tight rectangle. The angle of
    least cost is returned (modulo 90 degrees: a rectangle's sides are the angle and the angle + 90).

    Args:
        xy: (N, 2) horizontal point coordinates, metres (N >= 2).
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    grid = np.arange(0.0, 90.0, step_deg)
    r = np.deg2rad(grid)
    d1 = np.stack([np.cos(r), np.sin(r)], axis=1)
    d2 = np.stack([-np.sin(r), np.cos(r)], axis=1)
    p1, p2 = xy @ d1.T, xy @ d2.T  # (N, A)
    dist = np.minimum.reduce([p1 - p1.min(0), p1.max(0) - p1, p2 - p2.min(0), p2.max(0) - p2])
    cost = dist.sum(axis=0) + 0.01 * np.ptp(p1, axis=0) * np.ptp(p2, axis=0)
    return float(grid[int(np.argmin(cost))])


def snap_direction(rough: np.ndarray, sides_deg: float) -> np.ndarray:
    """The horizontal unit vector among the four side directions ``sides_deg + k * 90`` nearest to ``rough``."""
    a0 = np.rad2deg(np.arctan2(rough[1], rough[0]))
    cands = sides_deg + 90.0 * np.arange(-4, 5)
    best = cands[int(np.argmin(np.abs((cands - a0 + 180.0) % 360.0 - 180.0)))]
    return np.array([np.cos(np.deg2rad(best)), np.sin(np.deg2rad(best)), 0.0])
