"""The lite pointer's data: samples, the conversation dataset on disk, appearance randomisation, the generator."""

import json
import re
import string
from collections import Counter

import mujoco
import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import ConfigError
from hiwe.eval.config import episode_seed
from hiwe.perception.lite import (
    HELDOUT_APPEARANCE,
    HELDOUT_INSTRUCTIONS,
    POINTING_SPLITS,
    TASK_QUESTION,
    TRAIN_APPEARANCE,
    PointingSample,
    answer_points,
    build_pointing_dataset,
    generate_pointing,
    palettes_disjoint,
    randomized_appearance,
    read_dataset,
    read_manifest,
    write_dataset,
)
from hiwe.perception.lite.data import combo_pairs
from hiwe.perception.parse import parse_object_points
from hiwe.perception.refer import _TEMPLATES, SPLIT_SEEDS, scene_seed
from hiwe.sim.world import WorldConfig
from hiwe.tasks import TASKS

TASKS_SMALL = ("put_block", "sort_mustard")
SIZE = 96


@pytest.fixture(scope="module")
def samples():
    stats = Counter()
    out = list(generate_pointing(TASKS_SMALL, split="train", scenes=2, image_size=SIZE, appearance=TRAIN_APPEARANCE,
                                 stats=stats))
    assert stats["scenes"] == 4
    return out


def _same(a: PointingSample, b: PointingSample) -> bool:
    return (np.array_equal(a.image, b.image) and a.instruction == b.instruction and list(a.targets) == list(b.targets)
            and all(np.array_equal(a.targets[k], b.targets[k]) for k in a.targets) and a.kind == b.kind
            and a.category == b.category and a.source == b.source and a.tags == b.tags)


def test_generated_samples_are_labelled(samples):
    kinds = Counter(s.kind for s in samples)
    assert kinds["task"] == 4 and kinds["refer"] > 0
    for s in samples:
        assert s.image.shape == (SIZE, SIZE, 3) and s.image.dtype == np.uint8
        assert s.tags == {"seeds": "train", "phrasing": "train", "appearance": "train", "combo": s.tags["combo"]}
        assert all(m.sum() >= 30 for m in s.targets.values())
        task = s.source.split()[0]
        if s.kind == "task":
            env_task = TASKS.make(task)
            assert s.instruction in env_task.instructions
            assert list(s.targets) == list(env_task.relevant_objects)
        else:
            assert len(s.targets) == 1 and _template_of(s.instruction, "train")


def test_generation_is_deterministic(samples):
    again = list(generate_pointing(TASKS_SMALL, split="train", scenes=2, image_size=SIZE,
                                   appearance=TRAIN_APPEARANCE))
    assert len(again) == len(samples)
    assert all(_same(a, b) for a, b in zip(samples, again))


def test_round_trip(samples, tmp_path):
    manifest_path = write_dataset(tmp_path / "ds", samples, version="t1")
    back = read_dataset(tmp_path / "ds", strict=True)
    assert len(back) == len(samples) and all(_same(a, b) for a, b in zip(samples, back))
    manifest = read_manifest(tmp_path / "ds")
    assert manifest_path.name == "manifest.json" and manifest["data_version"] == "t1"
    counts = manifest["counts"]
    assert counts["samples"] == len(samples)
    assert counts["kind"] == dict(Counter(s.kind for s in samples))
    assert counts["category"] == dict(Counter(s.category for s in samples))
    assert counts["tags"]["seeds"] == {"train": len(samples)}
    assert counts["images"] == 4  # one image per scene, shared by its samples
    lines = (tmp_path / "ds" / "data.jsonl").read_text().splitlines()
    for s, line in zip(samples, lines):
        rec = json.loads(line)
        human, gpt = rec["conversations"]
        assert human["from"] == "human" and gpt["from"] == "gpt" and human["value"].startswith("<image>\n")
        if s.kind == "task":
            assert human["value"] == "<image>\n" + TASK_QUESTION.replace("{instruction}", s.instruction)
        else:
            assert human["value"] == "<image>\n" + s.instruction
        pts = parse_object_points(gpt["value"], s.size, min_points=5)
        assert list(pts) == list(s.targets)
        for name, p in pts.items():
            uv = p.astype(int)
            assert s.targets[name][uv[:, 1], uv[:, 0]].all()
            assert len({tuple(q) for q in uv}) == 5


