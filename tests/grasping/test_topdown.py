"""The single-view top-down generator: candidates across an object's visible extent, a same-coloured neighbour
ignored, nothing wider than the gripper."""

from __future__ import annotations

import numpy as np

from hiwe.geometry.cloud import PointCloud
from hiwe.grasping.base import GraspRequest
from hiwe.grasping.topdown import TopDownGenerator


def _box_seen_from_the_front(center, size, step=0.003) -> np.ndarray:
    """The top face and the +x face of an axis-aligned box (what one camera in front of it sees)."""
    cx, cy, h = center[0], center[1], size[2]
    xs = np.arange(cx - size[0] / 2, cx + size[0] / 2 + 1e-9, step)
    ys = np.arange(cy - size[1] / 2, cy + size[1] / 2 + 1e-9, step)
    zs = np.arange(0.0, h + 1e-9, step)
    top = np.array([(x, y, h) for x in xs for y in ys])
    front = np.array([(cx + size[0] / 2, y, z) for y in ys for z in zs])
    return np.vstack([top, front])


def _request(points: np.ndarray, center, max_width=0.07) -> GraspRequest:
    cloud = PointCloud(points=points, colors=np.zeros((len(points), 3), dtype=np.uint8))
    return GraspRequest(target=cloud, scene=cloud, center=np.asarray(center, dtype=float),
                        preferred_approach=np.array([0.0, 0.0, -1.0]), cone_deg=45.0, n_candidates=100,
                        max_width=max_width)


def test_candidates_close_across_the_visible_extent_from_above():
    pts = _box_seen_from_the_front((0.3, 0.0), (0.03, 0.05, 0.04))
    cands = TopDownGenerator().generate(_request(pts, (0.3, 0.0, 0.02)), np.random.default_rng(0))
    assert len(cands) > 0
    np.testing.assert_allclose(cands.poses[:, :3, 2], np.tile([0.0, 0.0, -1.0], (len(cands), 1)), atol=1e-9)
    assert np.all(cands.widths + 0.01 <= 0.07)
    best = int(np.argmin(cands.widths))
    closing = cands.poses[best, :3, 0]
    assert abs(closing[0]) > 0.98 and cands.widths[best] == np.float64(np.ptp(pts[:, 0]))  # across the 3 cm side
    assert np.all(np.abs(cands.centers[:, :2] - [0.3, 0.0]) < 0.03)
    assert np.all((cands.centers[:, 2] < 0.04) & (cands.centers[:, 2] > 0.0))


def test_a_neighbour_of_the_same_colour_is_not_the_object():
    obj = _box_seen_from_the_front((0.3, 0.0), (0.03, 0.03, 0.04))
    wall = _box_seen_from_the_front((0.3, 0.03), (0.1, 0.006, 0.03))  # a bin wall 1.2 cm beside it
    gen = TopDownGenerator()
    kept = gen.object_points(np.vstack([obj, wall]), np.array([0.3, 0.0, 0.02]))
    assert len(kept) == len(obj)
    cands = gen.generate(_request(np.vstack([obj, wall]), (0.3, 0.0, 0.02)), np.random.default_rng(0))
    assert len(cands) > 0 and cands.widths.max() < 0.045


def test_an_object_wider_than_the_gripper_gets_no_candidate():
    pts = _box_seen_from_the_front((0.3, 0.0), (0.09, 0.09, 0.04))
    assert len(TopDownGenerator().generate(_request(pts, (0.3, 0.0, 0.02)), np.random.default_rng(0))) == 0
