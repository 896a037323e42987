"""Mixture records -> supervised Qwen-VL training examples: the chat text, the image, and labels on answers only.

One record's sequence is the Qwen chat template the ``qwen`` pointer prompts with
(:func:`hiwe.perception.qwen.chat_text`): the family's system turn, then per (human, gpt) turn ``<|im_start|>user\\n``
(the image block ``<|vision_start|><|image_pad|> x N<|vision_end|>`` before the first question, N = the image's
merged patches) + question + ``<|im_end|>\\n<|im_start|>assistant\\n``, then answer + ``<|im_end|>`` and ``\\n``.
Only the answers and their ``<|im_end|>`` are supervised; every other label is -100. Each piece is tokenized on
its own, so the prompt tokens are exactly those the pointer sends at inference and the answer tokens those the
model generates after it.

A record whose sequence would exceed ``max_length`` tokens is not truncated (that would cut image tokens or
answers): :meth:`Encoder.encode` returns None and the trainer counts it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hiwe.errors import ConfigError

IGNORE = -100


class Encoder:
    """Encodes records for one model (its tokenizer, PIL image processor and family).

    Args:
        tokenizer: the checkpoint's tokenizer.
        image_processor: its ``Qwen2VLImageProcessorPil`` (pixel bounds as the mixture's target).
        system: the system prompt (the ``qwen`` pointer's for the family), None for none.
        max_length: longest sequence, tokens.
    """

    def __init__(self, tokenizer: Any, image_processor: Any, system: str | None, max_length: int = 2048) -> None:
        self.tokenizer, self.processor, self.system, self.max_length = tokenizer, image_processor, system, max_length
        self.merge = int(image_processor.merge_size)
        end = tokenizer.convert_tokens_to_ids("<|im_end|>")
        if end is None or end == tokenizer.unk_token_id:
            raise ConfigError("the tokenizer lacks the Qwen chat token <|im_end|>")

    def _ids(self, text: str) -> list[int]:
        return self.tokenizer(text, add_special_tokens=False)["input_ids"]

    def image(self, path: str) -> tuple[Any, Any, int]:
        """(pixel_values, image_grid_thw, image tokens) of an image file."""
        from PIL import Image

        with Image.open(path) as im:
            feats = self.processor(images=[im.convert("RGB")], return_tensors="pt")
        t, h, w = (int(x) for x in feats["image_grid_thw"][0])
        return feats["pixel_values"], feats["image_grid_thw"], t * h * w // (self.merge * self.merge)

    def encode(self, record: dict) -> dict | None:
        """``{"input_ids", "labels"}`` (lists of ints), ``pixel_values``, ``image_grid_thw`` of one record, or None
        when it exceeds ``max_length``.

        Raises:
            ConfigError: the conversation does not alternate human / gpt turns.
        """
        conv = record["conversations"]
        if len(conv) < 2 or len(conv) % 2 or any(c["from"] != r for c, r in zip(conv, ["human", "gpt"] * len(conv))):
            raise ConfigError(f"record {record.get('id')}: conversations must alternate human, gpt")
        pixel_values, grid, n_image = self.image(record["image"])
        ids: list[int] = []
        labels: list[int] = []

        def add(text: str, supervised: bool) -> None:
            piece = self._ids(text)
            ids.extend(piece)
            labels.extend(piece if supervised else [IGNORE] * len(piece))

        if self.system:
            add(f"<|im_start|>system\n{self.system}<|im_end|>\n", False)
        for k in range(0, len(conv), 2):
            question = conv[k]["value"].replace("<image>\n", "").replace("<image>", "")
            image = ("<|vision_start|>" + "<|image_pad|>" * n_image + "<|vision_end|>") if k == 0 else ""
            add(f"<|im_start|>user\n{image}{question}<|im_end|>\n<|im_start|>assistant\n", False)
            add(conv[k + 1]["value"] + "<|im_end|>", True)
            add("\n", False)
        if len(ids) > self.max_length:
            return None
        return {"input_ids": ids, "labels": labels, "pixel_values": pixel_values, "image_grid_thw": grid}


def collate(examples: list[dict], pad_id: int) -> dict:
    """A left-padded batch (every sequence ends at the last position, so the supervised answers lie in the last
    ``keep`` positions): ``input_ids``, ``attention_mask``, ``mm_token_type_ids``, ``labels`` (B, L), the images'
    ``pixel_values`` (concatenated patches) and ``image_grid_thw`` (B, 3), and ``keep`` (int): the positions from the
    first supervised label to the end, plus one (the logits the loss needs, :func:`answer_loss`)."""
    import torch

    from hiwe.perception.qwen import mm_token_types

    longest = max(len(e["input_ids"]) for e in examples)
    ids = np.full((len(examples), longest), pad_id, np.int64)
    labels = np.full((len(examples), longest), IGNORE, np.int64)
    mask = np.zeros((len(examples), longest), np.int64)
    for i, e in enumerate(examples):
        n = len(e["input_ids"])
        ids[i, longest - n:], labels[i, longest - n:], mask[i, longest - n:] = e["input_ids"], e["labels"], 1
    supervised = np.flatnonzero((labels != IGNORE).any(axis=0))
    keep = longest - int(supervised[0]) + 1 if len(supervised) else 1
    input_ids = torch.from_numpy(ids)
    return {"input_ids": input_ids, "attention_mask": torch.from_numpy(mask),
            "mm_token_type_ids": mm_token_types(input_ids), "labels": torch.from_numpy(labels),
            "pixel_values": torch.cat([e["pixel_values"] for e in examples]),
            "image_grid_thw": torch.cat([e["image_grid_thw"] for e in examples]), "keep": min(keep, longest)}


def answer_loss(model, batch: dict):
    """Mean cross-entropy over the supervised (answer) tokens of a :func:`collate` batch, computing the vocabulary
    logits of the last ``keep`` positions only (with a 151,669-token vocabulary the logits of every prompt and
    image position would dominate the step's time and memory)."""
    import torch.nn.functional as F

    inputs = {k: v for k, v in batch.items() if k not in ("labels", "keep")}
    keep = batch["keep"]
    logits = model(**inputs, logits_to_keep=keep).logits  # (B, keep, V): positions L - keep .. L - 1
    labels = batch["labels"][:, -(keep - 1):] if keep > 1 else batch["labels"][:, :0]
    return F.cross_entropy(logits[:, :-1].reshape(-1, logits.shape[-1]).float(), labels.reshape(-1),
                           ignore_index=IGNORE)
