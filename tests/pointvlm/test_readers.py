"""Each source reader on small files in the source's real layout, broken records included: what is kept, what is
skipped under which reason, and that points land where the source says (inside the mask they were drawn from)."""

from __future__ import annotations

import layouts  # noqa: I001 - tests/pointvlm/layouts.py (the test directory is on sys.path)
import numpy as np
import pytest

from hiwe.errors import ConfigError
from hiwe.pointvlm import readers as R
from hiwe.pointvlm.lerobot import read_lerobot
from hiwe.pointvlm.records import ReadReport, load_mask


def _read(fn, path, **kw):
    report = ReadReport()
    return list(fn(path, "src", report, **kw)), report


def test_robopoint(tmp_path):
    recs, rep = _read(R.read_robopoint, layouts.robopoint(tmp_path), image_root=str(tmp_path / "images"))
    assert [r.id for r in recs] == ["a#0", "b#0"]
    assert np.allclose(recs[0].points["object"], [[100, 50], [50, 75]])  # normalised -> pixels of 200 x 100
    assert recs[0].instruction == "Locate several points on the red cup."  # format sentence and tag cut
    assert len(recs[1].points["object"]) == 5  # a box: its centre and quarter centres
    assert rep["kept"] == 2 and rep["no point answer"] == 1 and rep["missing image"] == 1
    assert rep["corrupt image"] == 1 and rep["malformed record"] == 1


def test_coco_lvis(tmp_path):
    recs, rep = _read(R.read_coco, layouts.coco(tmp_path), image_root=str(tmp_path / "images"), n_points=4)
    by_name = {next(iter(r.points)): r for r in recs}
    assert set(by_name) == {"coffee mug", "plate"} and by_name["coffee mug"].instruction == "Point at the coffee mug."
    mug = by_name["coffee mug"].points["coffee mug"]
    plate = by_name["plate"].points["plate"]
    assert len(mug) == 4 and np.all((mug >= 2) & (mug <= 12))  # inside the polygon (LVIS image via coco_url)
    assert np.all((plate[:, 0] >= 20) & (plate[:, 0] < 30) & (plate[:, 1] >= 5) & (plate[:, 1] < 15))  # RLE
    assert rep["kept"] == 2 and rep["empty mask"] == 1 and rep["missing image"] == 1 and rep["malformed record"] == 1
    with pytest.raises(ConfigError, match="not COCO-format"):
        (tmp_path / "x.json").write_text("{}")
        list(R.read_coco(tmp_path / "x.json", "src", ReadReport()))


def test_llava_vqa(tmp_path):
    recs, rep = _read(R.read_llava, layouts.llava(tmp_path))
    assert [r.id for r in recs] == ["1", "2"] and all(r.kind == "vqa" for r in recs)
    assert recs[1].turns == [("What colour is it?", "Red."), ("Is it full?", "No.")]
    assert rep["no image"] == 1 and rep["malformed record"] == 2


def test_tdiuc(tmp_path):
    recs, rep = _read(R.read_tdiuc, layouts.tdiuc(tmp_path))
    assert [(r.turns[0]) for r in recs] == [("How many cups?", "2"),
                                            ("What is the giraffe eating?", "It does not apply to this image.")]
    assert rep["malformed record"] == 1 and rep["missing image"] == 1
    with pytest.raises(ConfigError, match="lacks"):
        list(R.read_tdiuc(tmp_path, "src", ReadReport(), split="val"))


def test_roborefit_and_where2place_keep_their_masks(tmp_path):
    recs, rep = _read(R.read_roborefit, layouts.roborefit(tmp_path / "rr"))
    assert len(recs) == 1 and recs[0].instruction == "the white box"
    mask = load_mask(recs[0].masks["the white box"])
    u, v = recs[0].points["the white box"].astype(int).T
    assert mask[v, u].all() and rep["empty mask"] == 1 and rep["missing mask"] == 1 and rep["malformed record"] == 1
    recs, rep = _read(R.read_where2place, layouts.where2place(tmp_path / "w2p"))
    assert len(recs) == 1 and recs[0].instruction == "Find a spot left of the mug." and rep["missing mask"] == 1
    u, v = recs[0].points["free space"].astype(int).T
    assert load_mask(recs[0].masks["free space"])[v, u].all()


