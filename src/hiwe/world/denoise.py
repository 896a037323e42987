"""Depth denoising of RGB-D frames before the sensor world model reads them (what a depth camera's SDK
post-processing does: RealSense's spatial filter, a median on a stereo camera's disparity).

Each frame's noise is estimated from its own depth (:func:`depth_noise_k`): the robust spread (MAD) of the depth's
difference from its 3 x 3 median, per squared metre of depth, since stereo depth noise grows as z^2. A frame whose
noise at its median depth exceeds ``threshold`` gets an edge-preserving median filter (:func:`median_depth`), a
clean frame (the simulator's exact depth) is passed through untouched, so thin parts (a knife's blade a few pixels
wide) are not eroded when there is nothing to remove.

Depth is (H, W) float32 metres along the camera's z axis, NaN where missing.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from hiwe.types import CameraFrame, Observation

#: MAD -> standard deviation of a Gaussian.
_MAD_SIGMA = 1.4826


def _filled(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(depth with NaN as 0, float32; the (H, W) bool mask of valid pixels)."""
    valid = np.isfinite(depth) & (depth > 0)
    return np.where(valid, depth, 0.0).astype(np.float32), valid


def depth_noise_k(depth: np.ndarray) -> float:
    """Estimated depth noise coefficient k (1/m) of one frame, with sigma(z) = k z^2.

    The 3 x 3 median of a surface is the surface; the difference of a noisy pixel from it is its noise (times ~1.08
    for a 3 x 3 median of Gaussian noise); depth edges, a minority of pixels, do not move the median absolute
    deviation. Pixels next to missing depth are left out. 0.0 for exact depth.

    Args:
        depth: (H, W) float metres, NaN where missing.
    """
    d, valid = _filled(depth)
    if valid.sum() < 100:
        return 0.0
    med = cv2.medianBlur(d, 3)
    inner = cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if inner.sum() < 100:
        return 0.0
    z = d[inner]
    return float(_MAD_SIGMA * np.median(np.abs(z - med[inner]) / np.square(z)))


def median_depth(depth: np.ndarray, ksize: int = 5) -> np.ndarray:
    """``depth`` through a ``ksize`` x ``ksize`` median (3 or 5: OpenCV's float32 limit); missing pixels stay missing,
    and a pixel whose window is mostly missing becomes missing. (H, W) float32 metres, NaN where missing."""
    d, valid = _filled(depth)
    out = cv2.medianBlur(d, ksize)
    return np.where(valid & (out > 0), out, np.nan).astype(np.float32)


def denoise_frame(frame: CameraFrame, threshold: float = 0.001, ksize: int = 5) -> tuple[CameraFrame, float]:
    """``frame`` with its depth median-filtered when its estimated noise at its median depth exceeds ``threshold``
    (metres); the frame itself otherwise. Returns (the frame, the estimated k in 1/m)."""
    k = depth_noise_k(frame.depth)
    z = frame.depth[np.isfinite(frame.depth)]
    if not len(z) or k * float(np.median(z)) ** 2 <= threshold:
        return frame, k
    return replace(frame, depth=median_depth(frame.depth, ksize)), k


def denoise_observation(obs: Observation, threshold: float = 0.001) -> tuple[Observation, bool]:
    """``obs`` with each frame through :func:`denoise_frame` (rgb, K, poses and joint state unchanged), and whether
    any frame was noisy enough to be filtered."""
    out = {n: denoise_frame(f, threshold)[0] for n, f in obs.cameras.items()}
    noisy = any(out[n] is not f for n, f in obs.cameras.items())
    return replace(obs, cameras=out), noisy
