"""The lite pointer: checkpoints refuse what they do not know, a short training run on generated scenes learns
(far above the chance floor), resumes where it stopped, and the pointer answers in HiWE's format or raises a typed
error for an instruction that names nothing it knows."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hiwe.errors import ConfigError, PointingError  # noqa: E402
from hiwe.perception.lite.model import LiteNetConfig, LitePointNet  # noqa: E402
from hiwe.perception.lite.pointer import LitePointer, load_checkpoint, refer_expression, save_checkpoint  # noqa: E402
from hiwe.perception.lite.train import TrainPointerConfig, train_pointer  # noqa: E402

TASKS = ("pick_and_lift", "put_block", "open_jar")
SIZE = 64


def test_checkpoints_round_trip_and_refuse_unknown_formats(tmp_path):
    torch.manual_seed(0)
    net = LitePointNet(["block", "target"], LiteNetConfig(image_size=SIZE, width=8, text_buckets=256)).eval()
    path = save_checkpoint(tmp_path / "p.pt", net, made_by={"command": "test"})
    again, meta = load_checkpoint(path)
    x = torch.rand(1, 3, SIZE, SIZE)
    with torch.no_grad():
        a = net.heatmaps(net.encode_image(x), ["slide the block"], ["block"])
        b = again.heatmaps(again.encode_image(x), ["slide the block"], ["block"])
    assert torch.allclose(a, b) and meta["made_by"]["command"] == "test" and again.vocab == ["block", "target"]
    blob = torch.load(path, weights_only=False)
    torch.save(blob | {"format_version": 99}, tmp_path / "future.pt")
    with pytest.raises(ConfigError, match="format version 99"):
        load_checkpoint(tmp_path / "future.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="not a lite pointer checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(ConfigError, match="does not exist"):
        LitePointer(tmp_path / "missing.pt")


def test_refer_questions_name_their_expression():
    assert refer_expression("Point at the lime block.") == "the lime block"
    assert refer_expression("slide the block to target") is None


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from hiwe.perception.lite.data import generate_pointing
    from hiwe.perception.lite.samples import write_dataset

    root = tmp_path_factory.mktemp("pointing")
    write_dataset(root / "train", generate_pointing(TASKS, split="train", scenes=40, image_size=SIZE),
                  version="test")
    write_dataset(root / "test_seeds", generate_pointing(TASKS, split="test", scenes=8, image_size=SIZE),
                  version="test")
    cfg = TrainPointerConfig(data=str(root), output_dir=str(root / "run"), steps=400, batch=16, image_size=SIZE,
                             width=16, val_every=200, val_samples=200, progress=False, lr=3e-3)
    report = train_pointer(cfg, command="test")
    return root, cfg, report


def _chance_floor(root) -> float:
    """Expected point accuracy of points dropped uniformly on the image: the mean fraction covered by a target."""
    from hiwe.perception.lite.samples import read_dataset

    fractions = [float(np.mean(m)) for s in read_dataset(root / "test_seeds") for m in s.targets.values()]
    return float(np.mean(fractions))


def test_a_short_training_run_learns_far_above_chance(trained):
    root, cfg, report = trained
    test = report["splits"]["test_seeds"]
    floor = _chance_floor(root)
    assert floor < 0.1
    assert test["point_accuracy"] >= 0.5, (test, floor)  # unseen seeds; measured 0.7+ on this machine
    assert test["relevance_accuracy"] >= 0.9, test
    for name in ("pointer.pt", "last.pt", "loss.png", "report.json", "report.md", "history.jsonl"):
        assert (root / "run" / name).is_file(), name
    assert json.loads((root / "run" / "report.json").read_text())["steps"] == cfg.steps


def test_training_resumes_from_its_last_checkpoint(trained):
    from dataclasses import replace

    root, cfg, _ = trained
    report = train_pointer(replace(cfg, steps=cfg.steps + 20, val_every=10), command="test")
    history = [json.loads(line) for line in (root / "run" / "history.jsonl").read_text().splitlines()]
    steps = [h["step"] for h in history if "loss" in h]
    assert steps == sorted(steps) and len(steps) == len(set(steps)) and steps[-1] == cfg.steps + 20
    assert report["steps"] == cfg.steps + 20


def test_the_trained_pointer_answers_in_hiwes_format_and_refuses_unknown_instructions(trained):
    from hiwe.env import TaskEnv
    from hiwe.sim.world import WorldConfig

    root, _, _ = trained
    pointer = LitePointer(root / "run" / "pointer.pt", n_points=4)
    env = TaskEnv("put_block", WorldConfig(image_size=SIZE, cameras=("front",)))
    try:
        instruction = env.reset(1_000_123)
        frame = env.world.render("front", segmentation=False)
    finally:
        env.close()
    out = pointer.point(frame, instruction)
    assert set(out.points) <= set(pointer.net.vocab) and out.points
    assert all(len(p) >= 3 for p in out.points.values()) and out.raw_text.startswith("{")
    with pytest.raises(PointingError, match="names nothing it knows"):
        pointer.point(frame, "recite a poem about the weather")
