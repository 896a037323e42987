"""Appearance randomisation of a rendered scene, of the kind a real camera and room bring.

Applied to a :class:`~hiwe.sim.world.World` after ``env.reset(seed)`` and before rendering, and undone afterwards::

    with randomized_appearance(env.world, TRAIN_APPEARANCE, rng) as look:
        frame = env.world.render("front", segmentation=True)
        rgb = look.noisy(frame.rgb)

What is randomised (the MuJoCo model is edited in place, then ``mj_forward``; every edited array is restored
exactly on exit, also when the body raises, so nothing leaks into the next scene):

- the table top's colour (``geom_rgba``, and ``mat_rgba`` of a geom that has a material) and the floor's colour
  (the background of the front view), each from a palette plus a small per-channel jitter;
- the lights' diffuse intensity: one factor for the directional key light(s) (``light_diffuse``) and the
  headlight (``vis.headlight.diffuse``);
- each light's direction (``light_dir``), tilted by up to ``light_tilt_deg``;
- the configured cameras' poses (``cam_pos``, ``cam_quat``): a shift of up to ``camera_jitter_mm`` per axis and
  a rotation of up to ``camera_jitter_deg`` about a random axis (the rendered frame's extrinsics follow, and the
  segmentation is rendered from the same pose, so labels stay exact);
- Gaussian pixel noise on the rendered RGB (``rgb_noise``, 0-255 scale, clipped to uint8).

What is NOT randomised (be aware when reading results on a held-out appearance split): the objects' own colours
and sizes (the tasks draw those), textures (the world has none; the table stays a flat colour), extra
distractor objects (they would need geometry at build time), shadows and reflections (the renderer has them off),
camera intrinsics, motion blur, exposure curves, lens distortion and depth noise (see :mod:`hiwe.sim.sensors`
for the depth camera's).

The two presets are disjoint where it matters: :data:`TRAIN_APPEARANCE` and :data:`HELDOUT_APPEARANCE` share no
table or floor colour (palettes at least ``2 * jitter`` apart per channel, see :func:`palettes_disjoint`) and
their light-intensity ranges do not overlap; the held-out one also tilts lights and moves the camera more.
``DEFAULT_APPEARANCE`` (None) renders the scene as it is.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np

from hiwe.errors import ConfigError

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class AppearanceConfig:
    """Ranges of the appearance randomisation.

    Attributes:
        name: recorded in the samples' ``appearance`` tag (``train``, ``heldout``, ...).
        table_rgb: palette of table-top colours (RGB in [0, 1]); one is drawn per scene.
        floor_rgb: palette of floor colours.
        color_jitter: uniform per-channel jitter added to the drawn table and floor colours, +- this.
        light_scale: (lo, hi) multiplier of every light's diffuse intensity, drawn uniformly.
        light_tilt_deg: largest change of each light's direction, degrees (uniform angle, random axis).
        camera_jitter_mm: largest shift of each camera along each axis, millimetres.
        camera_jitter_deg: largest rotation of each camera, degrees (uniform angle, random axis).
        rgb_noise: standard deviation of the Gaussian pixel noise added to the rendered RGB (0-255 scale).
    """

    name: str
    table_rgb: tuple[RGB, ...]
    floor_rgb: tuple[RGB, ...]
    color_jitter: float = 0.03
    light_scale: tuple[float, float] = (1.0, 1.0)
    light_tilt_deg: float = 0.0
    camera_jitter_mm: float = 0.0
    camera_jitter_deg: float = 0.0
    rgb_noise: float = 0.0

    def __post_init__(self) -> None:
        for label, pal in (("table_rgb", self.table_rgb), ("floor_rgb", self.floor_rgb)):
            a = np.asarray(pal, dtype=float)
            if a.ndim != 2 or a.shape[1] != 3 or len(a) == 0 or a.min() < 0 or a.max() > 1:
                raise ConfigError(f"appearance {self.name}: {label} must be a non-empty list of RGB in [0, 1]")
        lo, hi = self.light_scale
        if not 0 < lo <= hi:
            raise ConfigError(f"appearance {self.name}: light_scale must be 0 < lo <= hi, got {self.light_scale}")
        for label in ("color_jitter", "light_tilt_deg", "camera_jitter_mm", "camera_jitter_deg", "rgb_noise"):
            if getattr(self, label) < 0:
                raise ConfigError(f"appearance {self.name}: {label} must be >= 0")


#: Training appearance: wood, beige and grey tables, mid-grey floors, light intensity 0.8-1.15.
TRAIN_APPEARANCE = AppearanceConfig(
    name="train",
    table_rgb=((0.62, 0.50, 0.38), (0.52, 0.40, 0.28), (0.72, 0.62, 0.48), (0.50, 0.50, 0.50), (0.78, 0.72, 0.62),
               (0.44, 0.36, 0.32)),
    floor_rgb=((0.35, 0.35, 0.38), (0.45, 0.40, 0.35), (0.26, 0.28, 0.31)),
    color_jitter=0.03, light_scale=(0.8, 1.15), light_tilt_deg=15.0, camera_jitter_mm=5.0, camera_jitter_deg=1.0,
    rgb_noise=2.0,
)
#: Held-out appearance: dark walnut, birch, slate, black and sage tables, other floors, dimmer light (0.5-0.7),
#: larger light tilts, camera jitter and noise.
HELDOUT_APPEARANCE = AppearanceConfig(
    name="heldout",
    table_rgb=((0.30, 0.20, 0.13), (0.90, 0.84, 0.70), (0.36, 0.42, 0.52), (0.22, 0.22, 0.24), (0.58, 0.66, 0.56)),
    floor_rgb=((0.58, 0.58, 0.62), (0.18, 0.14, 0.11), (0.30, 0.40, 0.30)),
    color_jitter=0.03, light_scale=(0.5, 0.7), light_tilt_deg=30.0, camera_jitter_mm=10.0, camera_jitter_deg=2.0,
    rgb_noise=4.0,
)
#: As rendered: no randomisation.
DEFAULT_APPEARANCE: AppearanceConfig | None = None


def palettes_disjoint(a: AppearanceConfig, b: AppearanceConfig) -> bool:
    """True when no jittered table or floor colour of ``a`` can equal one of ``b`` (every pair of palette colours
    differs by more than the two jitters in some channel) and their light-intensity ranges do not overlap."""
    for pa, pb in ((a.table_rgb, b.table_rgb), (a.floor_rgb, b.floor_rgb)):
        d = np.abs(np.asarray(pa)[:, None, :] - np.asarray(pb)[None, :, :]).max(axis=-1)
        if (d <= a.color_jitter + b.color_jitter).any():
            return False
    return a.light_scale[1] < b.light_scale[0] or b.light_scale[1] < a.light_scale[0]


@dataclass(frozen=True)
class AppearanceDraw:
    """What one scene drew (recorded for reproducibility; None fields: not randomised).

    Attributes:
        table_rgb, floor_rgb: the colours applied.
        light_scale: the diffuse multiplier.
        rgb_noise: the pixel noise's standard deviation.
        noise_seed: seeds the pixel noise of :meth:`noisy`.
    """

    table_rgb: RGB | None = None
    floor_rgb: RGB | None = None
    light_scale: float = 1.0
    rgb_noise: float = 0.0
    noise_seed: int = 0

    def noisy(self, rgb: np.ndarray) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8 plus Gaussian noise of std ``rgb_noise``, rounded and clipped to uint8 (a new
        array; the same draw gives the same noise). ``rgb`` itself when there is no noise."""
        if self.rgb_noise <= 0:
            return rgb
        rng = np.random.default_rng(self.noise_seed)
        noise = rng.normal(0.0, self.rgb_noise, size=rgb.shape)
        return np.clip(np.rint(rgb.astype(np.float64) + noise), 0, 255).astype(np.uint8)


