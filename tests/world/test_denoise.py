"""Depth denoising of the sensor world: exact depth untouched, noisy depth detected from the frame itself and
filtered, missing depth kept missing; with noise, a sensor-world episode still succeeds."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.pipeline import AgentConfig, HiWEAgent
from hiwe.sim.sensors import EpisodeSensors, SensorConfig
from hiwe.world.denoise import denoise_frame, denoise_observation, depth_noise_k, median_depth

K_NOISE = 0.003  # 1/m: sigma = k z^2, about 5 mm at the front camera's 1.3 m


@pytest.fixture(scope="module")
def observations():
    env = TaskEnv("put_block")
    try:
        env.reset(0)
        clean = env.world.observe("slide the block to target")
    finally:
        env.close()
    return clean, EpisodeSensors(SensorConfig(depth_noise_k=K_NOISE), seed=0)(clean)


def test_exact_depth_is_passed_through_untouched(observations):
    clean, _ = observations
    out, noisy = denoise_observation(clean)
    assert not noisy
    for name, frame in clean.cameras.items():
        assert depth_noise_k(frame.depth) < 1e-4
        assert out.cameras[name] is frame


def test_noise_is_estimated_from_the_frame_and_filtered(observations):
    clean, noisy = observations
    out, was_noisy = denoise_observation(noisy)
    assert was_noisy
    for name, frame in noisy.cameras.items():
        k = depth_noise_k(frame.depth)
        assert 0.6 * K_NOISE < k < 1.2 * K_NOISE, (name, k)  # the 3 x 3 median's own noise biases it low
        true, before, after = clean.cameras[name].depth, frame.depth, out.cameras[name].depth
        both = np.isfinite(true) & np.isfinite(after)
        err_before = np.nanmedian(np.abs(before - true))
        err_after = np.median(np.abs(after[both] - true[both]))
        assert err_after < err_before / 2.5, (name, err_before, err_after)


def test_missing_depth_stays_missing_and_a_mostly_missing_window_becomes_missing():
    d = np.full((20, 20), 1.0, dtype=np.float32)
    d[5, 5] = np.nan
    d[10:, 10:] = np.nan  # a missing corner
    d[2, 15] = 1.5  # a lone outlier
    out = median_depth(d)
    assert np.isnan(out[5, 5]) and np.isnan(out[15, 15]) and out[2, 15] == pytest.approx(1.0)
    assert np.isnan(out[10, 10])  # 16 of its 25 window pixels are missing
    assert out.dtype == np.float32


def test_a_threshold_above_the_noise_leaves_the_frame_alone(observations):
    _, noisy = observations
    frame = noisy.cameras["wrist"]
    same, k = denoise_frame(frame, threshold=1.0)
    assert same is frame and k > 0


def test_a_sensor_world_episode_succeeds_under_depth_noise():
    env = TaskEnv("pick_and_lift")
    try:
        agent = HiWEAgent(AgentConfig(sensors=SensorConfig(depth_noise_k=K_NOISE)))
        results = [agent.run_episode(env, seed)[0] for seed in (0, 1)]
    finally:
        env.close()
    assert all(r.success for r in results), [(r.seed, r.failure_reason) for r in results]
