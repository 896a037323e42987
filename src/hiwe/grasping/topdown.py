"""A grasp generator for single-view clouds: top-down grasps across the object's visible extent.

The antipodal generator needs both faces a gripper closes on; one camera (the real cell's) sees an object's top and
the faces toward it, rarely the faces opposite. This generator needs only the visible points: for each yaw of a
grid, the fingers close along the horizontal direction ``c = (sin yaw, cos yaw, 0)`` at a few depths below the
object's top (only the target points connected, within ``link`` of each other, to the one nearest the object's
centre count: a neighbour of the same colour inside HGM's crop is not the object); the width is the extent, along
``c``, of those points in the fingers' height band at that depth
(the object is taken to be as wide at the back as where it is seen), the TCP sits midway across that extent and
over the points' centre along the other horizontal axis. Candidates wider than ``max_width - width_clearance`` are
dropped; HGM's collision filter and selection do the rest. World frame, metres; the approach is straight down.
"""

from __future__ import annotations

import numpy as np

from hiwe.geometry.rotations import gripper_rotation
from hiwe.grasping.base import GraspCandidates, GraspRequest


class TopDownGenerator:
    """Top-down candidates from the visible points (see the module docstring).

    Args:
        yaw_step_deg: the yaw grid's step, degrees (yaws in [-90, 90): a parallel gripper's half turn is the same).
        depths: how far below the target's top the TCP goes, metres.
        finger_length: the height band of points the fingers close on, below the TCP's depth plus this, metres.
        width_clearance: the extent must fit ``max_width - width_clearance``.
        min_points: fewest points in the band for a candidate.
        link: points closer than this are one surface, metres.
    """

    name = "topdown"

    def __init__(self, yaw_step_deg: float = 10.0, depths: tuple[float, ...] = (0.008, 0.015, 0.025),
                 finger_length: float = 0.02, width_clearance: float = 0.01, min_points: int = 5,
                 link: float = 0.008) -> None:
        if not 0 < yaw_step_deg <= 90 or not depths:
            raise ValueError("need 0 < yaw_step_deg <= 90 and at least one depth")
        self.yaws = np.arange(-90.0, 90.0, float(yaw_step_deg))
        self.depths = tuple(float(d) for d in depths)
        self.finger_length, self.width_clearance = float(finger_length), float(width_clearance)
        self.min_points, self.link = int(min_points), float(link)

    def object_points(self, points: np.ndarray, center: np.ndarray) -> np.ndarray:
        """The points connected (within :attr:`link`) to the one nearest ``center`` (3,), metres."""
        from scipy.spatial import cKDTree

        from hiwe.world.segment import graph_components

        if len(points) < 2:
            return points
        label = graph_components(len(points), cKDTree(points).query_pairs(self.link, output_type="ndarray"))
        seed = int(np.argmin(np.linalg.norm(points - np.asarray(center, dtype=float), axis=1)))
        return points[label == label[seed]]

    def generate(self, request: GraspRequest, rng: np.random.Generator) -> GraspCandidates:
        """Candidates for ``request`` (deterministic: ``rng`` is not drawn from)."""
        pts = self.object_points(np.asarray(request.target.points, dtype=float).reshape(-1, 3), request.center)
        poses, widths, quality = [], [], []
        if len(pts) >= self.min_points:
            top = float(pts[:, 2].max())
            for depth in self.depths:
                z = top - depth
                band = pts[(pts[:, 2] >= z - self.finger_length) & (pts[:, 2] <= top)]
                if len(band) < self.min_points:
                    continue
                for yaw in self.yaws:
                    a = np.radians(yaw)
                    c, o = np.array([np.sin(a), np.cos(a)]), np.array([np.cos(a), -np.sin(a)])
                    along, across = band[:, :2] @ c, band[:, :2] @ o
                    width = float(np.ptp(along))
                    if width + self.width_clearance > request.max_width or width <= 0.0:
                        continue
                    xy = c * (along.min() + along.max()) / 2 + o * float(np.median(across))
                    T = np.eye(4)
                    T[:3, :3] = gripper_rotation(np.array([0.0, 0.0, -1.0]), float(yaw))
                    T[:3, 3] = (xy[0], xy[1], max(z, float(pts[:, 2].min())))
                    poses.append(T)
                    widths.append(width)
                    quality.append(1.0 - width / request.max_width)
        order = np.argsort(-np.asarray(quality))[: request.n_candidates] if poses else np.zeros(0, dtype=int)
        P = np.asarray(poses, dtype=float).reshape(-1, 4, 4)[order]
        return GraspCandidates(poses=P, widths=np.asarray(widths, dtype=float)[order], centers=P[:, :3, 3].copy(),
                               quality=np.asarray(quality, dtype=float)[order])


__all__ = ["TopDownGenerator"]
