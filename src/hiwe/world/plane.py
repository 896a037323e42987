"""The support surface: the table plane estimated from the (robot-free) fused cloud, not a known height.

:func:`fit_table_plane` finds the dominant plane whose normal is within ``max_tilt_deg`` of world +z by RANSAC
(hypotheses from random point triples, scored on a random subsample of the cloud) and refines it by least squares
(SVD of its inliers). All coordinates are in the world frame (robot base frame, metres, z up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.errors import ObservationError


class PlaneNotFoundError(ObservationError):
    """No plane near-horizontal enough with enough inliers in the cloud (too few points, no table in view)."""


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . x + offset = 0`` in the world frame.

    Attributes:
        normal: (3,) float64 unit normal, pointing up (normal[2] > 0).
        offset: the plane's offset d, metres (-d is the plane's height at the world origin along the normal).
        inliers: number of points of the fitted cloud within the fit's distance of the plane.
        inlier_fraction: ``inliers`` over the number of points fitted, in [0, 1].
    """

    normal: np.ndarray
    offset: float
    inliers: int = 0
    inlier_fraction: float = 0.0

    def __post_init__(self) -> None:
        n = np.asarray(self.normal, dtype=float).reshape(3)
        if not np.isclose(np.linalg.norm(n), 1.0, atol=1e-6) or n[2] <= 0:
            raise ValueError(f"normal must be a unit vector pointing up, got {n}")
        n.setflags(write=False)
        object.__setattr__(self, "normal", n)

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance of the (N, 3) world-frame points above the plane, metres (negative below)."""
        return np.asarray(points, dtype=float).reshape(-1, 3) @ self.normal + self.offset

    @property
    def tilt_deg(self) -> float:
        """Angle between the normal and world +z, degrees."""
        return float(np.degrees(np.arccos(np.clip(self.normal[2], -1.0, 1.0))))


def _refine(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane (unit normal up, offset) of (M, 3) points: the centroid and the least-variance axis."""
    c = points.mean(axis=0)
    n = np.linalg.svd(points - c, full_matrices=False)[2][2]
    n = n if n[2] >= 0 else -n
    return n, float(-n @ c)


def fit_table_plane(
    points: np.ndarray,
    *,
    rng: np.random.Generator,
    distance: float = 0.004,
    iterations: int = 256,
    max_tilt_deg: float = 20.0,
    min_inliers: int = 200,
    sample: int = 4000,
) -> Plane:
    """The dominant near-horizontal plane of a cloud (the table top).

    Args:
        points: (N, 3) world-frame points, metres (non-finite rows are ignored), e.g. the robot-free fused cloud.
        rng: the episode's random generator (the fit is reproducible for a given state of it).
        distance: inlier distance from the plane, metres.
        iterations: RANSAC hypotheses (point triples).
        max_tilt_deg: largest angle between a candidate's normal and world +z, degrees.
        min_inliers: fewest inliers (of all N points) a plane needs.
        sample: points scored per hypothesis (a random subsample; the refinement uses every point).

    Returns:
        The plane refined by least squares on its inliers (twice: inliers re-collected after the first fit).

    Raises:
        PlaneNotFoundError: fewer than ``min_inliers`` points, or no near-horizontal plane with that many inliers.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < max(min_inliers, 3):
        raise PlaneNotFoundError(f"table plane: {len(p)} valid points, fewer than the {max(min_inliers, 3)} needed "
                                 "(is the table in view of the cameras?)")
    sub = p[rng.choice(len(p), size=min(sample, len(p)), replace=False)]
    tri = sub[rng.integers(0, len(sub), size=(iterations, 3))]  # (I, 3, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    n = n[good] / norm[good, None]
    n *= np.where(n[:, 2] < 0, -1.0, 1.0)[:, None]
    d = -np.einsum("ij,ij->i", n, tri[good, 0])
    flat = n[:, 2] >= np.cos(np.radians(max_tilt_deg))
    n, d = n[flat], d[flat]
    if len(n) == 0:
        raise PlaneNotFoundError(f"table plane: no candidate plane within {max_tilt_deg} degrees of horizontal")
    score = (np.abs(sub @ n.T + d) < distance).sum(axis=0)  # (hypotheses,)
    best = int(np.argmax(score))
    normal, offset = n[best], float(d[best])
    for _ in range(2):
        inl = np.abs(p @ normal + offset) < distance
        if inl.sum() < max(min_inliers, 3):
            break
        normal, offset = _refine(p[inl])
    count = int((np.abs(p @ normal + offset) < distance).sum())
    if count < min_inliers or normal[2] < np.cos(np.radians(max_tilt_deg)):
        raise PlaneNotFoundError(f"table plane: the best near-horizontal plane has {count} inliers within "
                                 f"{distance * 1000:.1f} mm (need {min_inliers})")
    return Plane(normal=normal, offset=offset, inliers=count, inlier_fraction=count / len(p))
