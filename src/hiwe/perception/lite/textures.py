"""Procedural surface textures for the pointing data's appearance randomisation (:mod:`hiwe.perception.lite.
appearance`): wood planks, tiles, speckle, checker, stripes and marble, applied to a rendered frame's table and floor
pixels at each pixel's world point (the renderer draws flat colours; see :func:`apply_textures`). Frames: world
(robot base) frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError
from hiwe.geometry.camera import deproject
from hiwe.types import CameraFrame

#: The table top's height in the world frame, metres (:mod:`hiwe.sim.world`: z = 0).
TABLE_TOP_Z = 0.0
#: Procedural texture patterns (``plain``: none).
TEXTURES: tuple[str, ...] = ("plain", "wood", "tiles", "speckle", "checker", "stripes", "marble")


@dataclass(frozen=True)
class TextureDraw:
    """One drawn surface texture.

    Attributes:
        pattern: one of :data:`TEXTURES`.
        scale: the pattern's period, metres.
        angle: the pattern's orientation about the world z axis, radians.
        contrast: the brightness swing (pixel scaled by ``1 + contrast * (2 t - 1)``).
        seed: seeds the pattern's noise lattice.
    """

    pattern: str
    scale: float
    angle: float
    contrast: float
    seed: int


def apply_textures(frame: CameraFrame, table: TextureDraw | None, floor: TextureDraw | None, floor_z: float
                   ) -> np.ndarray:
    """``frame.rgb`` with ``table`` on the table top's pixels and ``floor`` on the floor's (a new (H, W, 3) uint8 array;
    ``frame.rgb`` itself when both are None): each pixel's shaded colour scaled by ``1 + contrast * (2 t - 1)``, ``t``
    the pattern at the pixel's world point: from its depth on the table (entity ``table``), from its ray's
    intersection with the floor plane at height ``floor_z`` (metres) where no entity is (the floor has no depth).

    Raises:
        ConfigError: a texture asked for on a frame rendered without segmentation.
    """
    if table is None and floor is None:
        return frame.rgb
    if frame.segmentation is None:
        raise ConfigError(f"camera {frame.name}: textures need a frame rendered with segmentation")
    factor = np.ones(frame.depth.shape, dtype=np.float64)
    table_ids = [i for i, n in frame.id_to_name.items() if n == "table"]
    if table is not None and table_ids:
        m = np.isin(frame.segmentation, table_ids) & np.isfinite(frame.depth)
        vv, uu = np.nonzero(m)
        if len(vv):
            pts = deproject(np.stack([uu, vv], axis=1).astype(float), frame.depth[vv, uu].astype(float),
                            frame.K, frame.T_world_camera)
            top = pts[:, 2] > TABLE_TOP_Z - 0.005  # the top face only (its sides would streak)
            factor[vv[top], uu[top]] = texture_factor(table, pts[top, 0], pts[top, 1])
    if floor is not None:
        vv, uu = np.nonzero(frame.segmentation < 0)
        xy, hit = plane_points(uu, vv, frame.K, frame.T_world_camera, floor_z)
        factor[vv[hit], uu[hit]] = texture_factor(floor, xy[hit, 0], xy[hit, 1])
    return np.clip(np.rint(frame.rgb.astype(np.float64) * factor[..., None]), 0, 255).astype(np.uint8)


def plane_points(uu: np.ndarray, vv: np.ndarray, K: np.ndarray, T: np.ndarray, z: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) where pixel rays (OpenCV camera, pose ``T`` camera-to-world) meet the plane at height ``z``,
    and which rays meet it in front of the camera."""
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones(len(uu))], axis=1) @ T[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (z - T[2, 3]) / rays[:, 2]
    hit = np.isfinite(lam) & (lam > 0)
    xy = T[:2, 3] + np.where(hit, lam, 0.0)[:, None] * rays[:, :2]
    return xy, hit


def _lattice_noise(x: np.ndarray, y: np.ndarray, seed: int, size: int = 64) -> np.ndarray:
    """Smooth value noise in [0, 1] on a unit lattice (bilinear, smoothstep-eased; repeats every ``size``)."""
    table = np.random.default_rng(seed).random((size, size))
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    i0, j0 = x0.astype(np.int64) % size, y0.astype(np.int64) % size
    i1, j1 = (i0 + 1) % size, (j0 + 1) % size
    top = table[i0, j0] * (1 - fx) + table[i1, j0] * fx
    bottom = table[i0, j1] * (1 - fx) + table[i1, j1] * fx
    return top * (1 - fy) + bottom * fy


def _fbm(x: np.ndarray, y: np.ndarray, seed: int, octaves: int = 4) -> np.ndarray:
    out, amp, total = np.zeros_like(x), 1.0, 0.0
    for o in range(octaves):
        out += amp * _lattice_noise(x * 2**o, y * 2**o, seed + o)
        total += amp
        amp *= 0.5
    return out / total


def texture_value(tex: TextureDraw, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The pattern's value ``t`` in [0, 1] at world points (``x``, ``y``) (metres; shape kept)."""
    c, s = np.cos(tex.angle), np.sin(tex.angle)
    u, v = (c * x + s * y) / tex.scale, (-s * x + c * y) / tex.scale
    p = tex.pattern
    if p == "plain":
        return np.full(np.shape(x), 0.5)
    if p == "wood":  # planks along u, grain rings bent by noise, each plank its own shade
        plank = np.floor(v)
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (4.0 * v + 1.5 * _fbm(u * 0.5, v * 4.0, tex.seed)))
        shade = _lattice_noise(plank * 7.3, plank * 3.1, tex.seed + 9)
        edge = np.minimum(v - plank, plank + 1 - v) < 0.03  # the dark seam between planks
        return np.where(edge, 0.0, 0.2 + 0.45 * rings**3 + 0.35 * shade)
    if p == "tiles":  # square tiles with dark grout, each tile its own shade
        fu, fv = u - np.floor(u), v - np.floor(v)
        grout = np.minimum(np.minimum(fu, 1 - fu), np.minimum(fv, 1 - fv)) < 0.04
        return np.where(grout, 0.0, 0.6 + 0.4 * _lattice_noise(np.floor(u) * 5.7, np.floor(v) * 2.9, tex.seed))
    if p == "speckle":  # granite-like: fine noise
        return _fbm(u * 6.0, v * 6.0, tex.seed, octaves=2)
    if p == "checker":
        return ((np.floor(u) + np.floor(v)) % 2).astype(float)
    if p == "stripes":
        return (u - np.floor(u) < 0.5).astype(float)
    if p == "marble":  # veins: a sine of u bent by turbulence
        return (0.5 + 0.5 * np.sin(2 * np.pi * (u + 2.0 * _fbm(u, v, tex.seed)))) ** 4
    raise ConfigError(f"unknown texture {p!r}; known: {', '.join(TEXTURES)}")


def texture_factor(tex: TextureDraw, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 1.0 + tex.contrast * (2.0 * texture_value(tex, x, y) - 1.0)


__all__ = ["TEXTURES", "TextureDraw", "apply_textures", "plane_points", "texture_factor", "texture_value"]