def test_hiwe_generated_scenes(tmp_path):
    root = layouts.hiwe_split(tmp_path / "split")
    lines = (root / "data.jsonl").read_text().splitlines()
    (root / "data.jsonl").write_text("\n".join(lines[:-1] + ["{not json"]) + "\n")
    recs, rep = _read(R.read_hiwe, root, n_points=3)
    assert len(recs) == len(lines) - 1 and rep["malformed record"] == 1
    for r in recs:
        (name, pts), = r.points.items()
        assert len(pts) == 3 and load_mask(r.masks[name])[pts[:, 1].astype(int), pts[:, 0].astype(int)].all()


def test_lerobot_v3(tmp_path):
    root = layouts.lerobot(tmp_path / "lr")
    recs, rep = _read(read_lerobot, root, stride=2, points=str(root / "points.jsonl"),
                      cache_dir=str(tmp_path / "cache"))
    vqa = [r for r in recs if r.kind == "vqa"]
    pts = [r for r in recs if r.kind == "point"]
    # frames 0 and 2 of each episode, less episode 1's corrupt frame 0; plus the one good annotation
    assert [r.id for r in vqa] == ["ep000000_f000000", "ep000000_f000002", "ep000001_f000002"]
    assert vqa[0].turns == [("What task is the robot performing?", "pick up the cup")]
    assert vqa[2].turns[0][1] == "open the drawer" and vqa[0].image_size == (64, 48)
    assert len(pts) == 1 and pts[0].instruction == "Point at the cup." and pts[0].points["cup"].shape == (3, 2)
    assert rep["corrupt image"] == 1 and rep["malformed annotation"] == 1
    from PIL import Image

    assert np.asarray(Image.open(vqa[1].image)).mean() == pytest.approx(80, abs=1)  # frame 2's pixels
    with pytest.raises(ConfigError, match="not a LeRobot dataset"):
        list(read_lerobot(tmp_path, "src", ReadReport()))


def test_lerobot_video_frames(tmp_path):
    """A video feature is decoded from its mp4 at (from_timestamp + timestamp) * fps."""
    import json

    import imageio.v2 as imageio
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = layouts.lerobot(tmp_path / "lr", episodes=1, frames=3)
    info = json.loads((root / "meta" / "info.json").read_text())
    info["features"]["observation.images.front"]["dtype"] = "video"
    info["video_path"] = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    (root / "meta" / "info.json").write_text(json.dumps(info))
    video = root / "videos" / "observation.images.front" / "chunk-000" / "file-000.mp4"
    video.parent.mkdir(parents=True)
    with imageio.get_writer(str(video), fps=10, format="FFMPEG", macro_block_size=16) as w:
        for level in (0, 0, 250, 30, 120):  # 2 frames of another episode first: from_timestamp 0.2 s
            w.append_data(np.full((48, 64, 3), level, np.uint8))
    pq.write_table(pa.table({"episode_index": [0], "videos/observation.images.front/chunk_index": [0],
                             "videos/observation.images.front/file_index": [0],
                             "videos/observation.images.front/from_timestamp": [0.2],
                             "videos/observation.images.front/to_timestamp": [0.5]}),
                   root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    recs, rep = _read(read_lerobot, root, stride=1, cache_dir=str(tmp_path / "cache"))
    from PIL import Image

    levels = [float(np.asarray(Image.open(r.image)).mean()) for r in recs]
    assert len(recs) == 3 and levels == pytest.approx([250, 30, 120], abs=12), levels
