"""Writing the fine-tuned PointVLM as a checkpoint the ``qwen`` pointer loads unchanged."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any


def export_model(model: Any, tokenizer: Any, image_processor: Any, output_dir: str | Path, *, lora: bool,
                 save_adapter: bool = False) -> Path:
    """Write ``output_dir/model/`` (weights with any LoRA adapter merged in, tokenizer, image processor with its
    training pixel bounds) and, with ``save_adapter``, ``output_dir/adapter/`` (the adapter alone, peft's layout).
    The model in memory is left as it is (a LoRA model is merged on a copy). Returns the model directory."""
    out = Path(output_dir)
    target = out / "model"
    if lora:
        if save_adapter:
            model.save_pretrained(out / "adapter")
        merged = copy.deepcopy(model).merge_and_unload()
    else:
        merged = model
    merged.save_pretrained(target)
    tokenizer.save_pretrained(target)
    image_processor.save_pretrained(target)
    return target
