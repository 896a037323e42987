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


def test_words_never_trained_on_leave_the_hashed_text_out_of_training_mode():
    from hiwe.perception.lite.model import TextEncoder, training_words

    torch.manual_seed(0)
    enc = TextEncoder(256, 16)
    enc.known = training_words(["the red block", "slide the block"])
    enc.eval()
    with torch.no_grad():
        a, b, c = enc(["the red block", "the red xyzzy block", "the red blocks"])
        assert torch.equal(a, b) and not torch.allclose(a, c)  # an unknown word adds nothing; a known change does
        alone = enc(["xyzzy"])
        enc.known = None
        assert torch.equal(alone, enc(["xyzzy"]))  # no known word, no sentence part: its own words, as before
        enc.known = training_words(["the red block", "slide the block"])
    enc.train()
    with torch.no_grad():
        a, b = enc(["the red block", "the red xyzzy block"])
    assert not torch.allclose(a, b)  # training mode reads every word
    # with the sentence embedding, a text of unknown words keeps only that (its hashed part zero)
    sent = TextEncoder(256, 16, sentence=True)
    sent.embedder = lambda: (lambda texts: torch.ones(len(texts), sent.project.in_features))
    sent.known = frozenset({"block"})
    sent.eval()
    with torch.no_grad():
        only = sent.mlp(sent.project(torch.ones(1, sent.project.in_features)))
        assert torch.allclose(sent(["xyzzy plugh"]), only) and not torch.allclose(sent(["block"]), only)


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


def test_the_trainer_records_its_words_and_shipping_recomputes_them_for_an_older_checkpoint(trained, tmp_path):
    from hiwe.perception.lite.ship import dataset_words, ship_checkpoint

    root, _, _ = trained
    net, blob = load_checkpoint(root / "run" / "pointer.pt")
    assert {"block", "jar", "tell", "joke"} <= net.text.known and "xyzzy" not in net.text.known
    assert dataset_words(blob["made_by"], net.vocab) == net.text.known
    torch.save(blob | {"words": None}, tmp_path / "old.pt")  # as checkpoints made before the words were recorded
    assert load_checkpoint(tmp_path / "old.pt")[0].text.known is None
    made = ship_checkpoint(tmp_path / "old.pt", tmp_path / "shipped.pt")
    assert load_checkpoint(tmp_path / "shipped.pt")[0].text.known == net.text.known and "recomputed" in made["words"]
    assert dataset_words(blob["made_by"] | {"data_sha256": "0" * 64}, net.vocab) is None  # not the data it saw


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


# --- the shipped checkpoint (src/hiwe/perception/lite/weights/lite_pointer.pt) --------------------------------------


@pytest.fixture(scope="module")
def shipped():
    from hiwe.perception.lite.pointer import SHIPPED

    return LitePointer(n_points=5), SHIPPED


def test_the_shipped_checkpoint_reproduces_its_recorded_accuracy(shipped):
    from hiwe.perception.lite.ship import CHECK_SAMPLE, check_accuracy

    pointer, path = shipped
    made = pointer.meta["made_by"]
    assert path.stat().st_size <= 25 * 2**20
    assert made["command"].startswith("hiwe train pointer") and made["data_version"] and made["data_sha256"]
    check = made["check"]
    assert {k: check[k] for k in CHECK_SAMPLE} == CHECK_SAMPLE
    got = check_accuracy(pointer.net)
    assert not pointer.net.training  # scoring leaves the pointer's network in eval mode
    assert got["samples"] == check["samples"] >= 50
    assert got["point_accuracy"] == pytest.approx(check["point_accuracy"], abs=0.01)
    assert got["point_accuracy"] >= 0.9  # unseen scenes, every task
    known = pointer.net.text.known
    assert known and {"block", "leftmost", "farthest"} <= known and not {"cube", "furthest", "viewer"} & known


def _scene(task: str, seed: int):
    from hiwe.env import TaskEnv
    from hiwe.sim.world import WorldConfig

    env = TaskEnv(task, WorldConfig(image_size=256, cameras=("front",)))
    try:
        instruction = env.reset(seed)
        return env.world.render("front", segmentation=True), instruction, env.task.relevant_objects
    finally:
        env.close()


def test_the_shipped_pointer_names_the_task_objects_with_points_inside_them(shipped):
    pointer, _ = shipped
    for task, seed in (("put_block", 1_000_777), ("open_jar", 1_000_778), ("take_umbrella", 1_000_779)):
        frame, instruction, relevant = _scene(task, seed)
        out = pointer.point(frame, instruction)
        assert set(out.points) == set(relevant), (task, instruction, out.raw_text)
        for name, pts in out.points.items():
            mask = frame.mask(name)
            inside = mask[np.rint(pts[:, 1]).astype(int), np.rint(pts[:, 0]).astype(int)]
            assert len(pts) >= 3 and inside.mean() >= 0.6, (task, name, out.raw_text)


