"""The table plane fitted to the robot-free fused cloud of rendered frames, and to synthetic clouds."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import ObservationError
from hiwe.world.plane import Plane, PlaneNotFoundError, fit_table_plane
from hiwe.world.self_filter import RobotSelfFilter, filter_cloud

OFFSET_TOL, ANGLE_TOL_DEG = 0.002, 0.5  # the numbers: within 2 mm and 0.5 degree of the true table top


def _angle_deg(n: np.ndarray, m: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(n @ m, -1.0, 1.0))))


@pytest.fixture(scope="module")
def clouds():
    """Robot-free fused clouds (self-filtered, no segmentation) of three tasks' first observations."""
    out = {}
    with RobotSelfFilter() as sf:
        for task, seed in [("pick_and_lift", 0), ("play_jenga", 3), ("take_umbrella", 5)]:
            env = TaskEnv(task)
            try:
                env.reset(seed)
                obs = env.world.observe(env.instruction)
            finally:
                env.close()
            out[task] = filter_cloud(obs.cameras, sf.masks(obs))
    return out


@pytest.mark.parametrize("task", ["pick_and_lift", "play_jenga", "take_umbrella"])
def test_fit_finds_the_table_top(clouds, task):
    """The simulator's table top is z = 0 (used here only as the truth to score against)."""
    plane = fit_table_plane(clouds[task].points, rng=np.random.default_rng(0))
    assert abs(plane.offset) < OFFSET_TOL
    assert _angle_deg(plane.normal, np.array([0.0, 0.0, 1.0])) < ANGLE_TOL_DEG
    assert plane.inlier_fraction > 0.5
    above = clouds[task].points[plane.height(clouds[task].points) > 0.01]
    assert len(above) > 100  # the task's objects stand on it


def test_fit_with_depth_noise_and_a_second_plane():
    """A tilted table with 1 mm noise, 30 % clutter and a smaller floor 0.75 m below: the table is found."""
    rng = np.random.default_rng(1)
    tilt = np.radians(5.0)
    n_true = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    xy = rng.uniform(-0.5, 0.5, (6000, 2))
    table = np.c_[xy, -(n_true[0] * xy[:, 0] + 0.1) / n_true[2]] + rng.normal(0, 0.001, (6000, 3))
    floor = np.c_[rng.uniform(-1, 1, (2000, 2)), np.full(2000, -0.85)]
    clutter = rng.uniform([-0.5, -0.5, -0.1], [0.5, 0.5, 0.4], (3000, 3))
    wall = np.c_[np.full(7000, 0.6), rng.uniform(-0.5, 0.5, (7000, 2))]  # a bigger vertical plane is not a table
    plane = fit_table_plane(np.vstack([table, floor, clutter, wall]), rng=np.random.default_rng(2))
    assert _angle_deg(plane.normal, n_true) < ANGLE_TOL_DEG
    assert abs(plane.offset - 0.1) < OFFSET_TOL  # n . x + 0.1 = 0
    assert plane.height(np.array([[0.0, 0.0, 0.3]]))[0] > 0.0  # the normal points up
    assert plane.inliers >= 5000


def test_fit_is_reproducible():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (3000, 2)), rng.normal(0.0, 0.002, 3000)]
    a = fit_table_plane(pts, rng=np.random.default_rng(7))
    b = fit_table_plane(pts, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a.normal, b.normal)
    assert a.offset == b.offset


@pytest.mark.parametrize("points", [
    np.zeros((0, 3)),
    np.full((500, 3), np.nan),
    np.c_[np.full(2000, 0.5), np.random.default_rng(0).uniform(-1, 1, (2000, 2))],  # a wall only
    np.random.default_rng(0).uniform(-1, 1, (2000, 3)),  # no plane at all
])
def test_no_plane_is_a_typed_error(points):
    with pytest.raises(PlaneNotFoundError) as err:
        fit_table_plane(points, rng=np.random.default_rng(0))
    assert isinstance(err.value, ObservationError)
    assert "table plane" in str(err.value)


def test_plane_validates_its_normal():
    with pytest.raises(ValueError):
        Plane(normal=np.array([0.0, 0.0, -1.0]), offset=0.0)
    with pytest.raises(ValueError):
        Plane(normal=np.array([0.0, 0.0, 2.0]), offset=0.0)
