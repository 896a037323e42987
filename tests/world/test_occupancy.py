"""OccupancyGrid: voxels of a cloud, columns filled down to the plane, labelled objects, the distance field."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.world.occupancy import OccupancyGrid, plane_coefficients
from hiwe.world.plane import Plane

VOXEL = 0.01


def _top(centre, half, z, n=3000, seed=0):
    """Points on the top face (z) of a box centred at ``centre`` (x, y) with half sizes ``half`` (x, y)."""
    g = np.random.default_rng(seed)
    xy = g.uniform(-1, 1, (n, 2)) * half + centre
    return np.c_[xy, np.full(n, z)]


@pytest.fixture(scope="module")
def grid():
    cube = _top([0.5, 0.0], [0.05, 0.05], 0.10)
    slab = _top([0.3, 0.2], [0.04, 0.04], 0.04, seed=1)
    table = np.c_[np.random.default_rng(2).uniform(0, 0.8, (4000, 2)) - [0, 0.4], np.zeros(4000)]
    return OccupancyGrid(np.vstack([cube, slab, table]), objects={"cube": cube, "slab": slab}, voxel=VOXEL)


def test_columns_are_filled_down_to_the_plane_and_table_points_are_not_voxels(grid):
    below_top = np.array([[0.5, 0.0, z] for z in np.arange(0.0, 0.101, VOXEL)])
    assert grid.is_occupied(below_top).all()  # the unseen inside of the cube, down to the table
    assert not grid.is_occupied([[0.5, 0.0, -0.02], [0.7, -0.3, 0.0], [0.5, 0.0, 0.12]]).any()
    # 11 x 11 columns of 11 voxels (cube) + 9 x 9 columns of 5 voxels (slab): nothing from the table points
    assert grid.n_occupied == pytest.approx(11 * 11 * 11 + 9 * 9 * 5, rel=0.05)


def test_distance_field_matches_brute_force(grid):
    occ = grid.occupied_centres()
    q = np.random.default_rng(3).uniform([0.0, -0.5, -0.1], [1.2, 0.6, 0.6], (400, 3))  # inside and outside
    brute = np.min(np.linalg.norm(q[:, None] - occ[None], axis=2), axis=1)
    d = grid.distance(q)
    inside = np.all((q >= grid.origin) & (q <= grid.origin + VOXEL * (np.array(grid.shape) - 1)), axis=1)
    assert 50 < inside.sum() < 350
    err = d[inside] - brute[inside]
    assert np.max(np.abs(err)) < VOXEL * np.sqrt(3) / 2  # trilinear in the field: within a half diagonal
    assert np.mean(np.abs(err)) < 0.002
    # Outside the grid: a lower bound (never claims more clearance than there is), at least the grid's pad.
    assert np.all(d[~inside] <= brute[~inside] + 1e-9) and np.all(d[~inside] >= 0.2 - VOXEL)
    assert grid.distance([[0.5, 0.0, 0.15]])[0] == pytest.approx(0.05, abs=1e-6)  # 5 cm above the cube's top


def test_objects_can_be_left_out(grid):
    inside_cube, inside_slab = [0.5, 0.0, 0.02], [0.3, 0.2, 0.02]
    assert grid.is_occupied([inside_cube, inside_slab]).all()
    assert grid.is_occupied([inside_cube, inside_slab], ignore={"cube"}).tolist() == [False, True]
    assert grid.distance([inside_cube], ignore={"cube"})[0] > 0.1  # the slab is 0.2 m away
    assert grid.distance([inside_cube])[0] == 0.0
    assert len(grid.occupied_centres(ignore={"cube", "slab"})) == 0
    assert grid.field({"cube"}) is grid.field({"cube"})  # computed once
    assert grid.object_points("cube").shape == (3000, 3)
    with pytest.raises(KeyError):
        grid.distance([inside_cube], ignore={"no such object"})


def test_tilted_plane_bounds_the_fill_and_coefficients_are_exact():
    n = np.array([0.0, np.sin(np.radians(5)), np.cos(np.radians(5))])
    plane = Plane(normal=n, offset=-0.01)
    a, b = plane_coefficients(plane)
    p = np.random.default_rng(4).normal(size=(10, 3))
    np.testing.assert_allclose(p @ a + b, plane.height(p), atol=1e-12)
    g = OccupancyGrid(_top([0.5, 0.0], [0.03, 0.03], 0.08), plane, voxel=VOXEL)
    heights = plane.height(g.occupied_centres())
    assert heights.min() >= -VOXEL / 2 and heights.min() < VOXEL  # filled down to the plane, not beyond


def test_a_stray_far_point_is_refused():
    with pytest.raises(ValueError, match="exceeds"):
        OccupancyGrid(np.array([[0.5, 0.0, 0.1], [40.0, 30.0, 20.0]]), voxel=VOXEL)


def test_min_points_leaves_isolated_noise_free_but_never_an_objects_voxel():
    lone = np.array([[0.2, 0.2, 0.05]])  # one stray point 5 cm up
    dense = np.full((5, 3), [0.4, 0.0, 0.05]) + np.random.default_rng(4).uniform(-0.003, 0.003, (5, 3))
    obj = np.array([[0.6, 0.0, 0.05]])  # a single point of a labelled object
    pts = np.vstack([lone, dense, obj])
    strict = OccupancyGrid(pts, objects={"thing": obj}, voxel=VOXEL, min_points=3)
    assert not strict.is_occupied(lone).any()
    assert strict.is_occupied(dense[:1]).all() and strict.is_occupied(obj).all()
    assert OccupancyGrid(pts, voxel=VOXEL).is_occupied(lone).all()  # every point counts by default
