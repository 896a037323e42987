"""Projection then lifting returns the point; lifting handles invalid depth; rotations are consistent."""

import numpy as np
import pytest

from hiwe.errors import LiftingError
from hiwe.geometry.camera import deproject, project
from hiwe.geometry.lifting import colors_at, depth_at, lift_scene
from hiwe.geometry.rotations import gripper_rotation, mat_to_quat, quat_to_mat, rot_about, yaw_of
from hiwe.types import CameraFrame, ObjectPoints2D, Observation


def _look_at(eye, target):
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def _plane_frame(T, K, size=256, plane_z=0.0):
    """Exact depth image of the plane z = plane_z seen by camera (K, T)."""
    vv, uu = np.mgrid[0:size, 0:size].astype(float)
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu)], -1) @ T[:3, :3].T
    t = (plane_z - T[2, 3]) / rays[..., 2]  # depth along camera z (ray has z_cam = 1)
    depth = np.where(t > 0, t, np.nan).astype(np.float32)
    return CameraFrame("front", np.zeros((size, size, 3), np.uint8), depth, K, T)


K = np.array([[351.68, 0, 127.5], [0, 351.68, 127.5], [0, 0, 1.0]])


def test_projection_then_lifting_returns_the_point_on_synthetic_depth():
    rng = np.random.default_rng(0)
    T = _look_at(np.array([1.37, 0.0, 0.83]), np.array([0.35, 0.0, 0.0]))
    frame = _plane_frame(T, K)
    # Points exactly at pixel centres on the plane: lift must return them to < 1 mm.
    uv = rng.uniform(40, 215, size=(50, 2)).round()
    d = depth_at(frame, uv)
    pts = deproject(uv, d, K, T)
    assert np.allclose(pts[:, 2], 0.0, atol=1e-4)
    uv2, z = project(pts, K, T)
    assert np.allclose(uv2, uv, atol=1e-3)
    back = deproject(uv2, z, K, T)
    assert np.max(np.linalg.norm(back - pts, axis=1)) < 1e-3


def test_lift_scene_names_points_and_drops_invalid_depth():
    T = _look_at(np.array([1.37, 0.0, 0.83]), np.array([0.35, 0.0, 0.0]))
    frame = _plane_frame(T, K)
    depth = np.array(frame.depth)
    depth[100:110, 100:110] = np.nan
    frame = CameraFrame("front", frame.rgb, depth, K, T)
    obs = Observation({"front": frame}, "x", True, np.zeros(3), np.zeros(7))
    pts = {"a": np.array([[60.0, 200.0], [70.0, 210.0], [104.0, 104.0]]), "b": np.array([[150.0, 180.0]] * 3)}
    scene = lift_scene(obs, ObjectPoints2D("front", pts))
    assert [o.name for o in scene.objects] == ["a", "b"]
    assert len(scene.objects[0].points) == 2  # the point on invalid depth is dropped
    assert np.allclose(scene.objects[0].points[:, 2], 0.0, atol=1e-3)

    with pytest.raises(LiftingError, match="no valid depth"):
        lift_scene(obs, ObjectPoints2D("front", {"hole": np.array([[104.0, 104.0], [105.0, 105.0], [103, 106]])}))


def test_quaternion_round_trip_and_gripper_yaw():
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = rot_about(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
        assert np.allclose(quat_to_mat(mat_to_quat(R)), R, atol=1e-9)
        a = rng.normal(size=3)
        yaw = rng.uniform(-179, 179)
        G = gripper_rotation(a, yaw)
        assert np.isclose(np.linalg.det(G), 1.0)
        assert np.allclose(G[:, 1], np.cross(G[:, 2], G[:, 0]))
        assert np.isclose(yaw_of(G), yaw, atol=1e-6)
    down = gripper_rotation(np.array([0, 0, -1.0]), 0.0)
    assert np.allclose(down[:, 0], [0, 1, 0])


def test_malformed_camera_frames_raise_observation_errors():
    from hiwe.errors import ObservationError

    good = np.zeros((4, 4), np.float32)
    with pytest.raises(ObservationError, match="rgb must be"):
        CameraFrame("front", np.zeros((4, 5, 3), np.uint8), good, K, np.eye(4))
    with pytest.raises(ObservationError, match="float32"):
        CameraFrame("front", np.zeros((4, 4, 3), np.uint8), good.astype(np.float64), K, np.eye(4))
    with pytest.raises(ObservationError, match="4x4"):
        CameraFrame("front", np.zeros((4, 4, 3), np.uint8), good, K, np.eye(3))


def test_lifted_colours_are_the_rgb_under_the_rounded_pointer_pixels_of_the_first_view():
    T = _look_at(np.array([1.37, 0.0, 0.83]), np.array([0.35, 0.0, 0.0]))
    plane = _plane_frame(T, K)
    rgb = np.random.default_rng(3).integers(0, 256, size=(256, 256, 3), dtype=np.uint8)
    depth = np.array(plane.depth)
    depth[100:110, 100:110] = np.nan
    front = CameraFrame("front", rgb, depth, K, T)
    side = CameraFrame("side", 255 - rgb, plane.depth, K, T)
    obs = Observation({"front": front, "side": side}, "x", True, np.zeros(3), np.zeros(7))
    # 104.4 rounds down, 70.6 up; (104, 104) has no depth but keeps its colour; (300, 20) is outside the image.
    uv = np.array([[60.0, 200.0], [70.6, 210.4], [104.0, 104.0], [300.0, 20.0]])
    views = [ObjectPoints2D("front", {"a": uv}), ObjectPoints2D("side", {"a": uv[:2], "b": uv[:2]})]
    scene = lift_scene(obs, views)
    a, b = scene.object("a"), scene.object("b")
    assert len(a.points) == 4  # 2 of 4 from the front view (one without depth, one outside), 2 from the side
    want = rgb[[200, 210, 104], [60, 71, 104]]
    assert a.colors.dtype == np.uint8 and a.colors.shape == (3, 3)
    np.testing.assert_array_equal(a.colors, want)  # the first view's pixels only, in the pointer's order
    assert b.colors is None  # not pointed on the first view
    assert colors_at(front, uv[3:]) is None  # every pixel outside the image: no colours
