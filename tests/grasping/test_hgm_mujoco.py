"""HGM end to end in MuJoCo: render the four cameras, fuse, lift a few mask pixels, grasp the cube."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

mujoco = pytest.importorskip("mujoco")

from hiwe.geometry.camera import deproject  # noqa: E402
from hiwe.geometry.cloud import fuse_frames  # noqa: E402
from hiwe.geometry.lifting import scene_object  # noqa: E402
from hiwe.geometry.rotations import yaw_quat  # noqa: E402
from hiwe.grasping.hgm import HGM, HGMConfig  # noqa: E402
from hiwe.sim.world import WorldBuilder  # noqa: E402

CUBES = {  # name: (position, yaw in degrees, rgba)
    "red cube": ((0.35, 0.05, 0.025), 0.0, (1.0, 0.0, 0.0, 1.0)),
    "green cube": ((0.45, -0.12, 0.025), 30.0, (0.0, 0.6, 0.0, 1.0)),
}


@pytest.fixture(scope="module")
def scene():
    b = WorldBuilder()
    for name, (pos, yaw, rgba) in CUBES.items():
        body = b.add_body(name, pos=list(pos), quat=list(yaw_quat(np.deg2rad(yaw))))
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025] * 3, rgba=list(rgba), mass=0.125)
    world = b.build()
    world.step(100)  # settle on the table
    obs = world.observe("pick up the cube")
    truth = {n: world.data.xpos[world.entity_bodies(n)[0]].copy() for n in CUBES}
    rot = {n: world.data.xmat[world.entity_bodies(n)[0]].reshape(3, 3).copy() for n in CUBES}
    yield obs, truth, rot
    world.close()


def lift_mask_pixels(frame, name: str, n: int, rng: np.random.Generator):
    """``n`` random pixels of the object's eroded mask, lifted to world points; also their image colours."""
    mask = ndimage.binary_erosion(frame.mask(name), iterations=1)
    vv, uu = np.nonzero(mask)
    k = rng.choice(len(uu), size=min(n, len(uu)), replace=False)
    uv = np.stack([uu[k], vv[k]], axis=1).astype(float)
    return deproject(uv, frame.depth[vv[k], uu[k]], frame.K, frame.T_world_camera), frame.rgb[vv[k], uu[k]]


@pytest.mark.parametrize("name,cameras", [("red cube", ("front",)), ("green cube", ("front", "wrist"))])
def test_hgm_grasps_the_rendered_cube(scene, name, cameras):
    obs, truth, rot = scene
    cloud = fuse_frames(obs.cameras.values())
    assert len(cloud) > 1000
    rng = np.random.default_rng(0)
    lifted = [lift_mask_pixels(obs.cameras[c], name, 6, rng) for c in cameras]
    obj = scene_object(name, np.concatenate([p for p, _ in lifted]))
    colors = np.concatenate([c for _, c in lifted])

    for kwargs in ({}, {"object_colors": colors}):
        g = HGM(HGMConfig()).grasp(obj, cloud, **kwargs)
        assert np.linalg.norm(g.pose[:3, 3] - truth[name]) < 0.015
        face_normals = rot[name][:, :2]  # the cube's side-face normals (world)
        assert np.degrees(np.arccos(np.abs(face_normals.T @ g.pose[:3, 0]).max())) < 10.0
        assert g.width == pytest.approx(0.05, abs=0.006)
        assert np.degrees(np.arccos(-g.pose[2, 2])) <= 45.0 + 1e-6
        assert np.linalg.det(g.pose[:3, :3]) == pytest.approx(1.0)


def test_fused_cloud_has_no_robot_and_sees_the_cubes(scene):
    obs, truth, _ = scene
    with_robot = fuse_frames(obs.cameras.values(), exclude_robot=False)
    cloud = fuse_frames(obs.cameras.values())
    assert len(cloud) < len(with_robot)
    assert cloud.points[:, 2].max() < 0.06  # only the table and the cubes remain (the arm is higher)
    for p in truth.values():
        near = np.linalg.norm(cloud.points - p, axis=1) < 0.04
        assert near.sum() > 100
    np.testing.assert_allclose(np.median(cloud.points[cloud.points[:, 2] < 0.01, 2]), 0.0, atol=1e-3)
