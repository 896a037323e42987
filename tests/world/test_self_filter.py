"""The robot self-filter against the renderer's segmentation (read here only, as ground truth to score against)."""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.geometry.cloud import fuse_frames
from hiwe.sim.cameras import CAMERA_NAMES
from hiwe.world.self_filter import RobotSelfFilter, filter_cloud

#: (task, seed) scenes scored; each is observed at the home pose and at two moved arm poses.
SCENES = [("pick_and_lift", 0), ("put_knife", 1), ("open_jar", 2)]
RECALL, FALSE_POSITIVE = 0.99, 0.01  # the numbers: >= 99 % of robot pixels, < 1 % of the others


@pytest.fixture(scope="module")
def self_filter():
    sf = RobotSelfFilter()
    yield sf
    sf.close()


@lru_cache(maxsize=4)
def _observations(task: str, seed: int):
    """The scene at home, then with the arm moved (joints offset, fingers half closed, then closed)."""
    env = TaskEnv(task)
    try:
        env.reset(seed)
        w = env.world
        rng = np.random.default_rng(seed)
        home = w.q
        out = [w.observe(env.instruction)]
        for width in (0.04, 0.0):
            w.data.qpos[w.arm_qpos] = home + rng.uniform(-0.35, 0.35, 7)
            w.data.qpos[w.finger_qpos] = [width / 2, -width / 2]
            mujoco.mj_forward(w.model, w.data)
            out.append(w.observe(env.instruction))
        return out
    finally:
        env.close()


@pytest.mark.parametrize(("task", "seed"), SCENES)
def test_masks_match_the_robots_pixels(self_filter, task, seed):
    scored = 0
    for obs in _observations(task, seed):
        masks = self_filter.masks(obs)
        assert set(masks) == set(CAMERA_NAMES)
        for name, frame in obs.cameras.items():
            valid = np.isfinite(frame.depth)
            robot = frame.mask("robot") & valid
            other = ~frame.mask("robot") & valid
            mask = masks[name]
            assert mask.shape == frame.depth.shape and mask.dtype == bool
            assert not (mask & ~valid).any()  # no depth, no robot point
            if robot.sum() >= 100:
                scored += 1
                recall = (mask & robot).sum() / robot.sum()
                assert recall >= RECALL, f"{task}/{seed} {name}: {recall:.4f} of the robot's pixels found"
            if other.any():
                fp = (mask & other).sum() / other.sum()
                assert fp < FALSE_POSITIVE, f"{task}/{seed} {name}: {fp:.4f} of the other pixels marked"
    assert scored >= 6  # the robot is in view of several cameras in every scene


def test_robot_depth_is_the_rendered_robot_surface(self_filter):
    """The virtual camera reproduces the simulator's camera: depth within 1 mm on the robot's pixels; a principal
    point moved by 10 px moves the image by 10 px."""
    obs = _observations("pick_and_lift", 0)[1]
    self_filter.robot_model.set_state(obs.joint_positions, obs.finger_width)
    f = obs.cameras["left_shoulder"]
    d = self_filter.robot_depth(f.K, f.T_world_camera, f.size)
    robot = f.mask("robot") & np.isfinite(f.depth)
    assert robot.sum() > 1000
    assert np.abs(d[robot] - f.depth[robot]).max() < 1e-3
    assert np.isinf(d[~f.mask("robot")]).mean() > 0.999
    K = f.K.copy()
    K[0, 2] += 10.0
    shifted = self_filter.robot_depth(K, f.T_world_camera, f.size)
    a, b = np.isfinite(shifted[:, 10:]), np.isfinite(d[:, :-10])
    assert (a == b).mean() > 0.999


def test_out_of_view_frame_is_all_false(self_filter):
    obs = _observations("pick_and_lift", 0)[0]
    f = obs.cameras["front"]
    T = f.T_world_camera.copy()
    T[:3, :3] = T[:3, :3] @ np.diag([-1.0, 1.0, -1.0])  # turned round: looking away from the robot
    self_filter.robot_model.set_state(obs.joint_positions, obs.finger_width)
    assert np.isinf(self_filter.robot_depth(f.K, T, f.size)).all()


def test_filter_cloud_drops_the_masked_pixels():
    obs = _observations("pick_and_lift", 0)[0]
    truth = {n: f.mask("robot") for n, f in obs.cameras.items()}
    ours = filter_cloud(obs.cameras, truth, voxel=0.0)
    reference = fuse_frames(obs.cameras.values(), voxel=0.0)  # segmentation-based robot removal
    np.testing.assert_array_equal(ours.points, reference.points)
    unfiltered = fuse_frames(obs.cameras.values(), voxel=0.0, exclude_robot=False)
    assert len(unfiltered) - len(ours) == sum(int((m & np.isfinite(obs.cameras[n].depth)).sum())
                                              for n, m in truth.items())


@pytest.mark.parametrize("kwargs", [{"depth_tol": 0.0}, {"dilate_px": -1}, {"dilate_px": 1.5}])
def test_bad_options_are_refused(kwargs):
    with pytest.raises(ValueError):
        RobotSelfFilter(**kwargs)
