"""The antipodal generator and the generator contract helpers."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.geometry.cloud import PointCloud
from hiwe.geometry.rotations import gripper_rotation, pose
from hiwe.grasping.antipodal import AntipodalGenerator
from hiwe.grasping.base import M2T2_HAND_DEPTH, GraspCandidates, GraspRequest, tcp_from_hand_base
from hiwe.grasping.collision import GripperModel, split_boxes


def request(target: PointCloud, n: int = 200, pref=(0.0, 0.0, -1.0), cone: float = 45.0) -> GraspRequest:
    return GraspRequest(target, target, target.center(), np.asarray(pref, dtype=float), cone, n, 0.08)


def test_pairs_on_a_cube_close_along_face_normals(scenes):
    cube = scenes.box_surface((0.0, 0.0, 0.025), (0.05, 0.05, 0.05), (200, 0, 0))
    gen = AntipodalGenerator()
    c = gen.generate(request(cube), np.random.default_rng(0))
    assert 0 < len(c) <= 200
    x = c.poses[:, :3, 0]
    assert np.abs(x[:, :2]).max(axis=1).min() > np.cos(np.deg2rad(1.0))  # exact normals: exactly along a face
    np.testing.assert_allclose(c.widths, 0.05, atol=1e-9)
    np.testing.assert_allclose(c.poses[:, :3, 3], c.centers)
    R = c.poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("pji,pjk->pik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert (c.poses[:, 2, 2] <= 1e-6).all()  # never from below
    assert ((c.quality >= 0) & (c.quality <= 1)).all()
    again = gen.generate(request(cube), np.random.default_rng(0))
    np.testing.assert_array_equal(again.poses, c.poses)


def test_rotations_put_the_cone_first():
    gen = AntipodalGenerator(cone_rotations=5)
    np.testing.assert_allclose(gen.rotations_deg(40.0), [0.0, -20.0, 20.0, -40.0, 40.0, -90.0, 90.0, 180.0])
    np.testing.assert_allclose(gen.rotations_deg(120.0)[:5], [0.0, -60.0, 60.0, -120.0, 120.0])
    assert 180.0 in gen.rotations_deg(120.0) and -90.0 not in gen.rotations_deg(120.0)


def test_nothing_graspable_gives_no_candidates(scenes):
    plane = scenes.table_plane(half=0.05)  # all normals parallel: no antipodal pair
    assert len(AntipodalGenerator().generate(request(plane), np.random.default_rng(0))) == 0
    crate = scenes.box_surface((0.0, 0.0, 0.05), (0.12, 0.12, 0.1), (200, 0, 0))  # too wide
    assert len(AntipodalGenerator().generate(request(crate), np.random.default_rng(0))) == 0
    with pytest.raises(ValueError, match="normals"):
        no_normals = PointCloud(plane.points, plane.colors)
        AntipodalGenerator().generate(request(no_normals), np.random.default_rng(0))


def test_m2t2_hand_base_poses_convert_to_tcp():
    R = gripper_rotation([0.0, 0.0, -1.0], 0.0)
    base = pose(R, [0.3, 0.0, 0.2])
    tcp = tcp_from_hand_base(base[None])[0]
    np.testing.assert_allclose(tcp[:3, 3], [0.3, 0.0, 0.2 - M2T2_HAND_DEPTH])
    np.testing.assert_allclose(tcp[:3, :3], R)


def test_candidates_validate_and_select():
    with pytest.raises(ValueError):
        GraspCandidates(np.zeros((2, 4, 4)), np.zeros(3), np.zeros((2, 3)), np.zeros(2))
    c = GraspCandidates(np.tile(np.eye(4), (3, 1, 1)), np.arange(3.0), np.zeros((3, 3)), np.ones(3))
    assert len(c.select(np.array([True, False, True]))) == 2 and len(GraspCandidates.empty()) == 0


def test_gripper_boxes_cover_the_open_fingers_and_split_exactly():
    m = GripperModel()
    low, high = m.boxes(np.array([0.02, 0.06]))
    # Finger boxes start just past the contacts and reach past the fully open finger (0.04 + thickness).
    assert low[0, 0, 0] == pytest.approx(0.01 + m.contact_tolerance)
    assert high[1, 0, 0] >= 0.04 + m.finger_tip_thickness
    assert (high[:, :, 2] <= m.finger_tip + m.margin + 1e-12).all()
    s_lo, s_hi = split_boxes(low, high, 0.03)
    assert (s_hi - s_lo).max() <= 0.03 + 1e-12
    vol = lambda lo, hi: np.prod(hi - lo, axis=-1).sum(axis=-1)  # noqa: E731
    np.testing.assert_allclose(vol(s_lo, s_hi), vol(low, high))


def test_diverse_sampling_spreads_pairs_over_centres_and_axes():
    gen = AntipodalGenerator()
    centers = np.zeros((101, 3))
    centers[:, 0] = np.linspace(0.0, 0.1, 101)
    axes = np.tile([0.0, 1.0, 0.0], (101, 1))
    for seed in range(5):
        pick = np.sort(gen.diverse(centers, axes, 3, np.random.default_rng(seed)))
        assert {0, 100} & set(pick.tolist())  # an end of the line is always taken
        assert np.diff(centers[pick, 0]).min() >= 0.03  # and the picks are spread out
    # Two pairs at one place closing along orthogonal axes are both kept before a near-duplicate.
    c = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.001, 0.0, 0.0]])
    a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    assert set(gen.diverse(c, a, 2, np.random.default_rng(1)).tolist()) in ({0, 1}, {1, 2})
    with pytest.raises(ValueError):
        AntipodalGenerator(sampling="best")
