"""Sensor faults (hiwe.sim.sensors) on rendered frames, and the agent's frame check (hiwe.world.frames)."""

import dataclasses

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import CalibrationError, CameraLostError, ConfigError, InvalidDepthError, MalformedFrameError
from hiwe.geometry.rotations import rotation_angle
from hiwe.sim.sensors import EpisodeSensors, SensorConfig, apply_sensor_faults, depth_edges, sensor_rng
from hiwe.types import CameraFrame
from hiwe.world.frames import usable_frames


@pytest.fixture(scope="module")
def obs():
    env = TaskEnv("put_block")
    try:
        env.reset(0)
        yield env.world.observe(env.instruction)
    finally:
        env.close()


def _same_except_depth(a: CameraFrame, b: CameraFrame) -> None:
    for f in ("rgb", "K", "T_world_camera", "segmentation"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_faults_off_return_the_same_arrays(obs):
    out = apply_sensor_faults(obs, SensorConfig(), sensor_rng(0))
    assert out is obs
    assert not SensorConfig().active


def test_depth_noise_grows_with_the_square_of_distance_and_touches_nothing_else(obs):
    k = 0.01
    out = apply_sensor_faults(obs, SensorConfig(depth_noise_k=k), sensor_rng(0))
    z = np.concatenate([f.depth.ravel() for f in obs.cameras.values()])
    zn = np.concatenate([out.cameras[c].depth.ravel() for c in obs.cameras])
    valid = np.isfinite(z)
    np.testing.assert_array_equal(np.isfinite(zn), valid)  # NaN stays NaN, valid stays valid
    res = (zn - z)[valid].astype(np.float64)
    zs = z[valid].astype(np.float64)
    assert abs(np.std(res / (k * zs**2)) - 1.0) < 0.02  # sigma = k z^2 overall
    for lo, hi in ((0.3, 0.8), (0.8, 1.3), (1.3, 2.0)):  # and per distance band (std within 10 %)
        band = (zs >= lo) & (zs < hi)
        if band.sum() > 2000:
            assert np.std(res[band]) == pytest.approx(k * np.sqrt(np.mean(zs[band] ** 4)), rel=0.1)
    for c in obs.cameras:
        _same_except_depth(obs.cameras[c], out.cameras[c])
    assert not np.shares_memory(obs.cameras["front"].depth, out.cameras["front"].depth)


def _dropped(obs, out):
    return {c: np.isfinite(obs.cameras[c].depth) & ~np.isfinite(out.cameras[c].depth) for c in obs.cameras}


def test_edge_dropout_hits_edge_pixels_at_its_probability_and_no_others(obs):
    cfg = SensorConfig(edge_dropout=0.5, edge_threshold=0.02)
    out = apply_sensor_faults(obs, cfg, sensor_rng(1))
    drop = _dropped(obs, out)
    edges = {c: depth_edges(f.depth, 0.02) for c, f in obs.cameras.items()}
    n_edge = sum(int(e.sum()) for e in edges.values())
    assert n_edge > 1000
    frac = sum(int((drop[c] & edges[c]).sum()) for c in obs.cameras) / n_edge
    assert abs(frac - 0.5) < 0.05
    assert sum(int((drop[c] & ~edges[c]).sum()) for c in obs.cameras) == 0
    front = obs.cameras["front"].depth  # an edge pixel really is next to a jump of > 2 cm (or to no depth)
    v, u = np.argwhere(edges["front"] & np.isfinite(front))[0]
    nb = [front[v + dv, u + du] for dv, du in ((-1, 0), (1, 0), (0, -1), (0, 1))
          if 0 <= v + dv < front.shape[0] and 0 <= u + du < front.shape[1]]
    assert any(not np.isfinite(n) or abs(n - front[v, u]) > 0.02 for n in nb)


@pytest.mark.parametrize("kind", ["dark", "specular"])
def test_dark_and_specular_dropout_hit_their_pixels_at_their_probability(obs, kind):
    rgb = np.concatenate([f.rgb.reshape(-1, 3) for f in obs.cameras.values()]).astype(int)
    if kind == "dark":  # thresholds from the rendered images, so that enough pixels qualify
        thr = int(np.percentile(rgb.mean(axis=1), 20)) + 1
        cfg = SensorConfig(dark_dropout=0.3, dark_threshold=thr)
        masks = {c: f.rgb.astype(int).mean(axis=2) < thr for c, f in obs.cameras.items()}
    else:
        thr = int(np.percentile(rgb.min(axis=1), 90))
        cfg = SensorConfig(specular_dropout=0.3, specular_threshold=thr)
        masks = {c: np.all(f.rgb >= thr, axis=2) for c, f in obs.cameras.items()}
    out = apply_sensor_faults(obs, cfg, sensor_rng(2))
    drop = _dropped(obs, out)
    hit = {c: masks[c] & np.isfinite(obs.cameras[c].depth) for c in obs.cameras}
    n = sum(int(h.sum()) for h in hit.values())
    assert n > 2000
    assert abs(sum(int((drop[c] & hit[c]).sum()) for c in obs.cameras) / n - 0.3) < 0.03
    assert sum(int((drop[c] & ~masks[c]).sum()) for c in obs.cameras) == 0


def test_a_dropped_camera_is_gone_and_the_others_are_untouched(obs):
    out = apply_sensor_faults(obs, SensorConfig(drop_camera="wrist"), sensor_rng(0))
    assert set(out.cameras) == set(obs.cameras) - {"wrist"}
    for c in out.cameras:
        _same_except_depth(obs.cameras[c], out.cameras[c])
        np.testing.assert_array_equal(obs.cameras[c].depth, out.cameras[c].depth)


def test_extrinsic_error_is_the_requested_mm_and_degrees_fixed_per_camera_and_episode(obs):
    cfg = SensorConfig(extrinsic_mm=5.0, extrinsic_deg=2.0)
    sensors = EpisodeSensors(cfg, seed=3)
    first, second = sensors(obs), sensors(obs)
    for c, f in obs.cameras.items():
        T, Tr = f.T_world_camera, first.cameras[c].T_world_camera
        assert np.linalg.norm(Tr[:3, 3] - T[:3, 3]) == pytest.approx(0.005, abs=1e-9)
        assert np.rad2deg(rotation_angle(T[:3, :3], Tr[:3, :3])) == pytest.approx(2.0, abs=1e-6)
        np.testing.assert_array_equal(Tr, second.cameras[c].T_world_camera)  # the same error all episode
        np.testing.assert_array_equal(f.rgb, first.cameras[c].rgb)  # the image is the true one
        np.testing.assert_array_equal(f.depth, first.cameras[c].depth)
    shifts = [first.cameras[c].T_world_camera[:3, 3] - obs.cameras[c].T_world_camera[:3, 3] for c in obs.cameras]
    assert np.linalg.norm(shifts[0] - shifts[1]) > 1e-4  # each camera its own direction
    other = EpisodeSensors(cfg, seed=4)(obs)
    assert not np.allclose(other.cameras["front"].T_world_camera, first.cameras["front"].T_world_camera)


def test_the_same_seed_gives_the_same_faults(obs):
    cfg = SensorConfig(depth_noise_k=0.003, edge_dropout=0.4, extrinsic_mm=2.0, extrinsic_deg=1.0)
    a, b = EpisodeSensors(cfg, 7)(obs), EpisodeSensors(cfg, 7)(obs)
    c = EpisodeSensors(cfg, 8)(obs)
    for name in obs.cameras:
        np.testing.assert_array_equal(a.cameras[name].depth, b.cameras[name].depth)
        np.testing.assert_array_equal(a.cameras[name].T_world_camera, b.cameras[name].T_world_camera)
    assert not np.array_equal(a.cameras["front"].depth, c.cameras["front"].depth, equal_nan=True)
    # the sensor stream is not the episode's main stream
    assert sensor_rng(7).random() != np.random.default_rng(7).random()


@pytest.mark.parametrize(("field", "value"), [("edge_dropout", 1.5), ("dark_dropout", -0.1), ("depth_noise_k", -1.0),
                                              ("extrinsic_deg", float("nan")), ("dark_threshold", 300),
                                              ("edge_threshold", 0.0), ("drop_camera", "")])
def test_bad_options_name_their_flag(field, value):
    with pytest.raises(ConfigError, match=rf"--sensors\.{field}"):
        SensorConfig(**{field: value})


def test_unusable_frames_are_dropped_with_their_typed_reason(obs):
    front = obs.cameras["front"]
    bad = dict(obs.cameras)
    bad["front"] = dataclasses.replace(front, depth=np.full_like(front.depth, np.nan))
    T = front.T_world_camera.copy()
    T[0, 3] = np.inf
    bad["left_shoulder"] = dataclasses.replace(obs.cameras["left_shoulder"], T_world_camera=T)
    del bad["wrist"]
    kept, dropped = usable_frames(dataclasses.replace(obs, cameras=bad), expected=tuple(obs.cameras))
    assert set(kept.cameras) == {"right_shoulder"}
    assert isinstance(dropped["front"], InvalidDepthError)
    assert isinstance(dropped["left_shoulder"], CalibrationError)
    assert isinstance(dropped["wrist"], CameraLostError)
    same, none = usable_frames(obs, expected=tuple(obs.cameras))
    assert same is obs and none == {}
    with pytest.raises(CameraLostError, match="no usable camera"):
        usable_frames(dataclasses.replace(obs, cameras={"front": bad["front"]}))
    with pytest.raises(MalformedFrameError):
        dataclasses.replace(front, depth=front.depth.astype(np.float64))


def test_a_reobservation_draws_new_noise_but_keeps_the_calibration_error():
    from hiwe.world.config import WorldModelConfig
    from hiwe.world.stage import WorldStage

    env = TaskEnv("put_block")
    try:
        env.reset(0)
        stage = WorldStage(WorldModelConfig(), SensorConfig(depth_noise_k=0.003, extrinsic_mm=5.0))
        first, _ = stage.observe(env.world, "x", 0)
        again, _ = stage.observe(env.world, "x", 0, again=True)
        restart, _ = stage.observe(env.world, "x", 0)  # a new episode with the same seed: the same faults
        for name, f in first.cameras.items():
            assert not np.allclose(f.depth, again.cameras[name].depth, equal_nan=True)
            assert np.array_equal(f.T_world_camera, again.cameras[name].T_world_camera)
            assert np.array_equal(f.depth, restart.cameras[name].depth, equal_nan=True)
    finally:
        env.close()
