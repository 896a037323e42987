"""Hand-built scene descriptions for the planning tests (world frame = robot base frame, metres, table top z = 0)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hiwe.types import SceneDescription, SceneObject, Workspace


def as_object(name: str, points: np.ndarray) -> SceneObject:
    """A SceneObject whose centre / extent are its points' bounding box, as lifting computes them."""
    p = np.asarray(points, dtype=float)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return SceneObject(name=name, points=p, center=(lo + hi) / 2, extent=hi - lo)


def box_points(
    xy: tuple[float, float], size: tuple[float, float, float], yaw_deg: float = 0.0, n: int = 4
) -> np.ndarray:
    """Points on the top face and the +x side face of a box resting on the table (what a front camera sees)."""
    sx, sy, sz = size
    gx, gy, gz = np.linspace(-sx / 2, sx / 2, n), np.linspace(-sy / 2, sy / 2, n), np.linspace(0.005, sz, n)
    top = [(a, b, sz) for a in gx for b in gy]
    side = [(sx / 2, b, z) for b in gy for z in gz]
    p = np.array(top + side)
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    p[:, :2] = p[:, :2] @ np.array([[c, -s], [s, c]]).T + np.asarray(xy)
    return p


def cube(name: str, xy: tuple[float, float], size: float = 0.05, yaw_deg: float = 0.0) -> SceneObject:
    return as_object(name, box_points(xy, (size, size, size), yaw_deg))


def patch(name: str, xy: tuple[float, float], size: float = 0.17, z: float = 0.001) -> SceneObject:
    """A flat square target patch on the table."""
    g = np.linspace(-size / 2, size / 2, 5)
    return as_object(name, np.array([(xy[0] + a, xy[1] + b, z) for a in g for b in g]))


def scene(
    instruction: str,
    objects: tuple[SceneObject, ...],
    obstacles: np.ndarray | None = None,
    workspace: Workspace | None = None,
) -> SceneDescription:
    return SceneDescription(
        instruction=instruction,
        objects=tuple(objects),
        obstacles=np.zeros((0, 3)) if obstacles is None else np.asarray(obstacles, dtype=float),
        workspace=workspace or Workspace(),
        gripper_open=True,
        tcp_position=np.array([0.30, 0.0, 0.45]),
    )


@pytest.fixture
def scenes():
    """The builders above, as a namespace fixture."""

    return SimpleNamespace(as_object=as_object, box_points=box_points, cube=cube, patch=patch, scene=scene)
