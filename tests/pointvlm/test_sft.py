"""``hiwe train pointvlm`` on tiny randomly initialised Qwen2-VL and Qwen2.5-VL models (the real Qwen tokenizer that
ships offline) and a generated mini-mixture: the loss falls; the vision encoder's frozen weights come out
bit-identical; LoRA trains adapters and exports a merged checkpoint the qwen pointer loads; a run stopped mid-way
resumes with the same data order and ends with the same weights; a tiny model overfits 64 samples to >= 80 % point
accuracy on them; and ``hiwe point-eval`` scores the saved model as the trainer's own evaluation does."""

from __future__ import annotations

import json

import layouts
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("peft")
pytest.importorskip("accelerate")

from safetensors.torch import load_file  # noqa: E402

from hiwe.errors import ConfigError  # noqa: E402
from hiwe.pointvlm.mixture import build_mixture, parse_recipe  # noqa: E402
from hiwe.pointvlm.sft import TrainPointVLMConfig, train_pointvlm  # noqa: E402

FAMILIES = ("qwen2_vl", "qwen2_5_vl")
#: image processor bounds of the mini-mixture: 48 px images become 56 x 56 (4 image tokens)
PIXELS = {"min_pixels": 56 * 56, "max_pixels": 56 * 56}


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    return layouts.hiwe_split(tmp_path_factory.mktemp("scenes") / "split", n=64)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from hiwe.perception.tiny import offline_tokenizer_dir, save_tiny_qwen

    try:
        offline_tokenizer_dir()
    except Exception as e:  # noqa: BLE001
        pytest.skip(str(e))
    root = tmp_path_factory.mktemp("tiny")
    return {f: save_tiny_qwen(f, root / f, max_pixels=PIXELS["max_pixels"]) for f in FAMILIES}


@pytest.fixture(scope="module")
def mixtures(split, tmp_path_factory):
    root = tmp_path_factory.mktemp("mix")
    out = {}
    for family in FAMILIES:
        recipe = parse_recipe({"name": "mini", "n_points": 5, "target": {"family": family, **PIXELS},
                               "sources": [{"name": "sim", "reader": "hiwe", "path": str(split), "count": "all"}]})
        build_mixture(recipe, root / family)
        out[family] = root / family
    return out


def _cfg(tiny, mixtures, family, out, **kw) -> TrainPointVLMConfig:
    base = dict(model=str(tiny[family]), data=str(mixtures[family]), output_dir=str(out), tuning="full", lr=1e-3,
                projector_lr=1e-3, batch=4, grad_accum=1, max_steps=8, gradient_checkpointing=False, progress=False,
                warmup=0.0, save_every=100)
    return TrainPointVLMConfig(**(base | kw))


def _weights(directory) -> dict:
    return load_file(str(directory / "model.safetensors"))


def _vision(key: str) -> bool:
    return key.startswith(("visual.", "model.visual."))


def _language(key: str) -> bool:
    return key.startswith(("model.layers.", "model.language_model.layers."))


@pytest.mark.parametrize("family", FAMILIES)
def test_training_lowers_the_loss_and_leaves_the_vision_encoder_bit_identical(tiny, mixtures, family, tmp_path):
    schedule = "constant" if family == "qwen2_vl" else "cosine"
    report = train_pointvlm(_cfg(tiny, mixtures, family, tmp_path, max_steps=10, gradient_checkpointing=True,
                                 lr=5e-3, projector_lr=5e-3, warmup=0.2, schedule=schedule))
    history = [h for h in map(json.loads, (tmp_path / "history.jsonl").read_text().splitlines()) if "loss" in h]
    losses = [h["loss"] for h in history if h["loss"] is not None]
    lrs = [h["lr"] for h in history]  # 2 warm-up steps, then constant or decaying to 0
    assert lrs[1] == pytest.approx(5e-3) and (lrs[-1] == pytest.approx(5e-3) if schedule == "constant"
                                              else lrs[-1] < 1e-3)
    # from ln(151,669) = 11.9 nats (a random model): at least 2 nats lower over 10 steps (measured: ~4-5)
    assert len(losses) == 10 and np.mean(losses[-3:]) < np.mean(losses[:3]) - 2.0, losses
    before, after = _weights(tiny[family]), _weights(tmp_path / "model")
    assert set(before) == set(after)
    vision = [k for k in before if _vision(k)]  # checkpoints keep the original layout: visual.*, model.layers.*
    frozen = [k for k in vision if ".merger." not in k]
    assert frozen and all(torch.equal(before[k], after[k]) for k in frozen)  # bit-identical
    assert any(not torch.equal(before[k], after[k]) for k in vision if ".merger." in k)  # projector trained
    assert any(not torch.equal(before[k], after[k]) for k in before if _language(k))
    assert report["finished"] and report["mixture"]["target"]["family"] == family


def test_lora_trains_adapters_and_exports_a_merged_checkpoint_the_pointer_loads(tiny, mixtures, tmp_path):
    from hiwe.perception.qwen import QwenPointer

    report = train_pointvlm(_cfg(tiny, mixtures, "qwen2_5_vl", tmp_path, tuning="lora", lora_r=8, lora_alpha=16,
                                 max_steps=4, save_adapter=True, lr=5e-3))
    assert (tmp_path / "adapter" / "adapter_config.json").is_file()
    before, after = _weights(tiny["qwen2_5_vl"]), _weights(tmp_path / "model")
    assert set(before) == set(after)  # merged: the base model's own layout, no adapter weights left
    q = [k for k in before if _language(k) and "q_proj.weight" in k]
    assert q and any(not torch.equal(before[k], after[k]) for k in q)  # the adapters' deltas merged in
    mlp = [k for k in before if _language(k) and ".mlp." in k]
    assert mlp and all(torch.equal(before[k], after[k]) for k in mlp)
    assert all(torch.equal(before[k], after[k]) for k in before if _vision(k) and ".merger." not in k)
    pointer = QwenPointer(report["model_dir"], max_new_tokens=8)
    assert pointer.family == "qwen2_5_vl" and pointer.image_processor.size["longest_edge"] == PIXELS["max_pixels"]


