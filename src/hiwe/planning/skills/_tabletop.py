"""Helpers of the rules skills for the tabletop-object tasks (jenga, umbrella, knife, mustard, cup).

They read only a :class:`~hiwe.types.SceneDescription` (named 3D points in the robot base frame, metres) and write
plan-protocol lines; they never see the simulator.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

from hiwe.errors import PlanningError
from hiwe.planning.skills._lines import move_line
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


def top_down_yaw_closing(closing: np.ndarray) -> float:
    """Top-down yaw (degrees, folded into [-90, 90)) whose fingers close along the horizontal ``closing``."""
    return float((np.rad2deg(np.arctan2(closing[0], closing[1])) + 90.0) % 180.0 - 90.0)


def move(p: np.ndarray, **options) -> str:
    """One ``move`` line with positions to the millimetre (3 decimals), as
    :func:`hiwe.planning.skills._lines.move_line` writes it: TCP ``p`` in the world frame, metres; ``approach`` a
    name or a vector; the yaw from ``closing`` (the finger-closing direction) or in degrees; None for both keeps
    the current orientation."""
    return move_line(p, decimals=3, **options)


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