def test_answer_points_small_and_large_masks():
    img = np.zeros((20, 20, 3), np.uint8)
    tiny = np.zeros((20, 20), bool)
    tiny[3, 4:6] = True  # erosion would empty it: the mask itself is used
    big = np.zeros((20, 20), bool)
    big[5:18, 5:18] = True
    s = PointingSample(img, "Point at it.", {"tiny": tiny, "big": big}, "refer", "name", "unit")
    for rng in (None, np.random.default_rng(0)):
        pts = answer_points(s, n=5, rng=rng)
        assert len(pts["tiny"]) == 2 and tiny[pts["tiny"][:, 1].astype(int), pts["tiny"][:, 0].astype(int)].all()
        inner = big.copy()
        inner[:7, :], inner[16:, :], inner[:, :7], inner[:, 16:] = False, False, False, False  # eroded twice
        assert len(pts["big"]) == 5 and inner[pts["big"][:, 1].astype(int), pts["big"][:, 0].astype(int)].all()
    with pytest.raises(ConfigError, match="empty"):
        answer_points(PointingSample(img, "x", {"none": np.zeros((20, 20), bool)}, "refer", "name", "unit"))


def test_bad_records_are_skipped_or_raise(samples, tmp_path):
    root = tmp_path / "ds"
    sources = sorted({s.source for s in samples})[:2]
    picked = [s for s in samples if s.source == sources[0]][:2] + [s for s in samples if s.source == sources[1]][:3]
    write_dataset(root, picked, version="t")
    recs = [json.loads(x) for x in (root / "data.jsonl").read_text().splitlines()]
    # a scene's image is shared by its samples; remove the second scene's, then corrupt one line of the first
    victim = recs[-1]["image"]
    assert victim != recs[0]["image"]
    (root / victim).unlink()
    lines = (root / "data.jsonl").read_text().splitlines()
    lines[1] = "{not json"
    (root / "data.jsonl").write_text("\n".join(lines) + "\n")
    lost = sum(r["image"] == victim for r in recs)
    with pytest.warns(UserWarning, match="sha256 differs"), pytest.warns(UserWarning, match=rf"skipped {lost + 1} bad"):
        back = read_dataset(root)
    assert len(back) == 5 - lost - 1
    with pytest.raises(ConfigError, match="line 2"):
        read_dataset(root, strict=True)
    lines[1] = json.dumps(recs[1])  # line 2 repaired: strict stops at the missing image, naming file and line
    (root / "data.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ConfigError, match=rf"line \d+: file .*{victim.split('/')[-1]} is missing"):
        read_dataset(root, strict=True)


def test_manifest_errors(samples, tmp_path):
    with pytest.raises(ConfigError, match="no manifest.json"):
        read_dataset(tmp_path)
    root = tmp_path / "ds"
    write_dataset(root, samples[:2], version="t")
    with open(root / "data.jsonl", "a") as f:
        f.write("\n")  # every record still reads, but the file is not the one written
    with pytest.raises(ConfigError, match="sha256 differs"):
        read_dataset(root, strict=True)
    with pytest.warns(UserWarning, match="sha256 differs"):
        assert len(read_dataset(root)) == 2
    m = json.loads((root / "manifest.json").read_text())
    m["format_version"] = 99
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ConfigError, match="unknown format_version 99"):
        read_dataset(root)


