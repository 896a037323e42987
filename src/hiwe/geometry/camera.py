"""Pinhole camera maths in the OpenCV convention (see :mod:`hiwe.types`).

All functions are vectorised: points are (N, 3) arrays in metres, pixels (N, 2) arrays of (u, v).
"""

from __future__ import annotations

import numpy as np

from hiwe.types import CameraFrame


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the (4, 4) transform ``T`` to (N, 3) points; returns (N, 3)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


def project(points_world: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into the image.

    Args:
        points_world: (N, 3) world-frame points, metres.
        K: (3, 3) intrinsics.
        T_world_camera: (4, 4) camera-to-world transform.

    Returns:
        uv: (N, 2) pixel coordinates (u, v) (meaningless where depth <= 0).
        depth: (N,) depth along the camera z axis, metres.
    """
    pc = transform_points(np.linalg.inv(T_world_camera), points_world)
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (pc[:, :2] / z[:, None]) * np.array([K[0, 0], K[1, 1]]) + np.array([K[0, 2], K[1, 2]])
    return uv, z


def deproject(uv: np.ndarray, depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """Lift pixels with known depth to world points.

    Args:
        uv: (N, 2) pixel coordinates (u, v).
        depth: (N,) depth along the camera z axis, metres (NaN propagates).
        K: (3, 3) intrinsics.
        T_world_camera: (4, 4) camera-to-world transform.

    Returns:
        (N, 3) world-frame points, metres.
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    d = np.asarray(depth, dtype=float).reshape(-1)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * d
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * d
    return transform_points(T_world_camera, np.stack([x, y, d], axis=1))


def sample_depth(depth: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Depth at the nearest pixel of each (u, v); NaN outside the image. Returns (N,) float."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    h, w = depth.shape
    iu = np.rint(uv[:, 0]).astype(int)
    iv = np.rint(uv[:, 1]).astype(int)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    out = np.full(len(uv), np.nan)
    out[inside] = depth[iv[inside], iu[inside]]
    return out


def frame_to_points(frame: CameraFrame, stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every valid pixel of a frame as world points.

    Args:
        frame: an RGB-D frame.
        stride: keep every ``stride``-th pixel in u and v.

    Returns:
        points: (N, 3) world-frame points, metres.
        colors: (N, 3) uint8 RGB.
        pixel: (N, 2) int (u, v) of each point.
    """
    h, w = frame.depth.shape
    vv, uu = np.mgrid[0:h:stride, 0:w:stride]
    d = frame.depth[vv, uu]
    ok = np.isfinite(d)
    uv = np.stack([uu[ok], vv[ok]], axis=1)
    pts = deproject(uv, d[ok], frame.K, frame.T_world_camera)
    return pts, frame.rgb[vv[ok], uu[ok]], uv
