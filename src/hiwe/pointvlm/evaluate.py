"""Point accuracy of a Qwen-VL model in memory on mixture records that carry masks (the trainer's periodic
evaluation): the model is asked as the ``qwen`` pointer asks (:meth:`hiwe.perception.qwen.QwenPointer.from_loaded`)
and scored with the benchmark's metric (:func:`hiwe.perception.benchmark.score_sample`): the fraction of predicted
points inside the target mask, per named object for a record about several objects, 0 for an unparseable answer.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hiwe.perception.refer import ReferringSample
from hiwe.pointvlm.records import load_mask
from hiwe.types import CameraFrame


def record_sample(record: dict) -> ReferringSample:
    """A mixture point record with masks as a benchmark sample (image read, masks loaded; NaN depth)."""
    from PIL import Image

    with Image.open(record["image"]) as im:
        rgb = np.asarray(im.convert("RGB"))
    h, w = rgb.shape[:2]
    masks = {name: load_mask(spec) for name, spec in record["masks"].items()}
    names = list(masks)
    seg = np.full((h, w), -1, np.int32)
    for i, n in enumerate(names):
        seg[masks[n]] = i
    K = np.array([[float(w), 0.0, (w - 1) / 2], [0.0, float(w), (h - 1) / 2], [0.0, 0.0, 1.0]])
    frame = CameraFrame(name="image", rgb=np.ascontiguousarray(rgb), depth=np.full((h, w), np.nan, np.float32), K=K,
                        T_world_camera=np.eye(4), segmentation=seg, id_to_name=dict(enumerate(names)))
    union = np.any(np.stack(list(masks.values())), axis=0)
    return ReferringSample(frame=frame, expression=record["instruction"], instruction=record["instruction"],
                           mask=union, target=names[0], category=record["source"], source=record["id"],
                           targets=masks if len(masks) > 1 else None)


def evaluate_records(model: Any, tokenizer: Any, image_processor: Any, family: str, records: list[dict], *,
                     n_points: int = 5, device: str = "cpu", max_new_tokens: int = 256) -> dict:
    """``{"point_accuracy", "samples", "failed", "per_source"}`` of ``model`` on ``records`` (with masks)."""
    from hiwe.perception.benchmark import score_sample
    from hiwe.perception.qwen import QwenPointer

    pointer = QwenPointer.from_loaded(model, tokenizer, image_processor, family, n_points=n_points, device=device,
                                      max_new_tokens=max_new_tokens)
    scores = [score_sample(pointer, record_sample(r)) for r in records]
    per: dict[str, list[float]] = {}
    for s in scores:
        per.setdefault(s.category, []).append(s.accuracy)
    return {"point_accuracy": float(np.mean([s.accuracy for s in scores])) if scores else 0.0,
            "samples": len(scores), "failed": sum(s.error is not None for s in scores),
            "per_source": {k: float(np.mean(v)) for k, v in per.items()}}
