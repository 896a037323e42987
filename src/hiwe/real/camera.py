"""Cameras of the real cell: an Intel RealSense over ``pyrealsense2``, and recorded frames played back.

Every camera yields the same typed :class:`~hiwe.types.CameraFrame` the simulator renders: RGB (H, W, 3) uint8,
depth (H, W) float32 metres along the camera's z axis (NaN where the sensor has none), the colour stream's OpenCV
intrinsics K (pixels) and the camera-to-world pose ``T_world_camera`` (from the cell's calibration; identity until
calibrated).

- :class:`RealSenseCamera`: colour and depth streams, depth aligned to colour (``rs.align``), the depth scale read
  from the device's depth sensor (``get_depth_scale``: 0.00025 m per unit on an L515, 0.001 on most D400s; never
  assumed), K from the colour stream's intrinsics. librealsense dropped the L515 after 2.54, so the ``real`` extra
  pins ``pyrealsense2==2.54.2.5684``, which needs Debian's ``libusb-1.0-0`` (``make install`` installs it).
- :class:`FrameRecorder` / :class:`ReplayCamera`: a directory of frames (``meta.json`` with the camera's name, K and
  pose, ``frames/000000.npz`` ... with ``rgb`` and ``depth``) written from any camera and played back in order.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import CameraLostError, MalformedFrameError, MissingDependencyError
from hiwe.types import CameraFrame

#: Format version of a recorded frame directory's meta.json.
RECORDING_VERSION = 1


def intrinsics_matrix(fx: float, fy: float, ppx: float, ppy: float) -> np.ndarray:
    """(3, 3) OpenCV intrinsics from focal lengths and principal point, pixels."""
    return np.array([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]])


class RealSenseCamera:
    """A RealSense camera (see the module docstring).

    Args:
        name: the frames' camera name.
        serial: the device's serial number (None: the first one found).
        width, height, fps: the streams' mode (both streams the same size; the depth is aligned to colour).
        T_world_camera: (4, 4) camera-to-world pose from calibration.
        timeout_ms: how long :meth:`read` waits for a frame pair.
        rs: the pyrealsense2 module (the tests pass a fake).
    """

    def __init__(self, name: str = "realsense", serial: str | None = None, width: int = 640, height: int = 480,
                 fps: int = 30, T_world_camera: np.ndarray | None = None, timeout_ms: int = 2000,
                 rs: Any = None) -> None:
        if rs is None:
            try:
                import pyrealsense2 as rs
            except ImportError as e:
                raise MissingDependencyError("the RealSense camera needs pyrealsense2 (pip install -e '.[real]', and "
                                             "Debian's libusb-1.0-0)") from e
        self.rs, self.name, self.serial = rs, name, serial
        self.size, self.fps, self.timeout_ms = (int(width), int(height)), int(fps), int(timeout_ms)
        self.T_world_camera = np.eye(4) if T_world_camera is None else np.asarray(T_world_camera, dtype=float)
        self.pipeline: Any = None
        self.depth_scale = float("nan")
        self.K = np.eye(3)

    def start(self) -> None:
        """Open the device and start both streams; read the depth scale and the colour intrinsics from it.

        Raises:
            CameraLostError: no device (or not the one asked for) could be started.
        """
        rs = self.rs
        pipeline, config = rs.pipeline(), rs.config()
        if self.serial:
            config.enable_device(self.serial)
        w, h = self.size
        config.enable_stream(rs.stream.depth, w, h, rs.format.z16, self.fps)
        config.enable_stream(rs.stream.color, w, h, rs.format.rgb8, self.fps)
        try:
            profile = pipeline.start(config)
        except RuntimeError as e:
            raise CameraLostError(f"RealSense {self.serial or '(any)'} could not be started: {e}") from None
        self.depth_scale = float(profile.get_device().first_depth_sensor().get_depth_scale())
        intr = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self.K = intrinsics_matrix(intr.fx, intr.fy, intr.ppx, intr.ppy)
        self.align = rs.align(rs.stream.color)
        self.pipeline = pipeline

    def read(self) -> CameraFrame:
        """The next aligned colour + depth pair as a CameraFrame (depth 0 = no measurement -> NaN).

        Raises:
            CameraLostError: not started, or no frame within ``timeout_ms``.
        """
        if self.pipeline is None:
            raise CameraLostError(f"camera {self.name}: call start() first")
        try:
            frames = self.align.process(self.pipeline.wait_for_frames(self.timeout_ms))
        except RuntimeError as e:
            raise CameraLostError(f"camera {self.name}: no frame within {self.timeout_ms} ms ({e})") from None
        raw = np.asanyarray(frames.get_depth_frame().get_data())
        rgb = np.ascontiguousarray(np.asanyarray(frames.get_color_frame().get_data()), dtype=np.uint8)
        depth = raw.astype(np.float32) * np.float32(self.depth_scale)
        depth[raw == 0] = np.nan
        return CameraFrame(name=self.name, rgb=rgb, depth=depth, K=self.K.copy(),
                           T_world_camera=self.T_world_camera.copy())

    def stop(self) -> None:
        """Stop the streams (idempotent)."""
        if self.pipeline is not None:
            self.pipeline.stop()
            self.pipeline = None


class FrameRecorder:
    """Writes frames of one camera to ``directory`` for :class:`ReplayCamera` (see the module docstring)."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        (self.dir / "frames").mkdir(parents=True, exist_ok=True)
        self.count = len(list((self.dir / "frames").glob("*.npz")))

    def write(self, frame: CameraFrame) -> Path:
        """Append ``frame``; the first one fixes the camera's name, K and pose in meta.json.

        Raises:
            MalformedFrameError: a frame from another camera (name, K or pose differ) than the first.
        """
        meta = self.dir / "meta.json"
        info = {"version": RECORDING_VERSION, "name": frame.name, "K": np.asarray(frame.K).tolist(),
                "T_world_camera": np.asarray(frame.T_world_camera).tolist(), "depth": "float32 metres, NaN = none"}
        if meta.exists():
            known = json.loads(meta.read_text())
            if known["name"] != frame.name or not np.allclose(known["K"], frame.K) or not np.allclose(
                    known["T_world_camera"], frame.T_world_camera):
                raise MalformedFrameError(f"{self.dir}: frame of camera {frame.name!r} does not match the recorded "
                                          f"camera {known['name']!r} (name, K or pose)")
        else:
            meta.write_text(json.dumps(info, indent=1))
        path = self.dir / "frames" / f"{self.count:06d}.npz"
        np.savez_compressed(path, rgb=frame.rgb, depth=frame.depth)
        self.count += 1
        return path


