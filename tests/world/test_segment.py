"""Objects and obstacles segmented from the fused cloud (hiwe.world.segment), on synthetic clouds and rendered tasks.

In the rendered tests the renderer's segmentation is used only as ground truth to score against (and, as the
slice allows, to drop the robot's pixels when fusing); seeds are the oracle pointer's pixels lifted with depth.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.geometry.camera import deproject
from hiwe.geometry.cloud import PointCloud, fuse_frames
from hiwe.geometry.lifting import lift_points
from hiwe.perception.oracle import OraclePointer
from hiwe.world.segment import SegmentedScene, SegmentParams, segment_scene

TABLE_RGB, RED, BLUE, GREY, GREEN = (237, 194, 149), (210, 20, 20), (40, 70, 200), (120, 120, 120), (25, 200, 25)
STEP = 0.004  # synthetic point spacing, as the fused cloud's voxel


class _TableTop:
    """The horizontal plane z = 0 (the simulator's table top; the fitted plane of hiwe.world.plane has the same
    ``height``)."""

    def height(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=float).reshape(-1, 3)[:, 2]


def _grid(lo, hi, step=STEP) -> np.ndarray:
    axes = [np.arange(a, b + 1e-9, step) for a, b in zip(lo, hi)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def _box(lo, hi) -> np.ndarray:
    """Points on the surface of the axis-aligned box [lo, hi] (bottom face left out, it stands on the table)."""
    g = _grid(lo, hi)
    lo, hi = np.asarray(lo), np.asarray(hi)
    on = np.isclose(g, lo, atol=STEP / 2) | np.isclose(g, hi, atol=STEP / 2)
    on[:, 2] &= ~np.isclose(g[:, 2], lo[2], atol=STEP / 2)
    return g[on.any(axis=1)]


def _scene(parts: list[tuple[np.ndarray, tuple[int, int, int]]]) -> tuple[PointCloud, np.ndarray]:
    """A cloud of a 0.6 m table top plus ``parts`` (points, colour); returns (cloud, (N,) part index, -1 = table)."""
    table = _grid((0.0, -0.3, 0.0), (0.6, 0.3, 0.0))
    pts, cols, lab = [table], [np.tile(TABLE_RGB, (len(table), 1))], [np.full(len(table), -1)]
    for i, (p, rgb) in enumerate(parts):
        pts.append(p)
        cols.append(np.tile(rgb, (len(p), 1)))
        lab.append(np.full(len(p), i))
    return PointCloud(np.concatenate(pts), np.concatenate(cols).astype(np.uint8)), np.concatenate(lab)


def _members(scene: SegmentedScene, name: str, cloud: PointCloud) -> np.ndarray:
    """(N,) bool: which points of ``cloud`` the object ``name`` took (object clouds are subsets of the input)."""
    own = {tuple(p) for p in np.round(scene.objects[name].points, 6)}
    return np.array([tuple(p) in own for p in np.round(cloud.points, 6)])


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _top_seeds(lo, hi, n=5) -> np.ndarray:
    """``n`` seeds spread over the top face of the box [lo, hi], as a pointer's lifted points would be."""
    rng = np.random.default_rng(0)
    xy = rng.uniform(np.add(lo[:2], 0.005), np.subtract(hi[:2], 0.005), (n, 2))
    return np.c_[xy, np.full(n, hi[2])]


def test_touching_objects_of_different_colours_separate_and_the_rest_is_labelled_obstacles():
    red = ((0.30, -0.06, 0.0), (0.36, 0.0, 0.06))  # red and blue cubes touching face to face
    blue = ((0.30, 0.002, 0.0), (0.36, 0.062, 0.06))
    big, small = ((0.10, 0.15, 0.0), (0.20, 0.25, 0.10)), ((0.50, -0.25, 0.0), (0.53, -0.22, 0.03))
    cloud, lab = _scene([(_box(*red), RED), (_box(*blue), BLUE), (_box(*big), GREY), (_box(*small), GREY)])
    scene = segment_scene(cloud, _TableTop(), {"red": _top_seeds(*red), "blue": _top_seeds(*blue)})
    above = cloud.points[:, 2] > SegmentParams().min_height  # objects are segmented above the table
    assert _iou(_members(scene, "red", cloud), above & (lab == 0)) >= 0.95
    assert _iou(_members(scene, "blue", cloud), above & (lab == 1)) >= 0.95
    # obstacles: two clusters, the larger first, downsampled to the obstacle voxel, nothing of the table
    assert set(scene.obstacle_clusters) == {"obstacle_0", "obstacle_1"}
    big_pts, small_pts = scene.obstacle_clusters["obstacle_0"].points, scene.obstacle_clusters["obstacle_1"].points
    assert np.all(big_pts[:, 0] < 0.25) and np.all(small_pts[:, 0] > 0.45)
    assert len(scene.obstacles) < (lab >= 2).sum() / 3
    assert scene.obstacles.points[:, 2].min() > SegmentParams().min_height


