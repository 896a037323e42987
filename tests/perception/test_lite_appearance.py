"""Textures and clutter in the pointing data's appearance randomisation (hiwe.perception.lite.appearance)."""

import dataclasses
import json

import mujoco
import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import ConfigError
from hiwe.geometry.camera import deproject
from hiwe.perception.lite import build_pointing_dataset, read_dataset
from hiwe.perception.lite.appearance import (
    HELDOUT_TEXTURED_APPEARANCE,
    TRAIN_APPEARANCE,
    TRAIN_TEXTURED_APPEARANCE,
    randomized_appearance,
)
from hiwe.perception.lite.clutter import CLUTTER_CLEARANCE, CLUTTER_COLOR_GAP
from hiwe.perception.lite.textures import TextureDraw, plane_points, texture_value
from hiwe.sim.world import CLUTTER_PARK, CLUTTER_SHAPES, WorldConfig

#: Only the texture differs from the training look: the same draws of colours, light and camera.
CHECKER = dataclasses.replace(TRAIN_APPEARANCE, name="checker", table_textures=("checker",),
                              floor_textures=("checker",), texture_contrast=(0.3, 0.3), rgb_noise=0.0)


@pytest.fixture(scope="module")
def env():
    e = TaskEnv("put_block", WorldConfig(image_size=96, cameras=("front",), clutter=5))
    e.reset(1_000_003)
    yield e
    e.close()


