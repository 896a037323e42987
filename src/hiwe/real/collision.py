"""Scene collision checks of the real arm's joint paths: its links against the sensor world's obstacle cloud.

Every link from the base to the flange is a capsule between consecutive frame origins of the kinematic model
(:meth:`hiwe.real.kinematics.PiperKinematics.frames`; :data:`SEGMENT_RADII`, the twin's shapes: its base cylinder,
then :data:`hiwe.real.twin_model.LINK_RADII`).
A path point collides when an obstacle point lies within a capsule grown by ``clearance``. The obstacle cloud is the
sensor world's arm-free cloud above the table (:class:`hiwe.real.world.RealWorld`), the pointed objects included:
the links never touch anything. The gripper (flange to fingertips) and what it carries are **not** checked here:
they touch the objects by design, and near the grasp it is HGM's collision filter that checks the gripper; on the
way between grasps nothing does yet. Frames: the arm's base frame, metres.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hiwe.errors import MotionPlanningError
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.twin_model import LINK_RADII

#: Radius of each checked segment, metres: base -> frame 1 (the base cylinder), then frame i -> frame i + 1.
SEGMENT_RADII = (0.06, *LINK_RADII[:5])


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


class PathChecker:
    """Checks joint paths against an obstacle cloud (see the module docstring).

    Args:
        obstacles: (N, 3) obstacle points, metres.
        kinematics: the arm's model.
        clearance: how far every link must stay from every obstacle point, metres.
    """

    def __init__(self, obstacles: np.ndarray, kinematics: PiperKinematics | None = None,
                 clearance: float = 0.01) -> None:
        self.points = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.kin = kinematics or PiperKinematics()
        self.clearance = float(clearance)
        self.tree = cKDTree(self.points) if len(self.points) else None

    def collision(self, q: np.ndarray) -> tuple[int, float, np.ndarray] | None:
        """The first segment (1 = the base, 2 = link 1, ...) at joints ``q`` (6,) radians nearer an obstacle than its
        radius plus the clearance: (segment, distance to its surface in metres, the obstacle point), or None."""
        if self.tree is None:
            return None
        origins = [np.zeros(3)] + [F[:3, 3] for F in self.kin.frames(q)[:6]]
        for i, (a, b) in enumerate(zip(origins[:-1], origins[1:])):
            r = SEGMENT_RADII[i] + self.clearance
            mid, half = (a + b) / 2, np.linalg.norm(b - a) / 2
            near = self.tree.query_ball_point(mid, half + r)
            if not near:
                continue
            pts = self.points[near]
            d = _segment_distances(pts, a, b)
            k = int(np.argmin(d))
            if d[k] < r:
                return i + 1, float(d[k] - SEGMENT_RADII[i]), pts[k]
        return None

    def check(self, path: np.ndarray) -> None:
        """Refuse a joint path (N, 6) radians whose any point collides (before anything moves).

        Raises:
            MotionPlanningError: naming the path point, the link and the obstacle point.
        """
        path = np.atleast_2d(np.asarray(path, dtype=float))
        for n, q in enumerate(path):
            hit = self.collision(q)
            if hit is not None:
                link, gap, p = hit
                raise MotionPlanningError(
                    f"path point {n + 1} of {len(path)}: segment {link} of the arm (1 = the base) comes "
                    f"{gap * 100:.1f} cm from the scene at {np.round(p, 3).tolist()} m (clearance "
                    f"{self.clearance * 100:.1f} cm): nothing was sent")


__all__ = ["SEGMENT_RADII", "PathChecker"]
