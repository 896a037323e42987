"""Realistic faults of the simulated RGB-D cameras: options of the observation stage (``--sensors.<field>``).

A renderer's frames are perfect; a real RGB-D camera's are not. :func:`apply_sensor_faults` turns the former into
the latter: depth noise growing with distance, depth missing at depth edges and on dark or specular (near-white)
patches, a camera that delivers nothing, and a calibration error in the extrinsics the robot believes. It lives
in :mod:`hiwe.sim` because it is part of the *simulated sensor*: the agent never calls it and never knows its
parameters (on a real robot this module is replaced by the camera itself); the agent's side, dropping frames it
cannot use, is :mod:`hiwe.world.frames`.

Every fault is off by default; with all off, :func:`apply_sensor_faults` returns the observation unchanged (the
same arrays). The faults draw from their own generator (:func:`sensor_rng`, derived from the episode seed), so an
episode's main generator draws are the same with faults on or off.

Frames: depth is float32 metres along the camera's z axis, NaN where invalid (:mod:`hiwe.types`); extrinsics are
camera-to-world (OpenCV camera axes); calibration errors are given in the camera frame (so that a wrist camera's
error moves with the hand, as a hand-eye calibration error does).
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError
from hiwe.geometry.rotations import rot_about
from hiwe.types import CameraFrame, Observation

#: Second entry of the sensor generator's seed (``np.random.default_rng([seed, SENSOR_STREAM])``).
SENSOR_STREAM = 0x5E45


@dataclass(frozen=True)
class SensorConfig:
    """Sensor faults applied to every observation (each off by default)."""

    depth_noise_k: float = 0.0
    """depth noise: Gaussian with sigma = k * z^2 (k in 1/m, z in m); ~0.0025 is a RealSense D435 at 50 px"""
    edge_dropout: float = 0.0
    """probability that a pixel next to a depth discontinuity loses its depth"""
    edge_threshold: float = 0.02
    """depth jump between 4-neighbours that makes a discontinuity, m (a neighbour without depth is one)"""
    dark_dropout: float = 0.0
    """probability that a dark pixel (mean RGB below dark_threshold) loses its depth"""
    dark_threshold: int = 30
    """mean RGB intensity (0-255) below which a pixel is dark"""
    specular_dropout: float = 0.0
    """probability that a near-white saturated pixel (every channel >= specular_threshold) loses its depth"""
    specular_threshold: int = 240
    """channel value (0-255) from which a pixel counts as saturated"""
    drop_camera: str | None = None
    """a camera that delivers no frame (its frame is removed from every observation)"""
    extrinsic_mm: float = 0.0
    """calibration error: the reported camera position is off by this much, mm (a fixed random direction per camera)"""
    extrinsic_deg: float = 0.0
    """calibration error: the reported camera rotation is off by this angle, degrees (fixed random axis per camera)"""

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ConfigError:
            return ConfigError(f"--sensors.{name} must be {why}, got {getattr(self, name)!r}")

        for name in ("edge_dropout", "dark_dropout", "specular_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise bad(name, "a probability in [0, 1]")
        for name in ("depth_noise_k", "edge_threshold", "extrinsic_mm", "extrinsic_deg"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise bad(name, "finite and >= 0")
        if self.edge_threshold <= 0:
            raise bad("edge_threshold", "> 0 m")
        if self.extrinsic_deg > 180:
            raise bad("extrinsic_deg", "<= 180 degrees")
        for name in ("dark_threshold", "specular_threshold"):
            if not 0 <= getattr(self, name) <= 255:
                raise bad(name, "an intensity in 0..255")
        if self.drop_camera is not None and not self.drop_camera:
            raise bad("drop_camera", "a camera name or None")

    @property
    def active(self) -> bool:
        """True when any fault is on."""
        return any((self.depth_noise_k, self.edge_dropout, self.dark_dropout, self.specular_dropout,
                    self.drop_camera is not None, self.extrinsic_mm, self.extrinsic_deg))


def sensor_rng(seed: int) -> np.random.Generator:
    """The sensor faults' generator for episode ``seed`` (separate from the episode's ``default_rng(seed)``)."""
    return np.random.default_rng([int(seed), SENSOR_STREAM])


def calibration_error(cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """(4, 4) rigid error ``T_err`` in the camera frame: a rotation by ``cfg.extrinsic_deg`` about a uniformly random
    axis and a translation of ``cfg.extrinsic_mm`` (as metres) along a uniformly random direction. The reported
    extrinsics are ``T_world_camera @ T_err``: their camera centre is ``extrinsic_mm`` from the true one and their
    rotation ``extrinsic_deg`` from it. Draws 6 normals from ``rng``."""
    axis, direction = rng.standard_normal(3), rng.standard_normal(3)
    T = np.eye(4)
    T[:3, :3] = rot_about(axis / np.linalg.norm(axis), math.radians(cfg.extrinsic_deg))
    T[:3, 3] = direction / np.linalg.norm(direction) * cfg.extrinsic_mm / 1000.0
    return T


def episode_calibration_errors(cfg: SensorConfig, seed: int, cameras: Iterable[str]) -> dict[str, np.ndarray]:
    """camera -> (4, 4) :func:`calibration_error` of episode ``seed``: each camera's error comes from its own
    generator (``[seed, SENSOR_STREAM, crc32(name)]``), so it does not depend on the other cameras or on how many
    observations were taken."""
    return {c: calibration_error(cfg, np.random.default_rng([int(seed), SENSOR_STREAM, zlib.crc32(c.encode())]))
            for c in cameras}


def depth_edges(depth: np.ndarray, threshold: float) -> np.ndarray:
    """(H, W) bool: pixels with valid depth whose depth differs from a 4-neighbour's by more than ``threshold`` m,
    or that have a 4-neighbour without depth (a surface against nothing). ``depth``: (H, W) metres, NaN invalid."""
    z = np.asarray(depth, dtype=np.float64)
    pad = np.pad(z, 1, mode="edge")
    centre = pad[1:-1, 1:-1]
    edge = np.zeros(z.shape, dtype=bool)
    for nb in (pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]):
        with np.errstate(invalid="ignore"):
            edge |= np.isnan(nb) | (np.abs(nb - centre) > threshold)
    return edge & np.isfinite(z)


def dropout_masks(frame: CameraFrame, cfg: SensorConfig) -> dict[str, np.ndarray]:
    """The pixels each dropout fault may hit: ``{"edge", "dark", "specular"}`` -> (H, W) bool (computed on the true
    frame; only those whose probability is > 0)."""
    rgb = np.asarray(frame.rgb)
    out = {}
    if cfg.edge_dropout > 0:
        out["edge"] = depth_edges(frame.depth, cfg.edge_threshold)
    if cfg.dark_dropout > 0:
        out["dark"] = rgb.mean(axis=2) < cfg.dark_threshold
    if cfg.specular_dropout > 0:
        out["specular"] = np.all(rgb >= cfg.specular_threshold, axis=2)
    return out


def _faulty_depth(frame: CameraFrame, cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """A new (H, W) float32 depth with noise and dropouts; draws only for the faults that are on."""
    z = np.array(frame.depth, dtype=np.float32, copy=True)
    probability = {"edge": cfg.edge_dropout, "dark": cfg.dark_dropout, "specular": cfg.specular_dropout}
    drop = np.zeros(z.shape, dtype=bool)
    for kind, mask in dropout_masks(frame, cfg).items():  # on the true depth, before the noise
        drop |= mask & (rng.random(z.shape) < probability[kind])
    if cfg.depth_noise_k > 0:
        sigma = cfg.depth_noise_k * np.square(z, dtype=np.float64)
        noisy = z + (rng.standard_normal(z.shape) * np.nan_to_num(sigma)).astype(np.float32)
        z = np.where(noisy > 0, noisy, np.float32(np.nan)).astype(np.float32)  # NaN stays NaN
    z[drop] = np.nan
    return z


def apply_sensor_faults(
    obs: Observation,
    cfg: SensorConfig,
    rng: np.random.Generator,
    *,
    calibration: Mapping[str, np.ndarray] | None = None,
) -> Observation:
    """The observation as faulty sensors would deliver it (pure: new frames, the inputs untouched).

    Args:
        obs: the renderer's observation.
        cfg: the faults.
        rng: the sensor generator (:func:`sensor_rng`); draws happen only for faults that are on.
        calibration: camera -> (4, 4) camera-frame error ``T_err`` of the reported extrinsics (reported =
            true @ T_err). None: drawn now from ``rng`` in camera-name order (:func:`calibration_error`); an
            episode's observations share one set (:class:`EpisodeSensors` does that).

    Returns:
        ``obs`` itself when no fault is on; else a new observation: ``cfg.drop_camera``'s frame removed, each
        remaining frame's depth with noise and dropouts (NaN), its ``T_world_camera`` perturbed; rgb, K,
        segmentation and the robot state are the true ones.
    """
    if not cfg.active:
        return obs
    calibrate = cfg.extrinsic_mm > 0 or cfg.extrinsic_deg > 0
    if calibrate and calibration is None:
        calibration = {c: calibration_error(cfg, rng) for c in sorted(obs.cameras)}
    frames = {}
    for name, frame in obs.cameras.items():
        if name == cfg.drop_camera:
            continue
        T = frame.T_world_camera
        if calibrate:
            assert calibration is not None
            T = np.asarray(T, dtype=np.float64) @ calibration[name]
        frames[name] = dataclasses.replace(frame, depth=_faulty_depth(frame, cfg, rng), T_world_camera=T)
    return dataclasses.replace(obs, cameras=frames)


class EpisodeSensors:
    """One episode's faulty cameras: the calibration errors fixed for the episode, the noise drawn per observation.

    Args:
        cfg: the faults.
        seed: the episode seed (the noise generator is :func:`sensor_rng` of it; each camera's calibration error is
            :func:`episode_calibration_errors`'s, drawn when the camera is first seen).

    >>> sensors = EpisodeSensors(SensorConfig(depth_noise_k=0.0025), seed=3)  # doctest: +SKIP
    >>> obs = sensors(world.observe(instruction))                            # doctest: +SKIP
    """

    def __init__(self, cfg: SensorConfig, seed: int) -> None:
        self.cfg, self.seed = cfg, int(seed)
        self.rng = sensor_rng(seed)
        self.calibration: dict[str, np.ndarray] = {}

    def __call__(self, obs: Observation) -> Observation:
        """:func:`apply_sensor_faults` with this episode's generator and calibration errors."""
        new = [c for c in obs.cameras if c not in self.calibration]
        self.calibration.update(episode_calibration_errors(self.cfg, self.seed, new))
        return apply_sensor_faults(obs, self.cfg, self.rng, calibration=self.calibration)