class ReplayCamera:
    """Plays back a :class:`FrameRecorder` directory in order (``--camera replay:DIR``).

    Args:
        directory: the recording.
        loop: start again after the last frame (else :meth:`read` raises CameraLostError there).

    Raises:
        CameraLostError: no recording there, or a format version this code does not know.
    """

    def __init__(self, directory: str | Path, loop: bool = False) -> None:
        self.dir = Path(directory)
        meta = self.dir / "meta.json"
        if not meta.exists():
            raise CameraLostError(f"no recorded frames at {self.dir} (meta.json missing)")
        info = json.loads(meta.read_text())
        if info.get("version") != RECORDING_VERSION:
            raise CameraLostError(f"{meta}: recording format version {info.get('version')!r} is not "
                                  f"{RECORDING_VERSION}, the one this hiwe reads")
        self.name, self.loop = info["name"], loop
        self.K, self.T_world_camera = np.array(info["K"], dtype=float), np.array(info["T_world_camera"], dtype=float)
        self.paths = sorted((self.dir / "frames").glob("*.npz"))
        if not self.paths:
            raise CameraLostError(f"{self.dir}: the recording holds no frames")
        self.index = 0

    def start(self) -> None:
        """Rewind to the first frame."""
        self.index = 0

    def read(self) -> CameraFrame:
        """The next recorded frame.

        Raises:
            CameraLostError: past the last frame (without ``loop``).
        """
        if self.index >= len(self.paths):
            if not self.loop:
                raise CameraLostError(f"{self.dir}: all {len(self.paths)} recorded frames were played")
            self.index = 0
        with np.load(self.paths[self.index]) as z:
            rgb, depth = z["rgb"], z["depth"]
        self.index += 1
        return CameraFrame(name=self.name, rgb=rgb, depth=depth, K=self.K.copy(),
                           T_world_camera=self.T_world_camera.copy())

    def stop(self) -> None:
        """Nothing to release."""