def _rotvec_quat(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def _random_rotation(rng: np.random.Generator, max_deg: float) -> np.ndarray:
    """(w, x, y, z) rotation by U(0, max_deg) about a uniformly random axis."""
    axis = rng.normal(size=3)
    return _rotvec_quat(axis, np.deg2rad(rng.uniform(0.0, max_deg)))


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    qv = np.concatenate([[0.0], v])
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _quat_mul(_quat_mul(q, qv), conj)[1:]


def _jittered(rng: np.random.Generator, palette: tuple[RGB, ...], jitter: float) -> RGB:
    base = np.asarray(palette[int(rng.integers(len(palette)))], dtype=float)
    c = np.clip(base + rng.uniform(-jitter, jitter, size=3), 0.0, 1.0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _geoms(world, table: bool) -> np.ndarray:
    m = world.model
    if table:
        return np.flatnonzero(world.geom_entity == world.entity_ids["table"])
    floor = [g for g in range(m.ngeom) if m.geom(g).name == "floor"]
    return np.asarray(floor, dtype=int)


def _snapshot(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {"geom_rgba": model.geom_rgba.copy(), "mat_rgba": model.mat_rgba.copy(),
            "light_diffuse": model.light_diffuse.copy(), "light_dir": model.light_dir.copy(),
            "cam_pos": model.cam_pos.copy(), "cam_quat": model.cam_quat.copy(),
            "headlight_diffuse": np.array(model.vis.headlight.diffuse, dtype=np.float32)}


def _restore(model: mujoco.MjModel, saved: dict[str, np.ndarray]) -> None:
    for k in ("geom_rgba", "mat_rgba", "light_diffuse", "light_dir", "cam_pos", "cam_quat"):
        getattr(model, k)[...] = saved[k]
    model.vis.headlight.diffuse[:] = saved["headlight_diffuse"]


def _paint(model: mujoco.MjModel, geoms: np.ndarray, rgb: RGB) -> None:
    for g in geoms:
        model.geom_rgba[g, :3] = rgb
        mat = model.geom_matid[g]
        if mat >= 0:
            model.mat_rgba[mat, :3] = rgb


def apply_appearance(world, cfg: AppearanceConfig, rng: np.random.Generator,
                     cameras: tuple[str, ...] | None = None) -> AppearanceDraw:
    """Edit ``world``'s model in place with one draw of ``cfg`` (no restoring: see :func:`randomized_appearance`).

    Args:
        world: the world (after its episode reset).
        cfg: the ranges.
        rng: draws everything (a fixed draw order: table, floor, light scale, light tilts, cameras, noise seed).
        cameras: which cameras to jitter (default: the world's configured cameras).
    """
    m = world.model
    table_rgb = _jittered(rng, cfg.table_rgb, cfg.color_jitter)
    floor_rgb = _jittered(rng, cfg.floor_rgb, cfg.color_jitter)
    _paint(m, _geoms(world, table=True), table_rgb)
    _paint(m, _geoms(world, table=False), floor_rgb)
    scale = float(rng.uniform(*cfg.light_scale))
    m.light_diffuse[...] = np.clip(m.light_diffuse * scale, 0.0, 1.0)
    m.vis.headlight.diffuse[:] = np.clip(np.asarray(m.vis.headlight.diffuse) * scale, 0.0, 1.0)
    for i in range(m.nlight):
        q = _random_rotation(rng, cfg.light_tilt_deg)
        d = _rotate(q, m.light_dir[i].astype(float))
        m.light_dir[i] = d / np.linalg.norm(d)
    for cam in cameras if cameras is not None else world.config.cameras:
        cid = world.camera_ids[cam]
        m.cam_pos[cid] += rng.uniform(-1.0, 1.0, size=3) * cfg.camera_jitter_mm / 1000.0
        q = _quat_mul(m.cam_quat[cid].astype(float), _random_rotation(rng, cfg.camera_jitter_deg))
        m.cam_quat[cid] = q / np.linalg.norm(q)
    noise_seed = int(rng.integers(2**63 - 1))
    mujoco.mj_forward(m, world.data)
    return AppearanceDraw(table_rgb=table_rgb, floor_rgb=floor_rgb, light_scale=scale, rgb_noise=cfg.rgb_noise,
                          noise_seed=noise_seed)


@contextmanager
def randomized_appearance(world, cfg: AppearanceConfig | None, rng: np.random.Generator,
                          cameras: tuple[str, ...] | None = None) -> Iterator[AppearanceDraw]:
    """Randomise ``world``'s appearance for the body of the ``with`` block, then restore the model exactly.

    Yields the :class:`AppearanceDraw`; apply its :meth:`~AppearanceDraw.noisy` to rendered RGB. With ``cfg``
    None the world is left as it is and the draw adds no noise.
    """
    if cfg is None:
        yield AppearanceDraw()
        return
    saved = _snapshot(world.model)
    try:
        yield apply_appearance(world, cfg, rng, cameras)
    finally:
        _restore(world.model, saved)
        mujoco.mj_forward(world.model, world.data)
