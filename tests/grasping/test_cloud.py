"""Point-cloud ops (hiwe.geometry.cloud): fusion of synthetic RGB-D frames, voxels, normals, crops."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.geometry.cloud import (
    PointCloud,
    crop_around,
    crop_box,
    estimate_normals,
    fuse_frames,
    voxel_downsample,
)
from hiwe.types import CameraFrame

SIZE = 64


def looking_down(x: float, y: float, height: float = 1.0, f: float = 80.0) -> tuple[np.ndarray, np.ndarray]:
    """K and T_world_camera of an OpenCV camera at (x, y, height) looking straight down (image x = world x)."""
    K = np.array([[f, 0.0, (SIZE - 1) / 2], [0.0, f, (SIZE - 1) / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    T[:3, 3] = (x, y, height)
    return K, T


def table_frame(name: str, x: float = 0.0, robot_block: bool = True) -> CameraFrame:
    """The table plane z = 0 seen from 1 m above; the top-left 16x16 pixels are the robot (entity id 1)."""
    K, T = looking_down(x, 0.0)
    depth = np.ones((SIZE, SIZE), dtype=np.float32)
    depth[0, 0] = np.nan  # an invalid pixel is skipped
    rgb = np.full((SIZE, SIZE, 3), (192, 154, 117), dtype=np.uint8)
    seg = np.zeros((SIZE, SIZE), dtype=np.int32)
    if robot_block:
        seg[:16, :16] = 1
        rgb[:16, :16] = 255
    return CameraFrame(name, rgb, depth, K, T, seg, {0: "table", 1: "robot"})


def test_fuse_drops_robot_pixels_and_downsamples():
    frames = [table_frame("a"), table_frame("b", x=0.05)]
    raw = fuse_frames(frames, voxel=0.0, exclude_robot=False)
    assert len(raw) == 2 * (SIZE * SIZE - 1)
    np.testing.assert_allclose(raw.points[:, 2], 0.0, atol=1e-9)
    assert raw.camera_index.tolist().count(1) == SIZE * SIZE - 1
    np.testing.assert_allclose(raw.camera_positions, [[0.0, 0.0, 1.0], [0.05, 0.0, 1.0]])

    no_robot = fuse_frames(frames, voxel=0.0)
    assert len(no_robot) == 2 * (SIZE * SIZE - 16 * 16)  # the NaN pixel lies in the robot block
    assert not np.all(no_robot.colors == 255, axis=1).any()

    fused = fuse_frames(frames, voxel=0.01)
    assert len(fused) < len(no_robot)
    cells = np.floor(fused.points / 0.01).astype(int)
    assert len(np.unique(cells, axis=0)) == len(fused)  # one point per voxel
    assert fused.colors.dtype == np.uint8 and fused.camera_index is not None

    # Every other pixel with stride 2; an unsegmented frame keeps its robot pixels.
    assert len(fuse_frames(frames[:1], stride=2, voxel=0.0)) < len(no_robot) / 3
    f = table_frame("c")
    bare = CameraFrame(f.name, f.rgb, f.depth, f.K, f.T_world_camera)
    assert len(fuse_frames([bare], voxel=0.0)) == SIZE * SIZE - 1


def test_fused_points_match_the_pixel_rays():
    cloud = fuse_frames([table_frame("a", robot_block=False)], voxel=0.0)
    # Pixel (u, v) = (39, 31) of a camera 1 m up (f = 80, c = 31.5; image x = world x, image y = world -y).
    expect = np.array([(39 - 31.5) / 80.0, -(31 - 31.5) / 80.0, 0.0])
    assert np.linalg.norm(cloud.points - expect, axis=1).min() < 1e-9


def test_normals_of_a_plane_face_the_camera():
    cloud = fuse_frames([table_frame("a", robot_block=False)], voxel=0.0)
    n = estimate_normals(cloud, k=12).normals
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
    assert (n[:, 2] > 0.999).all()  # towards the camera above


def test_normals_without_cameras_point_away_from_the_centroid():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 3))
    sphere = 0.05 * v / np.linalg.norm(v, axis=1, keepdims=True) + [0.3, 0.1, 0.2]
    cloud = PointCloud(sphere, np.zeros((2000, 3), dtype=np.uint8))
    n = estimate_normals(cloud).normals
    radial = (sphere - [0.3, 0.1, 0.2]) / 0.05
    assert np.einsum("ij,ij->i", n, radial).min() > 0.95


def test_crops_and_selection_keep_attributes():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.1, 0.1, size=(1000, 3))
    cloud = estimate_normals(PointCloud(pts, rng.integers(0, 255, (1000, 3), dtype=np.uint8)), k=8)
    box = crop_box(cloud, [-0.05, -0.05, -0.05], [0.05, 0.05, 0.05])
    assert np.all(np.abs(box.points) <= 0.05) and box.normals.shape == (len(box), 3)
    inside = np.all(np.abs(pts) <= 0.05, axis=1).sum()
    assert len(box) == inside
    around = crop_around(cloud, np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0]]), margin=0.01)
    assert np.all((around.points >= [-0.01, -0.01, -0.01]) & (around.points <= [0.03, 0.01, 0.01]))
    assert len(crop_around(cloud, np.zeros((0, 3)), 0.1)) == 0
    np.testing.assert_allclose(crop_box(cloud, [-1] * 3, [1] * 3).center(), (pts.min(0) + pts.max(0)) / 2)
    with pytest.raises(ValueError):
        PointCloud.empty().center()


def test_voxel_downsample_averages_positions_and_colours():
    pts = np.array([[0.001, 0.001, 0.001], [0.003, 0.003, 0.003], [0.011, 0.0, 0.0]])
    cols = np.array([[0, 0, 0], [100, 200, 50], [9, 9, 9]], dtype=np.uint8)
    out = voxel_downsample(PointCloud(pts, cols), 0.01)
    order = np.argsort(out.points[:, 0])
    np.testing.assert_allclose(out.points[order], [[0.002, 0.002, 0.002], [0.011, 0.0, 0.0]])
    np.testing.assert_array_equal(out.colors[order], [[50, 100, 25], [9, 9, 9]])


def test_cloud_validates_shapes():
    with pytest.raises(ValueError):
        PointCloud(np.zeros((3, 3)), np.zeros((2, 3), dtype=np.uint8))
    with pytest.raises(ValueError):
        PointCloud(np.zeros((3, 3)), np.zeros((3, 3)))  # colours must be uint8
    c = PointCloud(np.zeros((3, 3)), np.zeros((3, 3), dtype=np.uint8))
    assert not c.points.flags.writeable
