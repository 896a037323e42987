"""Appearance randomisation of a rendered scene, of the kind a real camera and room bring.

Applied to a :class:`~hiwe.sim.world.World` after ``env.reset(seed)`` and before rendering, and undone afterwards::

    with randomized_appearance(env.world, TRAIN_APPEARANCE, rng) as look:
        frame = env.world.render("front", segmentation=True)
        rgb = look.finish(frame)        # textures (if any), then pixel noise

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
- Gaussian pixel noise on the rendered RGB (``rgb_noise``, 0-255 scale, clipped to uint8);
- with ``table_textures`` / ``floor_textures``: a procedural texture (:data:`TEXTURES`: wood grain, tiles,
  speckle, checker, stripes, marble) on the table top's and the floor's pixels. The renderer draws flat colours, so
  the texture is applied to the rendered image: each table pixel's world point (from its depth; floor pixels, which
  carry no depth, from their ray's intersection with the floor plane) is looked up in the pattern, and the pixel's
  shaded colour is scaled by ``1 + contrast * (2 t - 1)``, ``t`` in [0, 1] the pattern's value there. The pattern
  is fixed to the surface (perspective-correct, occluded where objects cover it), not to the image;
- with ``clutter``: distractor objects on the table (spheres, lying capsules, plump ellipsoids of random size, yaw
  and colour: rounded shapes no task object has, so that "the block" or "the target" stays unambiguous, and colours
  well away from every task object's, :data:`hiwe.perception.lite.clutter.CLUTTER_COLOR_GAP`), at free spots in
  view, away from every task object and the robot. They need a world built with
  ``WorldConfig(clutter=n)`` (non-colliding bodies parked out of sight; entities ``clutter 0``, ...), are moved
  onto the table for the render and parked again on exit. They are segmented like any entity but never an answer:
  the referring generator counts them as competitors ("the lime one" only if no clutter is lime) and never names
  them (:func:`hiwe.perception.refer.scene_samples`).

What is NOT randomised (be aware when reading results on a held-out appearance split): the objects' own colours
and sizes (the tasks draw those), textures with relief or specular maps, shadows and reflections (the renderer has
them off), camera intrinsics, motion blur, exposure curves, lens distortion and depth noise (see
:mod:`hiwe.sim.sensors` for the depth camera's). Clutter never touches or occludes-by-contact the task objects
(it stands apart, though it may hide part of one from the camera).

The presets are disjoint where it matters: :data:`TRAIN_APPEARANCE` and :data:`HELDOUT_APPEARANCE` share no
table or floor colour (palettes at least ``2 * jitter`` apart per channel, see :func:`palettes_disjoint`) and
their light-intensity ranges do not overlap; the held-out one also tilts lights and moves the camera more.
:data:`TRAIN_TEXTURED_APPEARANCE` and :data:`HELDOUT_TEXTURED_APPEARANCE` are the two with textures and clutter
added (disjoint texture patterns; the held-out one has more clutter and one more shape, the ellipsoid).
``DEFAULT_APPEARANCE`` (None) renders the scene as it is.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.lite.clutter import ClutterDraw, place_clutter
from hiwe.perception.lite.textures import TEXTURES, TextureDraw, apply_textures
from hiwe.types import CameraFrame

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
        table_textures, floor_textures: patterns (:data:`TEXTURES`) drawn from per scene for the table top and the
            floor; empty: no texture.
        texture_contrast: (lo, hi) contrast of the drawn texture, uniform.
        texture_scale_m: (lo, hi) the pattern's period (tile, plank, stripe width), metres, uniform.
        clutter: (lo, hi) number of clutter objects put on the table, uniform integer (needs a world built with
            that many clutter bodies of each shape).
        clutter_shapes: the shapes drawn (of :data:`hiwe.sim.world.CLUTTER_SHAPES`).
        clutter_half_m: (lo, hi) clutter objects' largest half extent, metres.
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
    table_textures: tuple[str, ...] = ()
    floor_textures: tuple[str, ...] = ()
    texture_contrast: tuple[float, float] = (0.1, 0.3)
    texture_scale_m: tuple[float, float] = (0.04, 0.12)
    clutter: tuple[int, int] = (0, 0)
    clutter_shapes: tuple[str, ...] = ("sphere", "capsule")
    clutter_half_m: tuple[float, float] = (0.02, 0.045)

    def __post_init__(self) -> None:
        from hiwe.sim.world import CLUTTER_MAX_HALF, CLUTTER_SHAPES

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
        bad = [t for t in (*self.table_textures, *self.floor_textures) if t not in TEXTURES]
        if bad:
            raise ConfigError(f"appearance {self.name}: unknown texture(s) {', '.join(bad)}; known: "
                              f"{', '.join(TEXTURES)}")
        bad = [t for t in self.clutter_shapes if t not in CLUTTER_SHAPES]
        if bad or not self.clutter_shapes:
            raise ConfigError(f"appearance {self.name}: clutter_shapes must be some of {', '.join(CLUTTER_SHAPES)}")
        checks = (("texture_contrast", self.texture_contrast, 0.0, 1.0), ("texture_scale_m", self.texture_scale_m,
                  1e-3, 10.0), ("clutter", self.clutter, 0, 16), ("clutter_half_m", self.clutter_half_m, 5e-3,
                  CLUTTER_MAX_HALF))
        for label, (lo, hi), least, most in checks:
            if not least <= lo <= hi <= most:
                raise ConfigError(f"appearance {self.name}: {label} must be {least} <= lo <= hi <= {most}, "
                                  f"got ({lo}, {hi})")

    @property
    def textured(self) -> bool:
        """Whether a texture can be drawn (some pattern other than ``plain``)."""
        return any(t != "plain" for t in (*self.table_textures, *self.floor_textures))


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
#: Training appearance with textures and clutter: :data:`TRAIN_APPEARANCE` plus wood / tiles / speckle (or plain)
#: tables, speckle / tiles (or plain) floors, and 0-3 spheres and lying capsules on the table.
TRAIN_TEXTURED_APPEARANCE = replace(
    TRAIN_APPEARANCE, name="train_textured", table_textures=("plain", "wood", "tiles", "speckle"),
    floor_textures=("plain", "speckle", "tiles"), clutter=(0, 3), clutter_shapes=("sphere", "capsule"),
)
#: Held-out appearance with textures and clutter: :data:`HELDOUT_APPEARANCE` plus checker / stripes / marble tables
#: and floors (patterns never trained on), and 2-5 clutter objects, ellipsoids (never trained on) among them.
HELDOUT_TEXTURED_APPEARANCE = replace(
    HELDOUT_APPEARANCE, name="heldout_textured", table_textures=("checker", "stripes", "marble"),
    floor_textures=("checker", "stripes", "marble"), texture_contrast=(0.15, 0.35), clutter=(2, 5),
    clutter_shapes=("sphere", "capsule", "ellipsoid"),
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
        table_texture, floor_texture: the textures :meth:`finish` applies (None: none).
        floor_z: the floor plane's height in the world frame, metres (floor texture lookup).
        clutter: the clutter objects placed for this scene.
        clutter_skipped: clutter objects drawn but not placed (no free spot found).
    """

    table_rgb: RGB | None = None
    floor_rgb: RGB | None = None
    light_scale: float = 1.0
    rgb_noise: float = 0.0
    noise_seed: int = 0
    table_texture: TextureDraw | None = None
    floor_texture: TextureDraw | None = None
    floor_z: float = 0.0
    clutter: tuple[ClutterDraw, ...] = field(default_factory=tuple)
    clutter_skipped: int = 0

    def noisy(self, rgb: np.ndarray) -> np.ndarray:
        """``rgb`` (H, W, 3) uint8 plus Gaussian noise of std ``rgb_noise``, rounded and clipped to uint8 (a new
        array; the same draw gives the same noise). ``rgb`` itself when there is no noise."""
        if self.rgb_noise <= 0:
            return rgb
        rng = np.random.default_rng(self.noise_seed)
        noise = rng.normal(0.0, self.rgb_noise, size=rgb.shape)
        return np.clip(np.rint(rgb.astype(np.float64) + noise), 0, 255).astype(np.uint8)

    def textured(self, frame: CameraFrame) -> np.ndarray:
        """``frame.rgb`` with the drawn textures on the table's and the floor's pixels (a new (H, W, 3) uint8
        array; ``frame.rgb`` itself without textures): :func:`hiwe.perception.lite.textures.apply_textures`."""
        return apply_textures(frame, self.table_texture, self.floor_texture, self.floor_z)

    def finish(self, frame: CameraFrame) -> np.ndarray:
        """The image a camera would give: :meth:`textured`, then :meth:`noisy`."""
        return self.noisy(self.textured(frame))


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
            "body_pos": model.body_pos.copy(), "body_quat": model.body_quat.copy(),
            "geom_size": model.geom_size.copy(),
            "headlight_diffuse": np.array(model.vis.headlight.diffuse, dtype=np.float32)}


