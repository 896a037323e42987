"""The agent's check of its camera frames: which it can use, which it must drop, and why.

A real camera delivers broken frames (no depth at all, a lost calibration, a cable pulled); the agent keeps the
views it can use and goes on with those (:func:`usable_frames`), and stops with a typed
:class:`~hiwe.errors.ObservationError` only when none is left. It reads the frames alone (rgb, depth, K,
T_world_camera), never the simulator. Frames and units as in :mod:`hiwe.types`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable

import numpy as np

from hiwe.errors import CalibrationError, CameraLostError, InvalidDepthError, MalformedFrameError, ObservationError
from hiwe.types import CameraFrame, Observation

#: |R^T R - I| and |det R - 1| above this make T_world_camera not a rigid transform.
RIGID_TOL = 1e-3


def validate_frame(frame: CameraFrame) -> None:
    """Raise the typed error that makes ``frame`` unusable, or return None.

    Raises:
        MalformedFrameError: rgb not (H, W, 3) uint8, depth not (H, W) float32, K not 3x3 or T not 4x4.
        CalibrationError: non-finite K or T, a focal length <= 0, T's rotation not orthonormal or its last row not
            (0, 0, 0, 1).
        InvalidDepthError: no pixel has a finite depth > 0.
    """
    rgb, depth = np.asarray(frame.rgb), np.asarray(frame.depth)
    K, T = np.asarray(frame.K), np.asarray(frame.T_world_camera)
    name = frame.name
    if depth.ndim != 2 or depth.dtype != np.float32:
        raise MalformedFrameError(f"camera {name}: depth must be (H, W) float32, got {depth.shape} {depth.dtype}")
    if rgb.shape != (*depth.shape, 3) or rgb.dtype != np.uint8:
        raise MalformedFrameError(f"camera {name}: rgb must be {(*depth.shape, 3)} uint8, got {rgb.shape} {rgb.dtype}")
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise MalformedFrameError(f"camera {name}: K must be 3x3 and T_world_camera 4x4, got {K.shape}, {T.shape}")
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
        raise CalibrationError(f"camera {name}: intrinsics or extrinsics are not finite; recalibrate the camera")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise CalibrationError(f"camera {name}: focal lengths must be > 0 pixels, got fx={K[0, 0]}, fy={K[1, 1]}")
    R = T[:3, :3]
    if (np.abs(R.T @ R - np.eye(3)).max() > RIGID_TOL or abs(np.linalg.det(R) - 1) > RIGID_TOL
            or np.abs(T[3] - [0, 0, 0, 1]).max() > RIGID_TOL):
        raise CalibrationError(f"camera {name}: T_world_camera is not a rigid transform (rotation not orthonormal)")
    with np.errstate(invalid="ignore"):
        if not np.any(np.isfinite(depth) & (depth > 0)):
            raise InvalidDepthError(f"camera {name}: no pixel has a valid depth (all NaN or <= 0)")


def usable_frames(
    obs: Observation, expected: Iterable[str] | None = None
) -> tuple[Observation, dict[str, ObservationError]]:
    """Drop the frames the agent cannot use and say which and why.

    Args:
        obs: the observation as delivered.
        expected: the cameras the agent was configured with; one that delivered no frame is reported as a
            :class:`~hiwe.errors.CameraLostError`. None: only the delivered frames are judged.

    Returns:
        (the observation with the usable frames only, camera -> the error that made it unusable). The
        observation is ``obs`` itself when nothing was dropped.

    Raises:
        CameraLostError: no usable frame is left (the message lists each camera's reason).
    """
    dropped: dict[str, ObservationError] = {}
    for name in expected or ():
        if name not in obs.cameras:
            dropped[name] = CameraLostError(f"camera {name}: delivered no frame")
    keep = {}
    for name, frame in obs.cameras.items():
        try:
            validate_frame(frame)
        except ObservationError as err:
            dropped[name] = err
        else:
            keep[name] = frame
    if not keep:
        reasons = "; ".join(f"{type(e).__name__}: {e}" for e in dropped.values()) or "no frames at all"
        raise CameraLostError(f"no usable camera left ({reasons})")
    if len(keep) == len(obs.cameras):
        return obs, dropped
    return dataclasses.replace(obs, cameras=keep), dropped
