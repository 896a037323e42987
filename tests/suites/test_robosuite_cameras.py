"""robosuite's cameras as HiWE frames: pixels lifted with their depth, K and T land on the objects robosuite placed.

Ground truth is robosuite's own state (body poses and geom sizes from ``env.sim``), never HiWE's pipeline.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hiwe.geometry.camera import deproject, project
from hiwe.geometry.lifting import lift_points
from hiwe.perception.oracle import OraclePointer

CAMERAS = ("front", "side", "wrist", "frontview")


def _box(env, body: str):
    """(centre in HiWE's frame (3,), rotation (3, 3), half sizes (3,)) of ``body``'s collision box."""
    w = env.world
    m, d = w.model, w.data
    b = m.body(body).id
    g = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
             and m.geom_contype[g])
    return d.geom_xpos[g] - w.robot.origin_array, d.geom_xmat[g].reshape(3, 3), m.geom_size[g].copy()


def _surface_distance(points: np.ndarray, centre: np.ndarray, R: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Unsigned distance of each (N, 3) point to the box's surface, metres."""
    q = np.abs((points - centre) @ R) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + np.abs(inside)


@pytest.mark.parametrize("seed", [0, 3])
def test_every_camera_lifts_the_cube_onto_its_surface(lift_env, seed):
    lift_env.reset(seed)
    centre, R, half = _box(lift_env, "cube_main")
    for cam in CAMERAS:
        f = lift_env.world.render(cam)
        assert f.depth.dtype == np.float32 and f.rgb.shape == (256, 256, 3)
        vv, uu = np.nonzero(f.mask("red cube"))
        assert len(uu) > 20, f"{cam}: cube hardly visible"
        pts = deproject(np.stack([uu, vv], 1).astype(float), f.depth[vv, uu], f.K, f.T_world_camera)
        dist = _surface_distance(pts, centre, R, half)
        assert np.median(dist) < 0.002, f"{cam}: median {np.median(dist):.4f} m off the cube's surface"
        assert np.percentile(dist, 90) < 0.01, f"{cam}: p90 {np.percentile(dist, 90):.4f} m off the cube's surface"


def test_oracle_points_lift_to_within_a_centimetre_of_the_cube(lift_env):
    lift_env.reset(1)
    centre, R, half = _box(lift_env, "cube_main")
    body = lift_env.world.body_pos("cube_main")
    np.testing.assert_allclose(centre, body, atol=1e-6)  # the box geom sits at the body's origin
    f = lift_env.world.render("front")
    pointed = OraclePointer(["red cube"], n_points=8).point(f, "lift the red cube")
    pts = lift_points(f, pointed.points["red cube"])
    assert len(pts) == 8
    assert np.all(_surface_distance(pts, centre, R, half) < 0.003)
    # visible-surface points lie on the cube: within its half-diagonal of the body position, and the points on
    # the top face (the highest ones) are at the body's height plus half the cube
    assert np.all(np.linalg.norm(pts - body, axis=1) <= np.linalg.norm(half) + 0.005)
    top = pts[pts[:, 2] > body[2] + half[2] - 0.005]
    assert len(top) > 0
    np.testing.assert_allclose(top[:, 2], body[2] + half[2], atol=0.003)
    # the centre of the top-face points, lowered by half the cube, is within 1 cm of robosuite's cube position
    est = np.append(top[:, :2].mean(axis=0), top[:, 2].mean() - half[2])
    assert np.linalg.norm(est - body) < 0.01


def test_projection_matches_the_rendered_image(stack_env):
    """The cube centres project into their own masks (vertical flip and principal point right), and the depth
    under the projected top-face centre is the camera's distance to it."""
    stack_env.reset(2)
    for name, body in (("red cube", "cubeA_main"), ("green cube", "cubeB_main")):
        centre, R, half = _box(stack_env, body)
        top = centre + np.array([0.0, 0.0, half[2]])
        f = stack_env.world.render("front")
        uv, z = project(top[None], f.K, f.T_world_camera)
        u, v = np.rint(uv[0]).astype(int)
        assert f.mask(name)[v, u], f"{name}: projected top centre ({u}, {v}) is not on its mask"
        assert abs(f.depth[v, u] - z[0]) < 0.005


def test_frames_follow_hiwe_conventions(lift_env):
    lift_env.reset(0)
    w = lift_env.world
    f = w.render("front")
    K = f.K
    assert K[0, 2] == pytest.approx((256 - 1) / 2) and K[1, 2] == pytest.approx((256 - 1) / 2)
    T = f.T_world_camera
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    # background (no geom) is NaN, never 0; the table top is z = 0 in HiWE's frame
    assert np.isnan(f.depth[f.segmentation < 0]).all()
    assert np.all(np.isfinite(f.depth[f.segmentation >= 0]))
    vv, uu = np.nonzero(f.mask("table"))
    pts = deproject(np.stack([uu, vv], 1).astype(float), f.depth[vv, uu], K, T)
    assert np.median(np.abs(pts[:, 2])) < 0.002
    assert set(f.id_to_name.values()) >= {"table", "robot", "red cube"}
    # the robot's TCP is the pads' centre: between the fingertips, 3.6 mm short of robosuite's grip site
    site = w.data.site_xpos[w.tcp_site] - w.robot.origin_array
    approach = w.tcp_pose()[:3, 2]
    np.testing.assert_allclose(w.tcp_pose()[:3, 3], site - 0.0036 * approach, atol=1e-4)