def test_an_instruction_about_objects_not_in_the_scene_is_a_typed_error(shipped):
    """Every other task's instruction whose objects put_block never names, asked in a put_block scene: most are
    refused with a typed error. Not all: the shipped pointer answers about a quarter of such questions with points
    (BENCHMARKS.md `lite`, 26.2 % over 5 scenes per task); here 4 of 12 (the jar, the red block and cup, the
    umbrella), so the test asks for at least half."""
    from hiwe.env import TaskEnv
    from hiwe.sim.world import WorldConfig
    from hiwe.tasks import TASKS

    pointer, _ = shipped
    frame, _, own = _scene("put_block", 1_000_780)  # a block and a target
    questions = []
    for task in TASKS.names():
        env = TaskEnv(task, WorldConfig(image_size=32, cameras=("front",)))
        try:
            instruction = env.reset(1_000_790)
            if task != "put_block" and not set(env.task.relevant_objects) & set(own):
                questions.append(instruction)
        finally:
            env.close()
    refused = 0
    for instruction in questions:
        try:
            pointer.point(frame, instruction)
        except PointingError as e:
            assert "in view" in str(e), e
            refused += 1
    assert len(questions) == 12 and refused >= 6, (refused, len(questions))
    with pytest.raises(PointingError, match="names nothing it knows"):
        pointer.point(frame, "what is the capital of spain")


def test_the_lite_pointer_is_the_default_and_refuses_other_suites():
    from hiwe.perception.config import PointerConfig

    assert PointerConfig().backend == "lite"
    PointerConfig().check_suite("hiwe")
    with pytest.raises(ConfigError, match="--pointer.backend oracle"):
        PointerConfig().check_suite("robosuite")
    PointerConfig(backend="oracle").check_suite("robosuite")


def _write_roborefit(root, split: str, n: int, rng) -> None:
    """A RoboRefIt-layout split of n 64 x 64 images, each with a red and a blue square; one expression per image."""
    from PIL import Image

    base = root / "final_dataset" / split
    (base / "image").mkdir(parents=True)
    (base / "mask").mkdir()
    records = []
    for i in range(n):
        rgb = np.full((64, 64, 3), 90, np.uint8)
        masks = {}
        for color, value in (("red", (220, 30, 30)), ("blue", (30, 30, 220))):
            while True:
                y, x = rng.integers(0, 48, 2)
                m = np.zeros((64, 64), bool)
                m[y:y + 14, x:x + 14] = True
                if not any((m & o).any() for o in masks.values()):
                    break
            masks[color] = m
            rgb[m] = value
        color = ("red", "blue")[i % 2]
        Image.fromarray(rgb).save(base / "image" / f"{i}.png")
        Image.fromarray(masks[color].astype(np.uint8) * 255).save(base / "mask" / f"{i}.png")
        records.append({"text": f"the {color} box", "rgb_path": f"final_dataset\\{split}\\image\\{i}.png",
                        "mask_path": f"final_dataset\\{split}\\mask\\{i}.png", "depth_path": ""})
    (base / f"roborefit_{split}.json").write_text(json.dumps(records))


def test_the_same_command_trains_on_a_roborefit_directory(tmp_path):
    from hiwe.perception.datasets import image_frame

    rng = np.random.default_rng(0)
    _write_roborefit(tmp_path / "rr", "train", 80, rng)
    _write_roborefit(tmp_path / "rr", "testA", 20, rng)
    cfg = TrainPointerConfig(data=str(tmp_path / "rr"), data_format="roborefit", output_dir=str(tmp_path / "run"),
                             steps=200, batch=16, image_size=64, width=8, val_every=100, progress=False, lr=3e-3)
    report = train_pointer(cfg, command="test")
    assert set(report["splits"]) == {"validation", "testA"} and report["vocab"] == []
    assert report["splits"]["testA"]["point_accuracy"] >= 0.6, report["splits"]  # chance: 196 / 4096 = 0.05
    pointer = LitePointer(tmp_path / "run" / "pointer.pt", n_points=3)
    rgb = np.full((64, 64, 3), 90, np.uint8)
    rgb[5:19, 40:54] = (220, 30, 30)
    rgb[40:54, 8:22] = (30, 30, 220)
    out = pointer.point(image_frame(rgb, np.zeros((64, 64), bool)), "the blue box")  # no task vocabulary
    (name, pts), = out.points.items()
    assert name == "the blue box" and np.all((pts[:, 1] >= 38) & (pts[:, 1] <= 55) & (pts[:, 0] <= 23)), pts
