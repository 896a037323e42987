"""Where the lite pointer's training reads its samples from: a ``hiwe-pointing`` dataset directory (its train and
test splits) or a RoboRefIt directory (real images, referring expressions only), and the off-task instructions
that ask for nothing."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.lite.samples import PointingSample

#: Instructions that name no object of the task scenes: trained to ask for nothing, so that such an instruction gets
#: a typed pointing error instead of invented points (the tests ask others).
NEGATIVE_INSTRUCTIONS = (
    "tell me a joke", "what time is it", "sing a song", "turn around and wave", "say hello to everyone",
    "how is the weather today", "count to ten", "write an email to my boss", "play some music",
    "book a table for two", "translate this sentence", "what is the capital of france", "stand still",
    "call my mother", "order a pizza", "dance for me", "set an alarm for seven", "describe your day",
    "switch to spanish", "read me the news",
)

#: splits a dataset directory may hold, in report order (``train`` is read for training only)
EVAL_SPLITS = ("test_seeds", "test_phrasing", "test_combo", "test_appearance", "test_clutter")


def from_referring(sample) -> PointingSample:
    """A referring sample (:class:`~hiwe.perception.refer.ReferringSample`, e.g. RoboRefIt's) as a ``refer``
    pointing sample: "Point at <expression>." with the expression (``:;{}()`` dropped) as its one target."""
    from hiwe.perception.lite.samples import PointingSample

    name = re.sub(r"[:;{}()]", " ", sample.expression)
    name = " ".join(name.split()) or "object"
    return PointingSample(image=np.asarray(sample.frame.rgb), instruction=f"Point at {name}.",
                          targets={name: np.asarray(sample.mask, bool)}, kind="refer", category=sample.category,
                          source=sample.source)


def roborefit_sets(path: str):
    """(train samples loader, split name -> loader, manifest-like facts, validation split) of a RoboRefIt
    directory: ``train`` for training, ``testA`` / ``testB`` (those present) for validation and the report."""
    from hiwe.perception.datasets import ROBOREFIT_SPLITS, _roborefit_root, read_roborefit

    root = _roborefit_root(Path(path).expanduser())  # ConfigError when it holds no split
    have = [s for s in ROBOREFIT_SPLITS if (root / s / f"roborefit_{s}.json").is_file()]
    if "train" not in have:
        raise ConfigError(f"{path}: RoboRefIt has no train split here ({root}/train/roborefit_train.json)")
    load = lambda split: [from_referring(r) for r in read_roborefit(path, (split,))]  # noqa: E731
    sets = {s: (lambda s=s: load(s)) for s in have if s != "train"}
    digest = hashlib.sha256((root / "train" / "roborefit_train.json").read_bytes()).hexdigest()
    return (lambda: load("train")), sets, {"data_version": "roborefit", "sha256": digest}, \
        next(iter(sets), "")


def split_dirs(data: Path) -> tuple[Path, dict[str, Path]]:
    """(the training directory, split name -> evaluation directory)."""
    if (data / "manifest.json").is_file():
        return data, {}
    train = data / "train"
    if not (train / "manifest.json").is_file():
        raise ConfigError(f"{data}: no dataset here (neither {data}/manifest.json nor {train}/manifest.json); "
                          f"make one with hiwe data pointing --output_dir {data}")
    return train, {s: data / s for s in EVAL_SPLITS if (data / s / "manifest.json").is_file()}