def test_a_stopped_run_resumes_with_the_same_data_order_and_weights(tiny, mixtures, tmp_path):
    whole = train_pointvlm(_cfg(tiny, mixtures, "qwen2_vl", tmp_path / "whole", max_steps=6, batch=8))
    first = train_pointvlm(_cfg(tiny, mixtures, "qwen2_vl", tmp_path / "legs", max_steps=6, batch=8, stop_after=4))
    assert not first["finished"] and first["steps"] == 4 and "model_dir" not in first
    second = train_pointvlm(_cfg(tiny, mixtures, "qwen2_vl", tmp_path / "legs", max_steps=6, batch=8))
    assert second["finished"] and len(second["commands"]) == 2
    order = [[(h["epoch"], h["cursor"]) for h in map(json.loads, (d / "history.jsonl").read_text().splitlines())]
             for d in (tmp_path / "whole", tmp_path / "legs")]
    assert order[0] == order[1] and order[0][-1] == (0, 48)
    a, b = _weights(tmp_path / "whole" / "model"), _weights(tmp_path / "legs" / "model")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    assert abs(whole["loss_last"] - second["loss_last"]) < 1e-4
    with pytest.raises(ConfigError, match="another run"):
        train_pointvlm(_cfg(tiny, mixtures, "qwen2_5_vl", tmp_path / "legs", max_steps=6, batch=8))


def test_a_mixture_for_another_family_is_refused(tiny, mixtures, tmp_path):
    with pytest.raises(ConfigError, match="rendered for qwen2_5_vl"):
        train_pointvlm(_cfg(tiny, mixtures, "qwen2_vl", tmp_path, data=str(mixtures["qwen2_5_vl"])))


@pytest.fixture(scope="module")
def corners(tmp_path_factory):
    """64 samples whose object kind says where it is (block, cube, brick, tile: one image corner each), red or blue:
    the answer follows from the instruction and the image together."""
    return layouts.hiwe_split(tmp_path_factory.mktemp("corners") / "split", n=64, corners=True)


#: the overfit run per family: steps, learning rate (warm-up 10 %, cosine), tiny model width
OVERFIT = {"qwen2_vl": (300, 5e-3, 64), "qwen2_5_vl": (300, 5e-3, 128)}


@pytest.mark.slow
@pytest.mark.parametrize("family", FAMILIES)
def test_the_tiny_model_overfits_64_samples_and_point_eval_scores_it_as_the_trainer_does(corners, family,
                                                                                          tmp_path):
    """The issue's check: a tiny random model trained on 64 samples points inside their objects >= 80 % of the time
    when asked them again (its own answers, generated and parsed as the qwen pointer does; measured 100 % for both
    families, Qwen2.5-VL at width 128: at 64 it reached 50 % in 300 steps, 80 % in 400). The points come from the
    image: the names the tiny models write are often another kind or colour (not scored for a one-object question).
    The saved model loads with --pointer.backend qwen unchanged, and ``hiwe point-eval`` scores it exactly as the
    trainer's evaluation does. (With the object at a random place, the 64-wide Qwen2-VL reached 17 % in 300 steps:
    placing a 12-pixel square from 4 image tokens to within its width is beyond it.)"""
    from hiwe.cli import main
    from hiwe.perception.tiny import save_tiny_qwen

    steps, lr, hidden = OVERFIT[family]
    base = save_tiny_qwen(family, tmp_path / "tiny", max_pixels=PIXELS["max_pixels"], hidden=hidden)
    recipe = parse_recipe({"name": "corners", "n_points": 5, "target": {"family": family, **PIXELS},
                           "sources": [{"name": "sim", "reader": "hiwe", "path": str(corners), "count": "all"}]})
    build_mixture(recipe, tmp_path / "mix")
    mix = {family: tmp_path / "mix"}
    report = train_pointvlm(_cfg({family: base}, mix, family, tmp_path / "run", max_steps=steps, batch=8, lr=lr,
                                 projector_lr=lr, warmup=0.1, eval_data=str(mix[family]), eval_samples=64,
                                 eval_every=10_000))
    assert report["eval"]["samples"] == 64 and report["eval"]["failed"] == 0
    assert report["eval"]["point_accuracy"] >= 0.8, report["eval"]  # from 0 (a random model's answers don't parse)
    rc = main(["point-eval", "--pointer.backend", "qwen", "--pointer.qwen.model", report["model_dir"],
               "--dataset", "pointing", "--path", str(corners), "--runs", "1", "--ceiling", "False", "--floor",
               "False", "--output_dir", str(tmp_path / "eval")])
    assert rc == 0
    result = json.loads((tmp_path / "eval" / "point_eval" / "pointing_qwen.json").read_text())
    st = next(iter(result["summary"].values()))["all"]
    assert st["samples_per_run"] == 64
    assert abs(st["mean"] / 100 - report["eval"]["point_accuracy"]) < 1e-6  # the trainer's metric is point-eval's