def test_growth_is_bounded_so_a_block_does_not_swallow_the_same_coloured_tower_it_rests_on():
    tower = ((0.10, -0.20, 0.0), (0.50, 0.20, 0.20))
    block = ((0.28, -0.02, 0.20), (0.32, 0.02, 0.24))
    cloud, lab = _scene([(_box(*tower), RED), (_box(*block), RED)])
    scene = segment_scene(cloud, _TableTop(), {"block": _top_seeds(*block)})
    took = _members(scene, "block", cloud)
    assert took[lab == 1].mean() > 0.95  # all of the block
    assert took[lab == 0].sum() < 0.1 * (lab == 0).sum()  # at most a rim of the tower
    assert len(scene.obstacles) > 0 and scene.obstacles.points[:, 2].max() > 0.15  # the tower stays an obstacle


def test_a_point_claimed_by_two_same_coloured_objects_goes_to_the_nearer_seed():
    a, b = ((0.30, -0.05, 0.0), (0.35, 0.0, 0.05)), ((0.30, 0.002, 0.0), (0.35, 0.052, 0.05))
    cloud, _ = _scene([(_box(*a), RED), (_box(*b), RED)])
    seeds = {"a": _top_seeds(*a), "b": _top_seeds(*b)}
    scene = segment_scene(cloud, _TableTop(), seeds)
    for own, other in (("a", "b"), ("b", "a")):
        pts = scene.objects[own].points
        d_own = np.linalg.norm(pts[:, None] - seeds[own][None], axis=2).min(axis=1)
        d_other = np.linalg.norm(pts[:, None] - seeds[other][None], axis=2).min(axis=1)
        assert len(pts) > 100 and np.all(d_own <= d_other + 1e-9)
    assert not (_members(scene, "a", cloud) & _members(scene, "b", cloud)).any()


def test_a_flat_patch_on_the_table_is_segmented_by_colour_without_the_table():
    patch = _grid((0.25, -0.08, 0.001), (0.40, 0.08, 0.001))
    cloud, lab = _scene([(patch, GREEN)])
    hidden = (lab == -1) & (np.abs(cloud.points[:, 0] - 0.325) < 0.076) & (np.abs(cloud.points[:, 1]) < 0.081)
    cloud, lab = cloud.select(~hidden), lab[~hidden]  # the cameras see the patch, not the table under it
    seeds = _top_seeds((0.25, -0.08, 0.0), (0.40, 0.08, 0.001))
    scene = segment_scene(cloud, _TableTop(), {"target": seeds})
    assert _iou(_members(scene, "target", cloud), lab == 0) >= 0.95
    assert len(scene.obstacles) == 0


def test_an_object_whose_seeds_touch_nothing_keeps_its_seed_points():
    cloud, _ = _scene([])
    floating = np.array([[0.3, 0.0, 0.5], [0.31, 0.0, 0.5], [0.3, 0.01, 0.5]])
    scene = segment_scene(cloud, _TableTop(), {"ghost": floating, "none": np.zeros((0, 3))})
    np.testing.assert_array_equal(scene.objects["ghost"].points, floating)
    assert len(scene.objects["none"]) == 0
    empty = segment_scene(PointCloud.empty(), _TableTop(), {"ghost": floating})
    assert len(empty.objects["ghost"]) == 3 and len(empty.obstacles) == 0 and empty.obstacle_labels.shape == (0,)


