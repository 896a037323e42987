"""Extrinsic refinement against the robot's own body: calibrated cameras are left alone, miscalibrated ones are
corrected from the robot they see (scored against the true poses, used here only as ground truth)."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.geometry.camera import deproject
from hiwe.pipeline import AgentConfig, HiWEAgent
from hiwe.sim.sensors import EpisodeSensors, SensorConfig
from hiwe.world.extrinsics import refine_extrinsics, trimmed_icp
from hiwe.world.self_filter import RobotSelfFilter

MISCALIBRATED = SensorConfig(extrinsic_mm=5.0, extrinsic_deg=0.5)


@pytest.fixture(scope="module")
def scenes():
    env, filt = TaskEnv("put_block"), RobotSelfFilter()
    out = []
    try:
        for seed in (0, 1, 2):
            env.reset(seed)
            clean = env.world.observe("slide the block to target")
            out.append((clean, EpisodeSensors(MISCALIBRATED, seed=seed)(clean)))
        yield out, filt
    finally:
        filt.close()
        env.close()


def _point_error_mm(frame, T: np.ndarray) -> float:
    """Mean distance (mm) between the frame's pixels lifted with pose T and with its true pose."""
    v, u = np.nonzero(np.isfinite(frame.depth))
    z = frame.depth[v, u]
    return 1000 * float(np.linalg.norm(deproject(np.c_[u, v], z, frame.K, T)
                                       - deproject(np.c_[u, v], z, frame.K, frame.T_world_camera), axis=1).mean())


def test_calibrated_cameras_are_left_alone(scenes):
    cases, filt = scenes
    for clean, _ in cases:
        out, report = refine_extrinsics(clean, filt)
        assert all(not r.applied and r.reason == "already agrees" for r in report.values()), report
        assert all(out.cameras[n] is f for n, f in clean.cameras.items())


def test_cameras_that_see_the_robot_are_corrected_from_it(scenes):
    cases, filt = scenes
    for clean, bad in cases:
        out, report = refine_extrinsics(bad, filt)
        for name in ("front", "left_shoulder", "right_shoulder"):
            truth = clean.cameras[name]
            before = _point_error_mm(truth, bad.cameras[name].T_world_camera)
            after = _point_error_mm(truth, out.cameras[name].T_world_camera)
            assert report[name].applied and before > 5.0 and after < 1.5, (name, before, after)
            assert report[name].residual_after_m < report[name].residual_before_m
        # the wrist camera sees little of the robot: it is matched to the others' surfaces, never made worse
        wrist = clean.cameras["wrist"]
        assert _point_error_mm(wrist, out.cameras["wrist"].T_world_camera) <= \
            _point_error_mm(wrist, bad.cameras["wrist"].T_world_camera) + 0.1


def test_a_plane_alone_fixes_height_and_tilt_but_not_sliding():
    g = np.random.default_rng(0)
    plane = np.c_[g.uniform(-0.2, 0.2, (3000, 2)), np.zeros(3000)]
    normals = np.tile([0.0, 0.0, 1.0], (3000, 1))
    tilt = np.deg2rad(0.5)
    R = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    src = plane[:1500] @ R.T + [0.006, -0.004, 0.005]  # slid, lifted and tilted
    T = trimmed_icp(src, plane, normals)
    fixed = src @ T[:3, :3].T + T[:3, 3]
    assert np.abs(fixed[:, 2]).max() < 2e-4  # back on the plane
    slide = fixed.mean(axis=0)[:2] - plane[:1500].mean(axis=0)[:2]
    assert np.linalg.norm(slide - [0.006, -0.004]) < 1e-3  # the unconstrained slide is not invented away


def test_a_sensor_world_episode_succeeds_with_miscalibrated_cameras():
    env = TaskEnv("pick_and_lift")
    try:
        agent = HiWEAgent(AgentConfig(sensors=MISCALIBRATED))
        results = [agent.run_episode(env, seed)[0] for seed in (0, 1)]
    finally:
        env.close()
    assert all(r.success for r in results), [(r.seed, r.failure_reason) for r in results]
