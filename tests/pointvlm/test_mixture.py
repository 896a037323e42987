"""Mixture builds: per-source counts as the recipe says (counts, weights within rounding, upsampling, all),
shards whose hashes the manifest checks, a reproducible draw, the named recipes (the paper's and Table 3's five
ablations), and typed errors for bad recipes."""

from __future__ import annotations

import json

import layouts
import pytest

from hiwe.errors import ConfigError
from hiwe.pointvlm.mixture import ABLATIONS, build_mixture, load_recipe, parse_recipe, read_mixture


@pytest.fixture()
def sources(tmp_path):
    return {"robopoint": layouts.robopoint(tmp_path / "rp"), "coco": layouts.coco(tmp_path / "coco"),
            "llava": layouts.llava(tmp_path / "llava"), "hiwe": layouts.hiwe_split(tmp_path / "hiwe", n=12),
            "tdiuc": layouts.tdiuc(tmp_path / "tdiuc")}


def _recipe(sources, **counts):
    return {"name": "t", "seed": 3, "total": 40, "shard_size": 7, "target": {"family": "qwen2_vl"}, "sources": [
        {"name": "pixel", "reader": "robopoint", "path": str(sources["robopoint"]), **counts.get("pixel", {"count": 5}),
         "options": {"image_root": str(sources["robopoint"].parent / "images")}},
        {"name": "lvis", "reader": "coco", "path": str(sources["coco"]), **counts.get("lvis", {"count": "all"}),
         "options": {"image_root": str(sources["coco"].parent / "images")}},
        {"name": "vqa", "reader": "llava", "path": str(sources["llava"]), **counts.get("vqa", {"weight": 1.0})},
        {"name": "sim", "reader": "hiwe", "path": str(sources["hiwe"]), **counts.get("sim", {"weight": 3.0})}]}


def test_counts_follow_the_recipe_and_shards_verify(sources, tmp_path):
    recipe = parse_recipe(_recipe(sources))
    # the weighted share 40 - 5 (explicit) = 35, 1 : 3 -> 8.75, 26.25 rounded; "all" is outside the total
    assert recipe.counts() == {"pixel": 5, "lvis": None, "vqa": 9, "sim": 26}
    manifest = build_mixture(recipe, tmp_path / "mix")
    s = manifest["sources"]
    assert s["pixel"]["available"] == 2 and s["pixel"]["written"] == 5 and s["pixel"]["upsampled"] == 3
    assert s["lvis"]["written"] == 2 and s["lvis"]["upsampled"] == 0
    assert s["vqa"]["written"] == 9 and s["sim"]["written"] == 26 and s["sim"]["available"] == 12
    assert s["pixel"]["report"]["counts"]["missing image"] == 1  # the reader's skips reach the manifest
    records, again = read_mixture(tmp_path / "mix")
    assert len(records) == manifest["total"] == 42 and again == json.loads((tmp_path / "mix/manifest.json").read_text())
    assert [sh["records"] for sh in manifest["shards"]] == [7] * 6
    by_source = {n: sum(r["source"] == n for r in records) for n in s}
    assert by_source == {n: v["written"] for n, v in s.items()}
    assert len({r["source"] for r in records[:7]}) > 1  # sources interleaved
    point = next(r for r in records if r["kind"] == "point")
    assert point["conversations"][0]["value"].startswith("<image>\nInstruction: ") and "0 to 1000" in \
        point["conversations"][0]["value"]
    # the same recipe draws the same mixture; a changed shard is caught
    build_mixture(recipe, tmp_path / "mix2")
    assert read_mixture(tmp_path / "mix2")[0] == records
    shard = tmp_path / "mix" / manifest["shards"][0]["file"]
    shard.write_text(shard.read_text().replace("sim/", "SIM/", 1))
    with pytest.raises(ConfigError, match="sha256"):
        read_mixture(tmp_path / "mix")


def test_weights_share_the_total_within_rounding(sources):
    recipe = parse_recipe(_recipe(sources, pixel={"weight": 1.0}, lvis={"weight": 1.0}, vqa={"weight": 1.0},
                                  sim={"weight": 1.0}) | {"total": 10})
    counts = recipe.counts()
    assert sum(counts.values()) == 10 and sorted(counts.values()) == [2, 2, 3, 3]


def test_named_recipes_and_ablations(tmp_path):
    paper = load_recipe("paper", str(tmp_path))
    assert [s.name for s in paper.sources] == ["pixel", "lvis", "robo", "sim", "vqa"]
    assert paper.counts()["pixel"] == 347_000 and paper.counts()["vqa"] == 667_000
    assert paper.sources[0].path == f"{tmp_path}/robopoint/robopoint_1432k.json"
    for name, dropped in ABLATIONS.items():
        r = load_recipe(name, str(tmp_path))
        assert r.name == name and [s.name for s in r.sources] == [s.name for s in paper.sources if s.name != dropped]
    assert load_recipe("mini", str(tmp_path)).sources[0].reader == "hiwe"
    with pytest.raises(ConfigError, match="no recipe"):
        load_recipe("no_such_recipe")


@pytest.mark.parametrize("change, message", [
    ({"reader": "flickr"}, "unknown reader"),
    ({"weight": 1.0}, "exactly one of count and weight"),
    ({"count": 0}, "positive integer"),
    ({"colour": "red"}, "unknown field"),
])
def test_bad_recipes_are_typed_errors(sources, change, message):
    data = _recipe(sources)
    data["sources"][0] = data["sources"][0] | change
    with pytest.raises(ConfigError, match=message):
        parse_recipe(data)


def test_a_source_with_nothing_usable_is_an_error(tmp_path):
    (tmp_path / "empty.json").write_text("[]")
    recipe = parse_recipe({"sources": [{"name": "x", "reader": "llava", "path": str(tmp_path / "empty.json"),
                                        "count": 3}]})
    with pytest.raises(ConfigError, match="no usable record"):
        build_mixture(recipe, tmp_path / "out")
