"""Synthetic tabletop clouds for the grasping tests: boxes on a table plane, exact normals, no renderer."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.geometry.cloud import PointCloud
from hiwe.geometry.lifting import scene_object
from hiwe.geometry.rotations import rot_about
from hiwe.types import SceneObject

TABLE_RGB = (192, 154, 117)
STEP = 0.004


def box_surface(
    center, size, rgb, step: float = STEP, faces: str = "+x-x+y-y+z", yaw_deg: float = 0.0
) -> PointCloud:
    """Points (world frame, metres) on the named faces of a box turned ``yaw_deg`` about z (``+z`` = top; the
    bottom is never seen), ``step``-spaced, with exact outward normals."""
    c = np.asarray(center, dtype=float)
    h = np.asarray(size, dtype=float) / 2.0
    pts, nrm = [], []
    for axis, name in enumerate("xyz"):
        others = [a for a in range(3) if a != axis]
        ga = np.arange(-h[others[0]] + step / 2, h[others[0]], step)
        gb = np.arange(-h[others[1]] + step / 2, h[others[1]], step)
        a, b = np.meshgrid(ga, gb, indexing="ij")
        for sign in (1.0, -1.0):
            if f"{'+' if sign > 0 else '-'}{name}" not in faces:
                continue
            p = np.zeros((a.size, 3))
            p[:, others[0]] = a.ravel()
            p[:, others[1]] = b.ravel()
            p[:, axis] = sign * h[axis]
            n = np.zeros_like(p)
            n[:, axis] = sign
            pts.append(p + c)
            nrm.append(n)
    R = rot_about([0.0, 0.0, 1.0], np.deg2rad(yaw_deg))
    p = (np.concatenate(pts) - c) @ R.T + c
    n = np.concatenate(nrm) @ R.T
    return PointCloud(p, np.tile(np.asarray(rgb, dtype=np.uint8), (len(p), 1)), n)


def table_plane(half: float = 0.25, center=(0.0, 0.0), step: float = STEP) -> PointCloud:
    g = np.arange(-half, half + 1e-9, step)
    x, y = np.meshgrid(g + center[0], g + center[1], indexing="ij")
    p = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    return PointCloud(p, np.tile(np.asarray(TABLE_RGB, dtype=np.uint8), (len(p), 1)), n)


def merge(*clouds: PointCloud, without_table_under: list[tuple] = ()) -> PointCloud:
    """Concatenate clouds; table points under any (center, size) footprint in ``without_table_under`` are removed."""
    pts = np.concatenate([c.points for c in clouds])
    cols = np.concatenate([c.colors for c in clouds])
    nrm = np.concatenate([c.normals for c in clouds])
    keep = np.ones(len(pts), dtype=bool)
    for center, size in without_table_under:
        lo = np.asarray(center[:2]) - np.asarray(size[:2]) / 2
        hi = np.asarray(center[:2]) + np.asarray(size[:2]) / 2
        keep &= ~((pts[:, 2] < 1e-9) & np.all((pts[:, :2] > lo) & (pts[:, :2] < hi), axis=1))
    return PointCloud(pts[keep], cols[keep], nrm[keep])


def box_object(
    name: str, center, size, n: int = 12, seed: int = 0, yaw_deg: float = 0.0, faces: str = "+x-x+y-y+z"
) -> SceneObject:
    """A SceneObject from ``n`` random points on the box's named faces (as lifted pointer points would be)."""
    surf = box_surface(center, size, (0, 0, 0), faces=faces, yaw_deg=yaw_deg)
    rng = np.random.default_rng(seed)
    pts = surf.points[rng.choice(len(surf), size=n, replace=False)]
    return scene_object(name, pts)


class Scenes:
    box_surface = staticmethod(box_surface)
    table_plane = staticmethod(table_plane)
    merge = staticmethod(merge)
    box_object = staticmethod(box_object)

    @staticmethod
    def boxes(*specs: tuple) -> PointCloud:
        """Table + boxes given as (center, size, rgb[, step, faces, yaw_deg]) (table kept under turned boxes)."""
        clouds = [box_surface(*s) for s in specs]
        flat = [(s[0], s[1]) for s in specs if len(s) < 6 or s[5] == 0]
        return merge(table_plane(), *clouds, without_table_under=flat)


@pytest.fixture
def scenes() -> type[Scenes]:
    return Scenes