def _arrays(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    keys = ("geom_rgba", "geom_size", "body_pos", "body_quat", "cam_pos", "cam_quat", "light_dir", "light_diffuse")
    return {k: getattr(m, k).copy() for k in keys}


def test_texture_patterns():
    x, y = np.meshgrid(np.linspace(-0.5, 0.5, 101), np.linspace(-0.5, 0.5, 101))
    checker = TextureDraw("checker", scale=0.1, angle=0.0, contrast=0.3, seed=0)
    t = texture_value(checker, x, y)
    assert set(np.unique(t)) == {0.0, 1.0}
    assert texture_value(checker, np.array([0.05]), np.array([0.05]))[0] != \
        texture_value(checker, np.array([0.15]), np.array([0.05]))[0]  # neighbouring squares differ
    for pattern in ("wood", "tiles", "speckle", "stripes", "marble"):
        v = texture_value(TextureDraw(pattern, 0.08, 0.7, 0.2, seed=3), x, y)
        assert v.shape == x.shape and 0.0 <= v.min() < v.max() <= 1.0, pattern
        again = texture_value(TextureDraw(pattern, 0.08, 0.7, 0.2, seed=3), x, y)
        assert np.array_equal(v, again)  # a draw fixes its pattern
    assert np.all(texture_value(TextureDraw("plain", 0.1, 0.0, 0.3, 0), x, y) == 0.5)


def test_floor_rays_meet_the_plane_where_depth_puts_them(env):
    """The floor's lookup (ray-plane intersection) agrees with the table's (depth) on the table top (z = 0)."""
    frame = env.world.render("front", segmentation=True)
    table = [i for i, n in frame.id_to_name.items() if n == "table"]
    vv, uu = np.nonzero(np.isin(frame.segmentation, table) & np.isfinite(frame.depth))
    pts = deproject(np.stack([uu, vv], 1).astype(float), frame.depth[vv, uu].astype(float), frame.K,
                    frame.T_world_camera)
    top = np.abs(pts[:, 2]) < 1e-3  # the top face, not the front edge
    assert top.sum() > 500
    xy, hit = plane_points(uu[top], vv[top], frame.K, frame.T_world_camera, 0.0)
    assert hit.all() and np.abs(xy - pts[top, :2]).max() < 2e-3


def test_textures_scale_the_surfaces_only(env):
    w = env.world
    untextured = dataclasses.replace(CHECKER, table_textures=(), floor_textures=())
    with randomized_appearance(w, untextured, np.random.default_rng(5)) as flat:
        plain = w.render("front", segmentation=True)
        assert flat.table_texture is None and np.array_equal(flat.finish(plain), plain.rgb)
    with randomized_appearance(w, CHECKER, np.random.default_rng(5)) as look:
        frame = w.render("front", segmentation=True)
        rgb = look.finish(frame)
    assert look.table_texture.pattern == "checker" and look.floor_texture.pattern == "checker"
    assert np.array_equal(frame.rgb, plain.rgb)  # same draws: the texture is all that differs
    seg = frame.segmentation
    objects = np.isin(seg, [i for i, n in frame.id_to_name.items() if n not in ("table",)])
    assert np.array_equal(rgb[objects], frame.rgb[objects])  # objects and robot untouched
    table = np.isin(seg, [i for i, n in frame.id_to_name.items() if n == "table"]) & (frame.rgb.max(-1) > 20)
    ratio = rgb[table].astype(float).mean(-1) / frame.rgb[table].astype(float).mean(-1)
    assert (ratio < 0.8).mean() > 0.2 and (ratio > 1.2).mean() > 0.2  # dark and light squares, 1 -+ 0.3
    floor = (seg < 0) & (frame.rgb.max(-1) > 20)
    assert floor.any() and np.abs(rgb[floor].astype(int) - frame.rgb[floor].astype(int)).max() > 10
    with pytest.raises(ConfigError):
        look.textured(dataclasses.replace(frame, segmentation=None))


def test_clutter_stands_apart_in_view_and_is_parked_again(env):
    w = env.world
    before = _arrays(w.model)
    counts = []
    for seed in range(6):
        with randomized_appearance(w, HELDOUT_TEXTURED_APPEARANCE, np.random.default_rng(seed),
                                   cameras=("front",)) as look:
            frame = w.render("front", segmentation=True)
            lo, hi = HELDOUT_TEXTURED_APPEARANCE.clutter
            assert lo <= len(look.clutter) + look.clutter_skipped <= hi
            counts.append(len(look.clutter))
            task_geoms = [g for g in range(w.model.ngeom)
                          if w.geom_entity[g] in (w.entity_ids["block"], w.entity_ids["target"])]
            for c in look.clutter:
                assert c.shape in HELDOUT_TEXTURED_APPEARANCE.clutter_shapes
                assert frame.mask(c.entity).sum() > 0  # in view
                g = int(np.flatnonzero(w.geom_entity == w.entity_ids[c.entity])[0])
                assert abs(w.data.geom_xpos[g, 2] - c.pos[2]) < 1e-9 and c.pos[2] > 0  # on the table top
                for t in task_geoms:
                    gap = np.linalg.norm(w.data.geom_xpos[t, :2] - np.asarray(c.pos[:2]))
                    assert gap > w.model.geom_rbound[t] + c.radius + CLUTTER_CLEARANCE  # apart from task objects
                    assert np.linalg.norm(w.model.geom_rgba[t, :3] - np.asarray(c.rgb)) >= CLUTTER_COLOR_GAP
        after = _arrays(w.model)
        assert all(np.array_equal(before[k], after[k]) for k in before)
    assert sum(counts) >= 12  # most draws found room
    mujoco.mj_forward(w.model, w.data)
    parked = [w.data.xpos[w.model.body(f"obj/clutter {k}/0").id] for k in range(5 * len(CLUTTER_SHAPES))]
    assert np.allclose(np.asarray(parked)[:, 2], CLUTTER_PARK[2])


def test_clutter_needs_a_world_built_with_it():
    e = TaskEnv("put_block", WorldConfig(image_size=64, cameras=("front",)))
    try:
        e.reset(0)
        with pytest.raises(ConfigError, match="clutter"), randomized_appearance(
                e.world, HELDOUT_TEXTURED_APPEARANCE, np.random.default_rng(0)):
            pass
    finally:
        e.close()
    with pytest.raises(ConfigError):
        WorldConfig(clutter=-1)


@pytest.mark.parametrize("bad", [{"table_textures": ("velvet",)}, {"clutter_shapes": ("torus",)},
                                 {"clutter_shapes": ()}, {"clutter": (3, 1)}, {"texture_contrast": (0.2, 1.5)},
                                 {"clutter_half_m": (0.01, 0.2)}])
def test_bad_appearance_configs(bad):
    with pytest.raises(ConfigError):
        dataclasses.replace(TRAIN_TEXTURED_APPEARANCE, **bad)


def test_textured_presets_hold_out_their_patterns():
    assert TRAIN_TEXTURED_APPEARANCE.textured and HELDOUT_TEXTURED_APPEARANCE.textured
    assert not set(TRAIN_TEXTURED_APPEARANCE.table_textures) & set(HELDOUT_TEXTURED_APPEARANCE.table_textures)
    assert not set(TRAIN_TEXTURED_APPEARANCE.floor_textures) & set(HELDOUT_TEXTURED_APPEARANCE.floor_textures)
    assert set(HELDOUT_TEXTURED_APPEARANCE.clutter_shapes) - set(TRAIN_TEXTURED_APPEARANCE.clutter_shapes)
    assert not TRAIN_APPEARANCE.textured and TRAIN_APPEARANCE.clutter == (0, 0)


def test_textured_look_in_the_generated_dataset(tmp_path):
    dirs = build_pointing_dataset(tmp_path, scenes_per_task=2, image_size=64, version="v0", progress=False,
                                  tasks=["put_block"], splits=["train", "test_clutter"], look="textured")
    index = json.loads((tmp_path / "index.json").read_text())
    assert index["look"] == "textured"
    tags = {name: {s.tags["appearance"] for s in read_dataset(d)} for name, d in dirs.items()}
    assert tags == {"train": {"train_textured"}, "test_clutter": {"heldout_textured"}}
    stats = index["splits"]["test_clutter"]["stats"]
    assert stats["scenes"] == 2 and stats["task"] >= 1
    targets = {t for d in dirs.values() for s in read_dataset(d) for t in s.targets}
    assert targets and not [t for t in targets if t.startswith("clutter")]
    with pytest.raises(ConfigError):
        build_pointing_dataset(tmp_path / "x", scenes_per_task=1, image_size=64, version="v0", progress=False,
                               tasks=["put_block"], look="velvet")