# --- rendered tasks ----------------------------------------------------------------------------------------------
#: tasks whose objects touch (block on its target, brick in a tower, bottle by a container, knife in a block,
#: umbrella in a stand)
TOUCHING = ("put_block", "play_jenga", "sort_mustard", "put_knife", "take_umbrella")
ALL_TASKS = TOUCHING + ("close_box", "open_box", "open_jar", "open_wine", "pick_and_lift", "pickup_cup", "lamp_on",
                        "push_block", "insert_block")


def _score(task: str, seed: int) -> tuple[dict[str, float], int, float, PointCloud]:
    """Segment one observation of ``task``: (object -> IoU, obstacle points that are table, seconds, cloud)."""
    env = TaskEnv(task)
    try:
        env.reset(seed)
        obs = env.world.observe(env.instruction)
        pointed = OraclePointer(env.task.relevant_objects).point(obs.cameras["front"], env.instruction)
    finally:
        env.close()
    frames = list(obs.cameras.values())
    cloud = fuse_frames(frames)  # robot pixels dropped by segmentation: allowed in tests (another slice's filter)
    truth = np.array([frames[c].segmentation[v, u] for c, (u, v) in zip(cloud.camera_index, cloud.pixel)])
    names = frames[0].id_to_name
    seeds = {n: lift_points(obs.cameras["front"], uv) for n, uv in pointed.points.items()}
    t0 = time.perf_counter()
    scene = segment_scene(cloud, _TableTop(), seeds)
    seconds = time.perf_counter() - t0

    def key(c: PointCloud) -> np.ndarray:
        return (c.camera_index.astype(np.int64) * 4096 + c.pixel[:, 1]) * 4096 + c.pixel[:, 0]

    ious = {}
    for name, obj in scene.objects.items():
        gt = np.isin(truth, [i for i, n in names.items() if n == name])
        pred = np.isin(key(cloud), key(obj)) if obj.pixel is not None else np.zeros(len(cloud), dtype=bool)
        ious[name] = _iou(pred, gt)
    table_ids = [i for i, n in names.items() if n == "table"]
    in_obstacles = np.isin(key(cloud), key(scene.obstacles)) & np.isin(truth, table_ids)
    return ious, int(in_obstacles.sum()), seconds, cloud


def _check(cases: list[tuple[str, int]]) -> None:
    scores = []
    for task, seed in cases:
        ious, table_in_obstacles, seconds, _ = _score(task, seed)
        assert table_in_obstacles == 0, (task, seed)
        assert seconds < 1.0, (task, seed, seconds)  # one observation, 4 x 256^2 frames (measured ~0.02-0.07 s)
        for name, iou in ious.items():
            assert iou >= 0.5, (task, seed, name, iou)
            scores.append(iou)
    assert np.mean(scores) >= 0.8, np.mean(scores)


def test_touching_objects_of_rendered_tasks_reach_the_issue_iou():
    """IoU against the renderer's masks >= 0.5 for each object, >= 0.8 on average; no table in the obstacles."""
    _check([(t, 0) for t in TOUCHING])


@pytest.mark.slow
def test_all_tasks_two_seeds_reach_the_issue_iou():
    _check([(t, s) for t in ALL_TASKS for s in (0, 1)])


def test_fused_points_remember_their_pixel():
    """PointCloud.pixel: a fused (voxel-averaged) point lies within a voxel of its pixel's deprojection."""
    env = TaskEnv("pick_and_lift")
    try:
        env.reset(0)
        obs = env.world.observe(env.instruction)
    finally:
        env.close()
    frames = list(obs.cameras.values())
    cloud = fuse_frames(frames, voxel=0.004)
    for c, frame in enumerate(frames):
        sel = cloud.camera_index == c
        uv = cloud.pixel[sel]
        back = deproject(uv, frame.depth[uv[:, 1], uv[:, 0]], frame.K, frame.T_world_camera)
        assert np.max(np.linalg.norm(back - cloud.points[sel], axis=1)) < 0.004 * np.sqrt(3) + 1e-6


def test_seed_spread_is_exact_without_a_k_by_k_matrix():
    from hiwe.world.segment import _diameter

    g = np.random.default_rng(0)
    for pts in (g.normal(size=(7, 3)), g.normal(size=(2000, 3)), np.c_[g.normal(size=(300, 2)), np.zeros(300)]):
        brute = np.max(np.linalg.norm(pts[:, None] - pts[None], axis=2))
        assert _diameter(pts) == pytest.approx(brute, rel=1e-12)
