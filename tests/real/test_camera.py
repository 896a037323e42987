"""The real cell's cameras: a RealSense through a fake pyrealsense2 module, recorded frames played back, and the
real pyrealsense2 with no device attached (a typed error; nothing is opened)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from hiwe.errors import CameraLostError, MalformedFrameError
from hiwe.real.camera import FrameRecorder, RealSenseCamera, ReplayCamera
from hiwe.types import CameraFrame


class FakeRS:
    """The parts of pyrealsense2 the camera calls, recording what was asked."""

    stream = SimpleNamespace(depth="depth", color="color")
    format = SimpleNamespace(z16="z16", rgb8="rgb8")

    def __init__(self, depth_scale: float, raw: np.ndarray, rgb: np.ndarray, fail_start: bool = False) -> None:
        self.enabled: list[tuple] = []
        self.aligned_to = None
        self.stopped = False
        rs = self
        intr = SimpleNamespace(fx=600.0, fy=601.0, ppx=319.5, ppy=239.0)
        frames = SimpleNamespace(get_depth_frame=lambda: SimpleNamespace(get_data=lambda: raw),
                                 get_color_frame=lambda: SimpleNamespace(get_data=lambda: rgb))

        class Config:
            def enable_stream(self, *args):
                rs.enabled.append(args)

            def enable_device(self, serial):
                rs.enabled.append(("device", serial))

        class Pipeline:
            def start(self, config):
                if fail_start:
                    raise RuntimeError("No device connected")
                sensor = SimpleNamespace(get_depth_scale=lambda: depth_scale)
                stream = SimpleNamespace(as_video_stream_profile=lambda: SimpleNamespace(get_intrinsics=lambda: intr))
                return SimpleNamespace(get_device=lambda: SimpleNamespace(first_depth_sensor=lambda: sensor),
                                       get_stream=lambda s: stream)

            def wait_for_frames(self, timeout_ms):
                return frames

            def stop(self):
                rs.stopped = True

        class Align:
            def __init__(self, to):
                rs.aligned_to = to

            def process(self, f):
                return f

        self.pipeline, self.config, self.align = Pipeline, Config, Align


def _raw() -> tuple[np.ndarray, np.ndarray]:
    raw = np.full((480, 640), 2000, dtype=np.uint16)
    raw[0, :10] = 0  # no measurement
    rgb = np.zeros((480, 640, 3), dtype=np.uint8)
    rgb[..., 1] = 200
    return raw, rgb


@pytest.mark.parametrize("scale", [0.00025, 0.001])  # an L515's and a D435's depth units
def test_realsense_frames_use_the_devices_depth_scale_and_intrinsics(scale):
    raw, rgb = _raw()
    rs = FakeRS(scale, raw, rgb)
    T = np.eye(4)
    T[:3, 3] = [0.5, 0.0, 0.8]
    cam = RealSenseCamera(serial="f1230123", T_world_camera=T, rs=rs)
    cam.start()
    frame = cam.read()
    assert isinstance(frame, CameraFrame) and frame.depth.dtype == np.float32
    assert frame.depth[100, 100] == pytest.approx(2000 * scale) and np.isnan(frame.depth[0, :10]).all()
    np.testing.assert_allclose(frame.K, [[600.0, 0, 319.5], [0, 601.0, 239.0], [0, 0, 1]])
    np.testing.assert_allclose(frame.T_world_camera, T)
    assert rs.aligned_to == "color" and ("device", "f1230123") in rs.enabled
    assert ("depth", 640, 480, "z16", 30) in rs.enabled and ("color", 640, 480, "rgb8", 30) in rs.enabled
    cam.stop()
    assert rs.stopped


def test_a_camera_that_does_not_start_is_a_typed_error():
    raw, rgb = _raw()
    cam = RealSenseCamera(rs=FakeRS(0.001, raw, rgb, fail_start=True))
    with pytest.raises(CameraLostError, match="No device connected"):
        cam.start()
    with pytest.raises(CameraLostError, match="start"):
        cam.read()


def test_the_real_pyrealsense2_without_a_device_says_so():
    pytest.importorskip("pyrealsense2")
    with pytest.raises(CameraLostError, match="could not be started"):
        RealSenseCamera().start()


def test_recorded_frames_play_back_equal(tmp_path):
    raw, rgb = _raw()
    cam = RealSenseCamera(rs=FakeRS(0.00025, raw, rgb))
    cam.start()
    rec = FrameRecorder(tmp_path / "rec")
    frames = [cam.read() for _ in range(3)]
    for f in frames:
        rec.write(f)
    replay = ReplayCamera(tmp_path / "rec")
    for f in frames:
        g = replay.read()
        assert g.name == f.name and np.array_equal(g.rgb, f.rgb)
        np.testing.assert_array_equal(g.depth, f.depth)  # NaNs where the sensor had none
        np.testing.assert_allclose(g.K, f.K)
    with pytest.raises(CameraLostError, match="all 3 recorded frames"):
        replay.read()
    assert ReplayCamera(tmp_path / "rec", loop=True).read().name == "realsense"
    other = CameraFrame(name="front", rgb=rgb, depth=frames[0].depth, K=np.eye(3), T_world_camera=np.eye(4))
    with pytest.raises(MalformedFrameError, match="does not match"):
        rec.write(other)


def test_a_missing_or_unknown_recording_is_refused(tmp_path):
    with pytest.raises(CameraLostError, match="meta.json missing"):
        ReplayCamera(tmp_path)
    (tmp_path / "meta.json").write_text('{"version": 99, "name": "x", "K": [], "T_world_camera": []}')
    with pytest.raises(CameraLostError, match="version 99"):
        ReplayCamera(tmp_path)
