"""Rendering a record for a model family: answers in the family's coordinates that read back to the same pixels,
the human turn is exactly the qwen pointer's prompt, and a broken record is a typed error."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.errors import ConfigError
from hiwe.perception.formats import parse_answer
from hiwe.perception.vlm import VLMPointer, smart_resize
from hiwe.pointvlm.records import Record, Target, from_pixels, load_mask, render


def _record(size=(640, 480)) -> Record:
    pts = np.array([[10.0, 20.0], [320.0, 240.0], [639.0, 479.0]])
    return Record(id="r1", source="lvis", image="/x/img.png", image_size=size, instruction="Point at the mug.",
                  points={"coffee mug": pts, "saucer": pts[:2] + 5})


@pytest.mark.parametrize("family", ["qwen2_vl", "qwen3_vl", "qwen2_5_vl"])
def test_answers_read_back_to_the_same_pixels(family):
    rec = _record()
    target = Target(family=family, max_pixels=256 * 256)
    out = render(rec, target)
    coords = target.coords(rec.image_size)
    answer = out["conversations"][1]["value"]
    parsed = parse_answer(answer, rec.image_size, "hiwe", coords=coords).points
    assert set(parsed) == {"coffee mug", "saucer"}
    # one unit of the model's coordinates, in original pixels: 0.64 px (0-1000 of 640) or 640 / resized width
    unit = rec.image_size[0] / (1000 if family != "qwen2_5_vl" else coords.size[0])
    for name, pts in rec.points.items():
        assert np.abs(parsed[name] - pts).max() <= unit + 1e-6, (name, parsed[name], pts)
    if family == "qwen2_5_vl":
        h, w = smart_resize(480, 640, factor=28, min_pixels=target.min_pixels, max_pixels=target.max_pixels)
        assert coords.size == (w, h) and w * h <= 256 * 256 and w % 28 == 0
        assert max(int(v) for v in answer.replace("(", ",").replace(")", ",").split(",") if v.strip().isdigit()) < w
    else:
        assert "(998, 998)" in answer  # the far corner (639, 479) of 640 x 480 in 0-1000


def test_the_human_turn_is_the_qwen_pointers_prompt():
    rec = _record()
    for family in ("qwen2_vl", "qwen2_5_vl"):
        target = Target(family=family)
        out = render(rec, target)
        expected = VLMPointer(n_points=2).build_prompt(rec.instruction, target.coords(rec.image_size), rec.image_size)
        assert out["conversations"][0]["value"] == "<image>\n" + expected
        assert out["instruction"] == rec.instruction and out["points"]["saucer"][0] == [15.0, 25.0]


def test_vqa_turns_verbatim_and_broken_records_are_typed_errors():
    vqa = Record(id="q", source="vqa", image="/x.png", image_size=(10, 10), kind="vqa",
                 turns=[("What colour is the cup?", "red"), ("And the plate?", "white")])
    conv = render(vqa, Target())["conversations"]
    assert [c["from"] for c in conv] == ["human", "gpt", "human", "gpt"]
    assert conv[0]["value"] == "<image>\nWhat colour is the cup?" and conv[2]["value"] == "And the plate?"
    with pytest.raises(ConfigError, match="no points"):
        render(Record(id="e", source="s", image="/x.png", image_size=(10, 10)), Target())
    with pytest.raises(ConfigError, match="no turns"):
        render(Record(id="e", source="s", image="/x.png", image_size=(10, 10), kind="vqa"), Target())
    with pytest.raises(ConfigError, match="unknown model family"):
        Target(family="llava")


def test_pixels_convert_and_clip_to_the_coordinate_range():
    from hiwe.perception.formats import CoordFrame

    px = np.array([[0.0, 0.0], [99.0, 49.0], [150.0, 80.0]])
    assert from_pixels(px, CoordFrame("norm1000"), (100, 50)).tolist() == [[0, 0], [990, 980], [1000, 1000]]
    assert from_pixels(px, CoordFrame("pixel", (56, 28)), (100, 50)).tolist() == [[0, 0], [55, 27], [55, 27]]


def test_mask_specs_load(tmp_path):
    from PIL import Image

    m = np.zeros((4, 6), bool)
    m[1:3, 2:5] = True
    np.savez(tmp_path / "m.npz", **{"box lid": m})
    Image.fromarray((m * 200).astype(np.uint8)).save(tmp_path / "m.png")
    assert np.array_equal(load_mask(f"{tmp_path}/m.npz:box lid"), m)
    assert np.array_equal(load_mask(f"{tmp_path}/m.png@127.5"), m)
