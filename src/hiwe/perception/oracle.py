"""The oracle pointer: PRIVILEGED. It reads the simulator's ground-truth instance masks.

It is an upper bound and an ablation, never a perception method: it points at the entities the task declares
relevant (``Task.relevant_objects``), with points spread over each object's mask, and emits them in the same
``{object: (x, y), ...}`` text a PointVLM writes, read back by the shared parser.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage

from hiwe.errors import PointingError
from hiwe.geometry.sampling import farthest_point_order
from hiwe.perception.parse import format_object_points, parse_object_points
from hiwe.types import CameraFrame, ObjectPoints2D


def spread_points(mask: np.ndarray, n: int, erode: int = 2, rng: np.random.Generator | None = None) -> np.ndarray:
    """``n`` pixels spread over a mask by farthest-point sampling, starting at the pixel nearest its centroid
    (or, with ``rng``, at a pixel it draws).

    Args:
        mask: (H, W) bool.
        n: number of points (fewer when the mask has fewer pixels).
        erode: erosion iterations first (keeps points off the silhouette edge, where depth is unreliable);
            skipped when it would empty the mask.
        rng: draws the first point among the (eroded) mask's pixels; None: the one nearest the centroid.

    Returns:
        (n, 2) float64 pixel coordinates (u, v); (0, 2) for an empty mask.
    """
    m = mask
    if erode > 0:
        eroded = ndimage.binary_erosion(mask, iterations=erode)
        if eroded.any():
            m = eroded
    vv, uu = np.nonzero(m)
    if len(uu) == 0:
        return np.zeros((0, 2))
    pix = np.stack([uu, vv], axis=1).astype(float)
    first = None if rng is None else int(rng.integers(len(pix)))
    return pix[farthest_point_order(pix, n, first)]


class OraclePointer:
    """PRIVILEGED pointer from ground-truth segmentation (an upper bound, named so everywhere).

    Args:
        objects: entity names to point at (the task's ``relevant_objects``).
        n_points: points per object (>= 3, as PointVLM's).
        erode: mask erosion before sampling, pixels.
    """

    name = "oracle"

    @classmethod
    def from_config(cls, config: Any, relevant_objects: tuple[str, ...] = ()) -> OraclePointer:
        """Build from the stage's :class:`~hiwe.perception.config.PointerConfig` (``n_points``, ``oracle.erode``);
        PRIVILEGED: ``relevant_objects`` are the task's relevant entities."""
        return cls(relevant_objects, n_points=config.n_points, erode=config.oracle.erode)

    def __init__(self, objects: tuple[str, ...] | list[str], n_points: int = 5, erode: int = 2) -> None:
        if n_points < 3:
            raise ValueError("the oracle emits at least 3 points per object, as PointVLM does")
        self.objects = tuple(objects)
        self.n_points = n_points
        self.erode = erode

    def point(self, frame: CameraFrame, instruction: str) -> ObjectPoints2D:
        """Points on each relevant object visible in ``frame`` (``instruction`` is not needed by an oracle)."""
        if frame.segmentation is None:
            raise PointingError(f"the oracle pointer needs segmentation, camera {frame.name} has none")
        points = {}
        for obj in self.objects:
            pts = spread_points(frame.mask(obj), self.n_points, self.erode)
            if len(pts) > 0:
                points[obj] = pts
        if not points:
            raise PointingError(f"none of {list(self.objects)} is visible in camera {frame.name}")
        text = format_object_points(points)
        return ObjectPoints2D(camera=frame.name, points=parse_object_points(text, frame.size), raw_text=text)
