"""HGM's region of interest: the object-centred cloud cut out of the fused scene.

Geometry first (a box around the object's 3D points, the table plane dropped by height), then, optionally, colour:
a point stays when its colour is close to one of the object's reference colours. Colours are compared in a
shading-tolerant space, the hue-saturation disc (:func:`chroma`): a face in shadow and a face in light of the
same object land close together, while brightness-only differences (white vs grey, red vs maroon) are not
separated. That is a deliberate trade: renders and real cameras vary brightness far more between faces than hue.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hiwe.geometry.cloud import PointCloud


def chroma(colors: np.ndarray) -> np.ndarray:
    """(N, 3) uint8 RGB -> (N, 2) hue-saturation disc coordinates (radius = saturation in [0, 1], angle = hue).

    The chroma plane projection of RGB divided by the value (max channel), so that scaling a colour's brightness
    leaves it unchanged; black and greys map to the origin.
    """
    c = np.asarray(colors, dtype=float).reshape(-1, 3) / 255.0
    value = c.max(axis=1)
    alpha = c[:, 0] - 0.5 * (c[:, 1] + c[:, 2])
    beta = (np.sqrt(3.0) / 2.0) * (c[:, 1] - c[:, 2])
    scale = np.where(value > 1e-3, 1.0 / np.maximum(value, 1e-3), 0.0)
    return np.stack([alpha, beta], axis=1) * scale[:, None]


def color_mask(colors: np.ndarray, reference: np.ndarray, tolerance: float) -> np.ndarray:
    """(N,) bool: colours within ``tolerance`` (disc units, see :func:`chroma`) of any (M, 3) reference colour."""
    if len(reference) == 0 or len(colors) == 0:
        return np.zeros(len(colors), dtype=bool)
    d, _ = cKDTree(chroma(reference)).query(chroma(colors), k=1)
    return d <= tolerance


def dominant_colors(colors: np.ndarray, tolerance: float, min_support: float = 0.25) -> np.ndarray:
    """The (R, 3) colours that at least ``min_support`` of all R lie within ``tolerance`` of (in the chroma disc).

    Drops the stray references a point on a silhouette picks up from a neighbour or the table, while keeping
    every colour of a multi-coloured object that covers a fair share of its points.
    """
    colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    if len(colors) < 3:
        return colors
    c = chroma(colors)
    support = (np.linalg.norm(c[:, None, :] - c[None, :, :], axis=2) <= tolerance).mean(axis=1)
    return colors[support >= min(min_support, support.max())]


def reference_colors(
    cloud: PointCloud,
    object_points: np.ndarray,
    *,
    object_colors: np.ndarray | None = None,
    table_height: float = 0.005,
    tolerance: float = 0.25,
    radius: float = 0.01,
    k: int = 4,
) -> np.ndarray:
    """The object's reference colours: its :func:`dominant_colors` among

    ``object_colors`` when given ((M, 3) uint8, sampled by the caller from the image under the object's 2D
    points), otherwise the colours of the ``k`` cloud points above the table nearest each of the object's (M, 3)
    points, within ``radius`` metres.

    Returns:
        (R, 3) uint8 RGB, possibly empty.
    """
    if object_colors is not None:
        return dominant_colors(object_colors, tolerance)
    object_points = np.asarray(object_points, dtype=float).reshape(-1, 3)
    above = cloud.points[:, 2] > table_height
    if not above.any() or len(object_points) == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    pts = cloud.points[above]
    kk = int(min(k, len(pts)))
    d, idx = cKDTree(pts).query(object_points, k=kk)
    d, idx = d.reshape(len(object_points), kk), idx.reshape(len(object_points), kk)
    return dominant_colors(cloud.colors[above][idx[d <= radius]], tolerance)


def above_table(cloud: PointCloud, table_height: float = 0.005) -> PointCloud:
    """The points higher than ``table_height`` above the table plane z = 0 (metres)."""
    return cloud.select(cloud.points[:, 2] > table_height)
