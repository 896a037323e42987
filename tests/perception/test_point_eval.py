"""The point-accuracy benchmark: the metric on hand-made masks, the generated referring set, RoboRefIt and
Where2Place directories read back, and ``hiwe point-eval``."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from hiwe.cli import main
from hiwe.errors import ConfigError, PointParseError
from hiwe.perception.benchmark import SampleScore, format_table, point_accuracy, score_sample, summarize
from hiwe.perception.datasets import read_roborefit, read_where2place
from hiwe.perception.refer import ReferringSample, generate, scene_seed
from hiwe.types import ObjectPoints2D


def test_metric_on_hand_made_masks():
    mask = np.zeros((10, 20), bool)
    mask[2:5, 3:8] = True  # rows 2..4, columns 3..7
    assert point_accuracy(np.array([[3, 2], [7, 4], [5, 3]]), mask) == 1.0
    assert point_accuracy(np.array([[3, 2], [8, 4]]), mask) == 0.5  # column 8 is outside the mask
    assert point_accuracy(np.array([[7.4, 4.4], [2.6, 1.6]]), mask) == 1.0  # nearest pixel
    assert point_accuracy(np.array([[7.6, 3.0]]), mask) == 0.0
    # Outside the image: misses (not dropped), as is a non-finite point; no points scores 0.
    assert point_accuracy(np.array([[5, 3], [-1, 3], [25, 3], [5, 10], [np.nan, 3]]), mask) == pytest.approx(0.2)
    assert point_accuracy(np.zeros((0, 2)), mask) == 0.0


class _Scripted:
    def __init__(self, points=None, error=None):
        self.points, self.error = points, error

    def point(self, frame, instruction):
        if self.error:
            raise self.error
        return ObjectPoints2D(frame.name, self.points, "scripted")


def _sample(category="c", mask=None):
    from hiwe.perception.datasets import image_frame

    mask = np.zeros((10, 10), bool) if mask is None else mask
    return ReferringSample(image_frame(np.zeros((10, 10, 3), np.uint8), mask), "x", "Point at x.", mask, "target",
                           category, "test")


def test_scores_count_every_named_object_and_failures_score_zero():
    mask = np.zeros((10, 10), bool)
    mask[0:5, 0:5] = True
    s = score_sample(_Scripted({"a": np.array([[1.0, 1.0]]), "b": np.array([[8.0, 8.0], [2.0, 2.0]])}),
                     _sample(mask=mask))
    assert s.accuracy == pytest.approx(2 / 3) and s.n_points == 3 and s.error is None
    f = score_sample(_Scripted(error=PointParseError("gibberish")), _sample(mask=mask))
    assert f.accuracy == 0.0 and f.error.startswith("PointParseError")


def test_a_question_about_several_objects_is_scored_per_named_object():
    from dataclasses import replace

    a, b = np.zeros((10, 10), bool), np.zeros((10, 10), bool)
    a[0:5, 0:5] = True
    b[5:10, 5:10] = True
    sample = replace(_sample(mask=a | b), targets={"block": a, "target": b})
    inside_a, inside_b = np.array([[1.0, 1.0], [2.0, 2.0]]), np.array([[7.0, 7.0], [8.0, 8.0]])
    assert score_sample(_Scripted({"block": inside_a, "target": inside_b}), sample).accuracy == 1.0
    # names swapped: every point is inside the union, but under the wrong name
    assert score_sample(_Scripted({"block": inside_b, "target": inside_a}), sample).accuracy == 0.0
    assert score_sample(_Scripted({"block": inside_a}), sample).accuracy == 0.5  # target missed
    invented = _Scripted({"block": inside_a, "target": inside_b, "lamp": inside_a})
    assert score_sample(invented, sample).accuracy == pytest.approx(2 / 3)  # an invented object scores 0


def test_point_eval_on_the_pointing_splits_beside_ceiling_and_floor(tmp_path):
    from hiwe.perception.cli import CHANCE_COLUMN, ORACLE_COLUMN, PointEvalConfig, point_eval
    from hiwe.perception.config import PointerConfig

    cfg = PointEvalConfig(pointer=PointerConfig(backend="oracle"), dataset="pointing", split="test_phrasing",
                          tasks=("put_block", "lamp_on"), scenes=1, runs=2, output_dir=str(tmp_path))
    result = point_eval(cfg)
    oracle, chance = result["summary"][ORACLE_COLUMN], result["summary"][CHANCE_COLUMN]
    assert oracle["task"]["mean"] == 100.0 and oracle["all"]["mean"] == 100.0
    assert chance["all"]["mean"] < 20.0 and {"task", "name", "position"} <= set(oracle)
    assert "split test_phrasing" in result["dataset"] and "runs 1 .. 2" in result["dataset"]
    from hiwe.perception.lite.data import HELDOUT_INSTRUCTIONS

    task = [s for s in result["scores"][ORACLE_COLUMN][0] if s["category"] == "task"]
    paraphrases = HELDOUT_INSTRUCTIONS["put_block"] + HELDOUT_INSTRUCTIONS["lamp_on"]
    assert len(task) == 2 and all(s["expression"] in paraphrases for s in task)  # the held-out phrasings
    with pytest.raises(ConfigError, match="--split must be test or one of"):
        point_eval(PointEvalConfig(pointer=PointerConfig(backend="oracle"), dataset="pointing", split="train"))


def test_summary_is_mean_and_sample_std_over_runs_per_category():
    def sc(cat, acc):
        return SampleScore(cat, acc, 1, None, 0.01, "", "", "")

    runs = [[sc("a", 1.0), sc("a", 0.0), sc("b", 1.0)], [sc("a", 1.0), sc("b", 0.0)], [sc("a", 0.5), sc("b", 0.5)]]
    st = summarize(runs)
    assert list(st) == ["a", "b", "all"]
    assert st["a"].mean == pytest.approx(np.mean([50, 100, 50]))
    assert st["a"].std == pytest.approx(np.std([50, 100, 50], ddof=1))
    assert st["b"].samples_per_run == 1 and st["all"].mean == pytest.approx(np.mean([200 / 3, 50, 50]))
    table = format_table({"m": st, "oracle": st}, failures_of="m")
    assert table.splitlines()[0] == "| category | samples/run | m | failed/run | oracle |"
    assert "| a | 1.3 | 66.7 ± 28.9 | 0.0 | 66.7 ± 28.9 |" in table
    assert table.splitlines()[-1] == "| all | 2.3 | 55.6 ± 9.6 | 0.0 | 55.6 ± 9.6 |"


def test_generated_set_is_deterministic_with_held_out_seeds_and_phrasings():
    a = list(generate(["put_block"], "test", run=0, scenes=2))
    b = list(generate(["put_block"], "test", run=0, scenes=2))
    assert [s.expression for s in a] == [s.expression for s in b] and len(a) >= 4
    assert all(np.array_equal(x.mask, y.mask) for x, y in zip(a, b))
    assert {s.category for s in a} == {"name", "color", "position"}
    for s in a:
        assert s.mask.any() and s.frame.mask(s.target).sum() == s.mask.sum()
        assert s.instruction == f"Point at {s.expression}."
    train = list(generate(["put_block"], "train", run=0, scenes=2))
    assert not {s.expression for s in train} & {s.expression for s in a}  # held-out phrasings
    assert "cube" in " ".join(s.expression for s in a) and "cube" not in " ".join(s.expression for s in train)
    seeds = {scene_seed("train", r, i) for r in range(3) for i in range(100)}
    assert not seeds & {scene_seed("test", r, i) for r in range(3) for i in range(100)}


def _write_png(path, array):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)


def test_a_roborefit_directory_is_read_back(tmp_path):
    # The layout of VL-Grasp's release: data/final_dataset/<split>/roborefit_<split>.json, paths relative to data/
    # with Windows backslashes; 640 x 480 images; masks as 3-channel images binarised with > 0.
    data = tmp_path / "RoboRefIt" / "data"
    rgb = np.zeros((480, 640, 3), np.uint8)
    rgb[100:200, 300:400] = (0, 0, 255)
    mask = np.zeros((480, 640, 3), np.uint8)
    mask[100:200, 300:400] = (1, 1, 1)  # a faint mask: any non-zero channel counts
    for split, n in (("testA", 2), ("testB", 1)):
        records = []
        for i in range(n):
            _write_png(data / "final_dataset" / split / "image" / f"{i:04d}.png", rgb)
            _write_png(data / "final_dataset" / split / "mask" / f"{i:04d}.png", mask)
            records.append({"num": i, "text": f"the blue box {i}", "bbox": [300, 100, 400, 200],
                            "rgb_path": f"final_dataset\\{split}\\image\\{i:04d}.png",
                            "depth_path": f"final_dataset\\{split}\\depth\\{i:04d}.png",
                            "mask_path": f"final_dataset\\{split}\\mask\\{i:04d}.png"})
        (data / "final_dataset" / split / f"roborefit_{split}.json").write_text(json.dumps(records))
    for root in (tmp_path / "RoboRefIt", data, data / "final_dataset"):
        samples = list(read_roborefit(root))
        assert [s.category for s in samples] == ["testA", "testA", "testB"]
        assert samples[0].expression == "the blue box 0" and samples[0].frame.size == (640, 480)
        assert samples[0].mask.sum() == 100 * 100 and samples[0].mask[150, 350]
        assert np.array_equal(samples[0].frame.rgb, rgb)
    assert len(list(read_roborefit(data, ["testB"]))) == 1
    with pytest.raises(ConfigError, match="split"):
        list(read_roborefit(data, ["val"]))
    with pytest.raises(ConfigError, match="no RoboRefIt split"):
        list(read_roborefit(tmp_path))


def test_a_where2place_directory_is_read_back(tmp_path):
    root = tmp_path / "where2place"
    rgb = np.full((48, 64, 3), 200, np.uint8)
    mask = np.zeros((48, 64), np.uint8)
    mask[10:20, 30:50] = 255
    lines = []
    (root / "masks").mkdir(parents=True)
    for i, cat in enumerate(["seen", "unseen"]):
        _write_png(root / "images" / f"{i:02d}.png", rgb)
        Image.fromarray(mask).save(root / "masks" / f"{i:02d}.jpg")  # RoboPoint's masks are JPEGs
        lines.append(json.dumps({"question_id": i, "image": f"{i:02d}.png", "category": cat,
                                 "text": "Please point out the free space right of the box. Your answer should be "
                                         "formatted as a list of tuples, i.e. [(x1, y1), (x2, y2), ...]."}))
    (root / "point_questions.jsonl").write_text("\n".join(lines) + "\n")
    samples = list(read_where2place(root))
    assert [s.category for s in samples] == ["seen", "unseen"]
    assert samples[0].instruction == "Please point out the free space right of the box."
    assert samples[0].mask[15, 40] and not samples[0].mask[5, 5]  # JPEG mask thresholded at half intensity
    with pytest.raises(ConfigError, match="not a Where2Place directory"):
        list(read_where2place(tmp_path))


def test_cli_point_eval_with_the_oracle_prints_its_table(tmp_path, capsys):
    rc = main(["point-eval", "--pointer.backend", "oracle", "--tasks", "pick_and_lift", "put_block", "--scenes", "2",
               "--output_dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    assert "| category | samples/run | oracle (PRIVILEGED ceiling) |" in out
    for cat in ("color", "name", "position", "all"):
        assert f"| {cat} |" in out
    assert "100.0 ± 0.0" in out and "mean ± std over 3 run(s)" in out
    saved = json.loads((tmp_path / "point_eval" / "generated_oracle.json").read_text())
    assert len(saved["scores"]["oracle (PRIVILEGED ceiling)"]) == 3
    assert saved["summary"]["oracle (PRIVILEGED ceiling)"]["all"]["mean"] == 100.0


def test_cli_point_eval_of_a_model_on_roborefit_beside_the_oracle(tmp_path, capsys, chat_server):
    """An endpoint pointer on a RoboRefIt directory: the model column, its failures, and the ceiling column."""
    data = tmp_path / "data" / "final_dataset" / "testA"
    rgb = np.zeros((48, 64, 3), np.uint8)
    mask = np.zeros((48, 64), np.uint8)
    mask[0:24, 0:32] = 255  # the top-left quarter
    _write_png(data / "image" / "0.png", rgb)
    _write_png(data / "mask" / "0.png", mask)
    (data / "roborefit_testA.json").write_text(json.dumps([{"text": "the box", "bbox": [0, 0, 32, 24],
                                                            "rgb_path": "final_dataset\\testA\\image\\0.png",
                                                            "depth_path": "", "mask_path":
                                                                "final_dataset\\testA\\mask\\0.png"}]))
    chat_server.answer = "{box: (250, 250), (750, 750), (100, 100), (1500, 100)}"  # 2 of 4 inside, 1 off-image
    rc = main(["point-eval", "--pointer.backend", "openai", "--pointer.openai.model", "scripted",
               "--pointer.openai.base_url", chat_server.url,
               "--dataset", "roborefit", "--path", str(tmp_path), "--split", "testA", "--runs", "2",
               "--output_dir", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "| testA | 1 | 50.0 ± 0.0 | 0.0 | 100.0 ± 0.0 |" in out
    assert len(chat_server.requests) == 2  # one per run


def test_cli_point_eval_bad_input_is_a_clean_error(tmp_path, capsys):
    assert main(["point-eval", "--dataset", "roborefit"]) == 2
    assert "needs --path" in capsys.readouterr().err
    assert main(["point-eval", "--dataset", "coco"]) == 2
    assert "--dataset: invalid choice 'coco'" in capsys.readouterr().err
    assert main(["point-eval", "--pointer.backend", "oracle", "--pointer.openai.model", "x"]) == 2
    assert "--pointer.openai.model is set" in capsys.readouterr().err


def test_perception_imports_stay_light():
    code = ("import sys, hiwe, hiwe.perception, hiwe.perception.qwen, hiwe.perception.openai_api, "
            "hiwe.perception.benchmark, hiwe.perception.cli; "
            "print(sorted(m for m in ('torch', 'transformers', 'openai', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