def test_train_and_test_seeds_disjoint():
    train = {scene_seed("train", r, i) for r in range(3) for i in range(0, 100_000, 7)}
    test = {scene_seed("test", r, i) for r in range(3) for i in range(0, 100_000, 7)}
    assert not train & test and set(SPLIT_SEEDS) == {"train", "test"}
    # nor do they meet the evaluation's episodes (Table 1: seed groups 0 .. 49, any episode index)
    evaluation = {episode_seed(g, e) for g in range(50) for e in range(0, 10_000, 7)}
    assert not (train | test) & evaluation
    assert min(train | test) >= episode_seed(50, 0)


def test_heldout_paraphrases_differ_from_task_instructions():
    assert set(HELDOUT_INSTRUCTIONS) == set(TASKS.names())
    for name in TASKS.names():
        own = {t.lower().strip() for t in TASKS.make(name).instructions}
        held = HELDOUT_INSTRUCTIONS[name]
        assert 2 <= len(held) <= 3 and len(set(held)) == len(held), name
        assert not own & {h.lower().strip() for h in held}, name
        own_fields = {f for t in own for _, f, _, _ in string.Formatter().parse(t) if f}
        for h in held:
            assert {f for _, f, _, _ in string.Formatter().parse(h) if f} == own_fields, (name, h)


def test_heldout_phrasing():
    out = list(generate_pointing(["put_block"], split="test", scenes=1, image_size=SIZE, phrasing="heldout"))
    task = [s for s in out if s.kind == "task"]
    assert len(task) == 1 and task[0].instruction in HELDOUT_INSTRUCTIONS["put_block"]
    refer = [s for s in out if s.kind == "refer"]
    assert refer and all(s.tags["phrasing"] == "heldout" and s.tags["seeds"] == "test" for s in out)
    assert all(_template_of(s.instruction, "test") for s in refer)


def _template_of(instruction: str, phrasing: str) -> bool:
    """Whether a referring instruction was written from one of refer's ``phrasing`` templates."""
    expr = instruction.removeprefix("Point at ").removesuffix(".")
    pats = [re.escape(t).replace(re.escape("{noun}"), ".+").replace(re.escape("{color}"), "[a-z]+")
            for v in _TEMPLATES.values() for t in v[phrasing]]
    return any(re.fullmatch(p, expr) for p in pats)