def _restore(model: mujoco.MjModel, saved: dict[str, np.ndarray]) -> None:
    for k in ("geom_rgba", "mat_rgba", "light_diffuse", "light_dir", "cam_pos", "cam_quat", "body_pos", "body_quat",
              "geom_size"):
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
        rng: draws everything (a fixed draw order: table, floor, light scale, light tilts, cameras, noise seed,
            then, where ``cfg`` has them, textures and clutter: a config without them draws as before they were
            added).
        cameras: which cameras to jitter (default: the world's configured cameras).

    Raises:
        ConfigError: ``cfg`` asks for more clutter than ``world`` was built with.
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
    table_tex = _draw_texture(rng, cfg, cfg.table_textures)
    floor_tex = _draw_texture(rng, cfg, cfg.floor_textures)
    floor = _geoms(world, table=False)
    floor_z = float(m.geom_pos[floor[0], 2]) if len(floor) else 0.0
    mujoco.mj_forward(m, world.data)
    cams = tuple(cameras if cameras is not None else world.config.cameras)
    placed, skipped = (place_clutter(world, cfg.clutter, cfg.clutter_shapes, cfg.clutter_half_m, rng, cams,
                                     label=cfg.name) if cfg.clutter[1] > 0 else ((), 0))
    if placed:
        mujoco.mj_forward(m, world.data)
    return AppearanceDraw(table_rgb=table_rgb, floor_rgb=floor_rgb, light_scale=scale, rgb_noise=cfg.rgb_noise,
                          noise_seed=noise_seed, table_texture=table_tex, floor_texture=floor_tex, floor_z=floor_z,
                          clutter=placed, clutter_skipped=skipped)


def _draw_texture(rng: np.random.Generator, cfg: AppearanceConfig, patterns: tuple[str, ...]) -> TextureDraw | None:
    if not patterns:
        return None
    pattern = patterns[int(rng.integers(len(patterns)))]
    tex = TextureDraw(pattern=pattern, scale=float(rng.uniform(*cfg.texture_scale_m)),
                      angle=float(rng.uniform(0, np.pi)), contrast=float(rng.uniform(*cfg.texture_contrast)),
                      seed=int(rng.integers(2**31 - 1)))
    return None if pattern == "plain" else tex


@contextmanager
def randomized_appearance(world, cfg: AppearanceConfig | None, rng: np.random.Generator,
                          cameras: tuple[str, ...] | None = None) -> Iterator[AppearanceDraw]:
    """Randomise ``world``'s appearance for the body of the ``with`` block, then restore the model exactly.

    Yields the :class:`AppearanceDraw`; apply its :meth:`~AppearanceDraw.finish` to a rendered frame. With ``cfg``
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
