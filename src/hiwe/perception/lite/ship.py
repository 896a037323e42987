"""Shipping a trained lite pointer: the fixed check sample its accuracy is recorded on (and the tests re-score), and
the copy of a checkpoint into the package (``benchmarks/ship_lite_pointer.py``)."""

from __future__ import annotations

import json
from pathlib import Path

#: The fixed sample a shipped checkpoint records its accuracy on, and the tests score it on again: one scene per
#: task of the ``test_seeds`` split at test-seed run 9 (never a training, validation or ``hiwe point-eval`` run),
#: rendered at 256 x 256.
CHECK_SAMPLE = {"split": "test_seeds", "run": 9, "scenes": 1, "image_size": 256}


def check_samples(spec: dict | None = None) -> list:
    """The samples of ``spec`` (default :data:`CHECK_SAMPLE`), generated (deterministic)."""
    from hiwe.perception.lite.data import POINTING_SPLITS, generate_pointing

    spec = dict(CHECK_SAMPLE if spec is None else spec)
    return list(generate_pointing(None, scenes=spec["scenes"], run=spec["run"], image_size=spec["image_size"],
                                  **POINTING_SPLITS[spec["split"]]))


def check_accuracy(net, spec: dict | None = None, n_points: int = 5) -> dict:
    """:func:`hiwe.perception.lite.train.evaluate`'s scores of ``net`` on the samples of ``spec`` (default
    :data:`CHECK_SAMPLE`)."""
    from hiwe.perception.lite.train import _items, evaluate

    items = _items(check_samples(spec), net.config.image_size, net.config.stride)
    return evaluate(net, items, n_points)


def dataset_words(made_by: dict, vocab: list[str]) -> frozenset[str] | None:
    """The known words (:attr:`hiwe.perception.lite.model.TextEncoder.known`) of a checkpoint trained before the
    trainer recorded them, recomputed as the trainer would have: the instructions of its training split as it read
    them (``made_by``'s data directory, less ``--exclude_tasks``, up to ``--max_samples``), its vocabulary and the
    off-task instructions. None when that split is not here, is not the one trained on (sha256), or is RoboRefIt."""
    from hiwe.perception.lite.model import training_words
    from hiwe.perception.lite.samples import read_manifest
    from hiwe.perception.lite.sources import NEGATIVE_INSTRUCTIONS

    config = made_by.get("config", {})
    train = Path(made_by.get("data", "")) / "train"
    if config.get("data_format", "hiwe") != "hiwe" or not (train / "data.jsonl").is_file():
        return None
    if read_manifest(train).get("sha256") != made_by.get("data_sha256"):
        return None
    rows = [json.loads(x) for x in (train / "data.jsonl").read_text().splitlines() if x.strip()]
    texts = [r["instruction"] for r in rows if r["source"].split(" ", 1)[0] not in config.get("exclude_tasks", [])]
    texts = texts[: config.get("max_samples") or None]
    return training_words(texts + list(vocab) + list(NEGATIVE_INSTRUCTIONS))


def ship_checkpoint(src: str | Path, dst: str | Path | None = None) -> dict:
    """Copy the trained checkpoint ``src`` to ``dst`` (default: the package's
    :data:`~hiwe.perception.lite.pointer.SHIPPED`), recording in its ``made_by`` the accuracy on
    :data:`CHECK_SAMPLE` (``check``) and the training report (``report``: ``src``'s directory's ``report.json``,
    when there); writes the same ``made_by`` beside it as JSON (``lite_pointer.json``). Returns that ``made_by``."""
    from hiwe.perception.lite.pointer import SHIPPED, load_checkpoint, save_checkpoint

    dst = Path(dst) if dst is not None else SHIPPED
    net, blob = load_checkpoint(src)
    made_by = dict(blob["made_by"])
    report = Path(src).parent / "report.json"
    if report.is_file():
        made_by["report"] = {k: v for k, v in json.loads(report.read_text()).items() if k != "made_by"}
    if net.text.known is None:
        words = dataset_words(made_by, net.vocab)
        if words is not None:
            net.text.known = words
            made_by["words"] = f"recomputed at shipping from {made_by['data']}/train (sha256 {made_by['data_sha256']})"
    made_by["check"] = {**CHECK_SAMPLE, **check_accuracy(net)}
    save_checkpoint(dst, net, made_by=made_by)
    dst.with_suffix(".json").write_text(json.dumps(made_by, indent=2, default=str) + "\n")
    return made_by