def _model_arrays(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {k: getattr(m, k).copy() for k in ("geom_rgba", "mat_rgba", "light_diffuse", "light_dir", "cam_pos",
                                              "cam_quat")} | {"head": np.array(m.vis.headlight.diffuse)}


def test_appearance_changes_image_and_restores_model():
    env = TaskEnv("put_block", WorldConfig(image_size=64, cameras=("front",)))
    try:
        env.reset(3)
        w = env.world
        before = _model_arrays(w.model)
        base = w.render("front", segmentation=True)
        for cfg in (TRAIN_APPEARANCE, HELDOUT_APPEARANCE):
            with randomized_appearance(w, cfg, np.random.default_rng(1)) as look:
                frame = w.render("front", segmentation=True)
                rgb = look.noisy(frame.rgb)
                assert not np.array_equal(w.model.cam_pos, before["cam_pos"])
            assert np.abs(rgb.astype(int) - base.rgb.astype(int)).mean() > 3
            assert not np.array_equal(frame.T_world_camera, base.T_world_camera)
            after = _model_arrays(w.model)
            assert all(np.array_equal(before[k], after[k]) for k in before)
            again = w.render("front", segmentation=True)
            assert np.array_equal(again.rgb, base.rgb) and np.array_equal(again.T_world_camera, base.T_world_camera)
        with pytest.raises(RuntimeError), randomized_appearance(w, HELDOUT_APPEARANCE, np.random.default_rng(2)):
            raise RuntimeError("restored even on errors")
        assert all(np.array_equal(before[k], v) for k, v in _model_arrays(w.model).items())
        with randomized_appearance(w, None, np.random.default_rng(0)) as look:
            assert np.array_equal(look.noisy(base.rgb), base.rgb)
    finally:
        env.close()


def test_appearance_presets_disjoint():
    assert palettes_disjoint(TRAIN_APPEARANCE, HELDOUT_APPEARANCE)
    assert not palettes_disjoint(TRAIN_APPEARANCE, TRAIN_APPEARANCE)
    assert not set(TRAIN_APPEARANCE.table_rgb) & set(HELDOUT_APPEARANCE.table_rgb)
    assert not set(TRAIN_APPEARANCE.floor_rgb) & set(HELDOUT_APPEARANCE.floor_rgb)


def test_combo_exclusion(samples):
    held = {("red", "block")}  # put_block's block: its task sample and its referring samples
    kw = {"split": "test", "scenes": 2, "image_size": SIZE, "heldout_combos": held}
    every = list(generate_pointing(["put_block"], **kw))
    kept = list(generate_pointing(["put_block"], exclude_heldout_combos=True, **kw))
    dropped = Counter()
    only = list(generate_pointing(["put_block"], only_heldout_combos=True, stats=dropped, **kw))
    # the combo split drops the colour-alone expressions of held-out pairs (it asks for colour and kind together)
    assert only and kept and len(only) + len(kept) + dropped["combo_colour_alone"] == len(every)
    assert all(s.tags["combo"] == "heldout" and "block" in s.targets for s in only)
    assert all(s.tags["combo"] == "seen" and "block" not in s.targets for s in kept)
    assert combo_pairs(["block", "target"], {"block": "red", "target": "green"}, ("block", "target")) == held | {
        ("green", "target")}
    # the training default drops the default held-out combos; these tasks have none, so nothing is dropped
    assert all(s.tags["combo"] == "seen" for s in samples)
    with pytest.raises(ConfigError):
        next(generate_pointing(["put_block"], exclude_heldout_combos=True, only_heldout_combos=True))


def test_build_pointing_dataset(tmp_path):
    dirs = build_pointing_dataset(tmp_path, scenes_per_task=1, image_size=64, version="v0", progress=False,
                                  tasks=["sort_mustard"])
    assert set(dirs) == {"train", "test_seeds", "test_phrasing", "test_combo", "test_appearance", "test_clutter"}
    index = json.loads((tmp_path / "index.json").read_text())
    for name, d in dirs.items():
        got = read_dataset(d, strict=True)
        assert index["splits"][name]["counts"]["samples"] == len(got)
        assert read_manifest(d)["data_version"] == "v0"
    tags = {name: {tuple(sorted(s.tags.items())) for s in read_dataset(d)} for name, d in dirs.items()}
    assert tags["train"] == {(("appearance", "train"), ("combo", "seen"), ("phrasing", "train"), ("seeds", "train"))}
    assert tags["test_appearance"] == {(("appearance", "heldout"), ("combo", "seen"), ("phrasing", "train"),
                                        ("seeds", "test"))}
    assert tags["test_clutter"] == {(("appearance", "heldout_textured"), ("combo", "seen"), ("phrasing", "train"),
                                     ("seeds", "test"))}
    assert index["look"] == "plain"
    assert tags["test_phrasing"] == {(("appearance", "train"), ("combo", "seen"), ("phrasing", "heldout"),
                                      ("seeds", "test"))}
    assert not tags["test_combo"]  # sort_mustard shows no held-out combo: an empty, readable split
    # the shared render of the test splits gives what generating each split on its own gives
    alone = list(generate_pointing(["sort_mustard"], scenes=1, image_size=64, **POINTING_SPLITS["test_phrasing"]))
    assert all(_same(a, b) for a, b in zip(alone, read_dataset(dirs["test_phrasing"]), strict=True))


def test_train_phrasings_share_no_heldout_words():
    """The held-out templates and synonyms stay unseen: no train template is a held-out one, and none uses a
    held-out template's distinctive words or a held-out synonym (so test_phrasing measures what carries over)."""
    from hiwe.perception.refer import _SYNONYMS

    train = {t for v in _TEMPLATES.values() for t in v["train"]}
    test = {t for v in _TEMPLATES.values() for t in v["test"]}
    assert train and test and not train & test
    distinct = ("in the scene", "on the table", "that is", "coloured", "furthest", "end", "viewer", "front", "back",
                "cube", "item", "pad")
    words = train | {w for v in _SYNONYMS["train"].values() for w in v}
    for phrase in distinct:
        assert not [t for t in words if re.search(rf"\b{re.escape(phrase)}\b", t)], phrase
    assert set(_SYNONYMS["test"].values()).isdisjoint(words)


def _frame_of(objects: dict[str, tuple[int, int]]):
    """A 64 x 64 frame with one 8 x 8 square per entity at its (row, column) corner, 1 m away."""
    from hiwe.types import CameraFrame

    seg = np.full((64, 64), -1, np.int32)
    for i, (r, c) in enumerate(objects.values()):
        seg[r:r + 8, c:c + 8] = i
    return CameraFrame(name="front", rgb=np.zeros((64, 64, 3), np.uint8), depth=np.ones((64, 64), np.float32),
                       K=np.eye(3), T_world_camera=np.eye(4), segmentation=seg,
                       id_to_name=dict(enumerate(objects)))


def test_a_colour_alone_is_named_only_when_no_other_object_in_view_has_it():
    from hiwe.perception.refer import scene_samples

    frame = _frame_of({"block": (4, 4), "jar": (4, 40), "target": (40, 20)})
    colors = {"block": "lime", "jar": "lime", "target": "red"}

    def alone(split: str) -> set[str]:
        out = scene_samples(frame, colors, ["block"], split, np.random.default_rng(0), "synthetic", min_area=10)
        return {s.target for s in out if not s.names_kind}

    assert alone("train") == {"target"}  # the lime block and the lime jar share their colour
    assert alone("test") == set()  # held-out phrasings never name a colour alone
    out = scene_samples(frame, colors, ["block"], "train", np.random.default_rng(0), "synthetic", min_area=10)
    assert all(_template_of(s.instruction, "train") and s.category == "color" for s in out if not s.names_kind)


def test_clutter_is_a_competitor_never_an_answer():
    from hiwe.perception.refer import scene_samples

    frame = _frame_of({"block": (4, 30), "target": (40, 40), "clutter 0": (20, 2)})

    def expressions(clutter_color: str) -> list:
        colors = {"block": "lime", "target": "red", "clutter 0": clutter_color}
        return scene_samples(frame, colors, ["block", "target"], "train", np.random.default_rng(0), "synthetic",
                             min_area=10)

    teal, lime = expressions("teal"), expressions("lime")
    assert not [s for s in teal + lime if s.target.startswith("clutter")]
    assert "block" in {s.target for s in teal if not s.names_kind}  # "the lime one": no other lime thing
    assert "block" not in {s.target for s in lime if not s.names_kind}  # a lime clutter object makes it ambiguous
    # the clutter is the leftmost thing in view and stands apart from both: the block (the only block) is in no
    # position expression, which would need "the leftmost object" ("thing", "one") or another relation among all
    assert not [s for s in teal + lime if s.category == "position" and s.target == "block"]
    without = scene_samples(frame, {"block": "lime", "target": "red"}, ["block", "target"], "train",
                            np.random.default_rng(0), "synthetic", min_area=10)
    assert [s for s in without if s.category == "position" and s.target == "block"]  # the clutter made the change


def test_the_combo_split_asks_for_colour_and_kind_together():
    stats = Counter()
    combo = list(generate_pointing(["pick_and_lift", "put_block", "open_jar"], split="test", scenes=3, image_size=SIZE,
                                   only_heldout_combos=True, stats=stats))
    train_like = list(generate_pointing(["pick_and_lift", "put_block", "open_jar"], split="test", scenes=3,
                                        image_size=SIZE, only_heldout_combos=False, exclude_heldout_combos=False))
    assert stats["combo_colour_alone"] > 0  # there were some, and they were dropped
    alone = re.compile(r"\b(object|thing|one)\b")
    assert not [s for s in combo if s.category == "color" and alone.search(s.instruction)]
    assert [s for s in train_like if s.category == "color" and alone.search(s.instruction)]
