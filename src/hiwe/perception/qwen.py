"""The ``qwen`` pointer: Qwen2-VL, Qwen2.5-VL or Qwen3-VL from a local checkpoint directory (PointVLM's backbone).

Loads with ``transformers`` (the ``vlm`` extra) and nothing else: no download is ever attempted
(``local_files_only``), and no torchvision: images go through the PIL image processor
(``Qwen2VLImageProcessorPil``, which all three families use) and the chat text, image placeholder tokens
included, is written here, so the stock multimodal processors (which build a torchvision video processor) are
never constructed.

Coordinates, per family (specs/formats.md):

- Qwen2-VL and Qwen3-VL answer in 0-1000 of the image width/height; the prompt asks for that.
- Qwen2.5-VL answers in pixels of the *processor-resized* image (``width = grid_w * patch``, ``height = grid_h *
  patch`` from ``image_grid_thw``, patch 14); the prompt names that size and answers are scaled back.

The model is asked for HiWE's ``{object: (x, y), ...}``; an answer in the family's native grounding format
(Qwen2-VL box tokens, Qwen2.5/3-VL JSON) or another known format is read too (``answer_format="auto"``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from hiwe.deps import require
from hiwe.errors import ConfigError, PointingError
from hiwe.perception.formats import CoordFrame
from hiwe.perception.vlm import VLMPointer
from hiwe.types import CameraFrame

#: model_type -> (transformers class, coordinate convention, default system prompt)
FAMILIES: dict[str, tuple[str, str, str | None]] = {
    "qwen2_vl": ("Qwen2VLForConditionalGeneration", "norm1000", "You are a helpful assistant."),
    "qwen2_5_vl": ("Qwen2_5_VLForConditionalGeneration", "resized_pixels", "You are a helpful assistant."),
    "qwen3_vl": ("Qwen3VLForConditionalGeneration", "norm1000", None),
    "qwen3_vl_moe": ("Qwen3VLMoeForConditionalGeneration", "norm1000", None),
}
#: the ``<|image_pad|>`` token id of every Qwen2/2.5/3-VL tokenizer
_IDS_IMAGE_PAD = 151655
_THINK = re.compile(r"<think>.*?</think>", re.DOTALL)
_END_TOKENS = ("<|im_end|>", "<|endoftext|>")


def set_pixel_bounds(processor: Any, min_pixels: int | None, max_pixels: int | None) -> None:
    """Set a Qwen-VL image processor's resize bounds (pixels); newer processors keep them in ``size`` as well,
    where they must be set too. None leaves a bound as it is."""
    size = dict(getattr(processor, "size", None) or {})
    if min_pixels is not None:
        processor.min_pixels, size["shortest_edge"] = min_pixels, min_pixels
    if max_pixels is not None:
        processor.max_pixels, size["longest_edge"] = max_pixels, max_pixels
    if size:
        processor.size = size


def mm_token_types(input_ids: Any) -> Any:
    """(B, L) int tensor: 1 at image-placeholder tokens, 0 elsewhere: the ``mm_token_type_ids`` transformers 5's
    Qwen-VL models need to give image tokens their 3D (M-RoPE) positions; without it, generation quietly falls
    back to 1D text positions for the image (the model then sees a scrambled image layout)."""
    return (input_ids == _IDS_IMAGE_PAD).int()


def chat_text(prompt: str, n_image_tokens: int, system: str | None) -> str:
    """The Qwen-VL chat text for one image and one user turn, ending where the assistant's answer begins."""
    sys_turn = f"<|im_start|>system\n{system}<|im_end|>\n" if system else ""
    image = "<|vision_start|>" + "<|image_pad|>" * n_image_tokens + "<|vision_end|>"
    return f"{sys_turn}<|im_start|>user\n{image}{prompt}<|im_end|>\n<|im_start|>assistant\n"


class QwenPointer(VLMPointer):
    """PointVLM on a local Qwen-VL checkpoint (fine-tuned or stock).

    Args:
        model: a local checkpoint directory (``config.json``, weights, tokenizer, ``preprocessor_config.json``).
        n_points: points asked for per object.
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda``, ``cuda:1``...
        dtype: ``auto`` (bfloat16 on CUDA, float32 on the CPU), or a torch dtype name (``float16``...).
        max_new_tokens: answer length limit, tokens.
        temperature: 0 = greedy decoding; > 0 samples (seeded by ``seed``).
        seed: sampling seed.
        min_pixels, max_pixels: override the checkpoint's image-resize bounds (pixels).
        system_prompt: ``auto`` (the family's default) or your own ('' for none).
        answer_format, prompt, points_per_box, min_points: see :class:`~hiwe.perception.vlm.VLMPointer`.

    Raises:
        ConfigError: not a directory, not a Qwen-VL checkpoint, a family this transformers lacks.
        MissingDependencyError: torch/transformers not installed (``pip install 'hiwe[vlm]'``).
    """

    name = "qwen"

    def __init__(self, model: str, n_points: int = 5, device: str = "auto", dtype: str = "auto",
                 max_new_tokens: int = 256, temperature: float = 0.0, seed: int = 0, min_pixels: int | None = None,
                 max_pixels: int | None = None, system_prompt: str = "auto", answer_format: str = "auto",
                 prompt: str | None = None, points_per_box: int = 5, min_points: int = 1) -> None:
        super().__init__(n_points=n_points, answer_format=answer_format, prompt=prompt,
                         points_per_box=points_per_box, min_points=min_points)
        path = Path(model).expanduser()
        if not (path / "config.json").is_file():
            raise ConfigError(f"qwen pointer: {model!r} is not a local checkpoint directory (no config.json); "
                              "give the directory of a Qwen2-VL / Qwen2.5-VL / Qwen3-VL checkpoint")
        torch = require("torch", "vlm")
        transformers = require("transformers", "vlm")
        from transformers.models.qwen2_vl import Qwen2VLImageProcessorPil

        try:
            config = transformers.AutoConfig.from_pretrained(path, local_files_only=True)
        except (ValueError, KeyError) as e:  # an unknown model_type
            raise ConfigError(f"qwen pointer: transformers {transformers.__version__} cannot read {path}: {e}") from e
        family = FAMILIES.get(config.model_type)
        if family is None:
            raise ConfigError(f"qwen pointer: {path} is a {config.model_type!r} model; supported: "
                              f"{', '.join(FAMILIES)}")
        cls = getattr(transformers, family[0], None)
        if cls is None:
            raise ConfigError(f"qwen pointer: transformers {transformers.__version__} has no {family[0]} "
                              f"({config.model_type}); install a version that does")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if dtype == "auto":
            torch_dtype = torch.bfloat16 if str(device).startswith("cuda") else torch.float32
        else:
            torch_dtype = getattr(torch, dtype, None)
            if not isinstance(torch_dtype, torch.dtype):
                raise ConfigError(f"qwen pointer: unknown dtype {dtype!r} (float32, bfloat16, float16, auto)")
        model_ = cls.from_pretrained(path, dtype=torch_dtype, local_files_only=True).to(device).eval()
        tokenizer = transformers.AutoTokenizer.from_pretrained(path, local_files_only=True)
        overrides = {k: v for k, v in (("min_pixels", min_pixels), ("max_pixels", max_pixels)) if v is not None}
        processor = Qwen2VLImageProcessorPil.from_pretrained(path, local_files_only=True, **overrides)
        set_pixel_bounds(processor, overrides.get("min_pixels"), overrides.get("max_pixels"))
        self._attach(model_, tokenizer, processor, config.model_type, device=device, system_prompt=system_prompt,
                     max_new_tokens=max_new_tokens, temperature=temperature, seed=seed, where=str(path))

    @classmethod
    def from_loaded(cls, model: Any, tokenizer: Any, image_processor: Any, family: str, *, n_points: int = 5,
                    device: str = "cpu", max_new_tokens: int = 256) -> QwenPointer:
        """A pointer around a model already in memory (the trainer's periodic evaluation); same prompt, decoding
        and parsing as a checkpoint loaded from disk. ``family``: its ``model_type``."""
        if family not in FAMILIES:
            raise ConfigError(f"qwen pointer: unknown family {family!r}; supported: {', '.join(FAMILIES)}")
        self = cls.__new__(cls)
        VLMPointer.__init__(self, n_points=n_points)
        self._attach(model, tokenizer, image_processor, family, device=device, system_prompt="auto",
                     max_new_tokens=max_new_tokens, temperature=0.0, seed=0, where="the model in memory")
        return self

    def _attach(self, model: Any, tokenizer: Any, image_processor: Any, family: str, *, device: str,
                system_prompt: str, max_new_tokens: int, temperature: float, seed: int, where: str) -> None:
        import torch

        self._torch = torch
        self.family, self.convention = family, FAMILIES[family][1]
        self.system_prompt = FAMILIES[family][2] if system_prompt == "auto" else (system_prompt or None)
        self.device, self.model, self.tokenizer, self.image_processor = device, model, tokenizer, image_processor
        unk = self.tokenizer.unk_token_id
        self._eos = [i for i in self.tokenizer.convert_tokens_to_ids(list(_END_TOKENS)) if i is not None and i != unk]
        if not self._eos:
            raise ConfigError(f"qwen pointer: the tokenizer of {where} lacks the Qwen chat tokens {_END_TOKENS}")
        self.max_new_tokens = max_new_tokens
        self.temperature = temperature
        self.seed = seed

    def _prepare(self, frame: CameraFrame) -> tuple[Any, CoordFrame]:
        from PIL import Image

        feats = self.image_processor(images=[Image.fromarray(frame.rgb)], return_tensors="pt")
        t, gh, gw = (int(x) for x in feats["image_grid_thw"][0])
        patch, merge = int(self.image_processor.patch_size), int(self.image_processor.merge_size)
        if self.convention == "resized_pixels":
            coords = CoordFrame("pixel", (gw * patch, gh * patch))
        else:
            coords = CoordFrame("norm1000")
        return (feats, t * gh * gw // (merge * merge)), coords

    def _generate(self, prepared: Any, prompt: str) -> str:
        torch = self._torch
        feats, n_tokens = prepared
        enc = self.tokenizer(chat_text(prompt, n_tokens, self.system_prompt), return_tensors="pt")
        kwargs: dict[str, Any] = {"max_new_tokens": self.max_new_tokens, "eos_token_id": self._eos,
                                  "pad_token_id": self._eos[-1]}
        if self.temperature > 0:
            torch.manual_seed(self.seed)
            kwargs.update(do_sample=True, temperature=self.temperature)
        else:
            kwargs.update(do_sample=False, temperature=None, top_p=None, top_k=None)
        dtype = next(self.model.parameters()).dtype
        try:
            with torch.inference_mode():
                out = self.model.generate(
                    input_ids=enc["input_ids"].to(self.device), attention_mask=enc["attention_mask"].to(self.device),
                    pixel_values=feats["pixel_values"].to(self.device, dtype),
                    image_grid_thw=feats["image_grid_thw"].to(self.device),
                    mm_token_type_ids=mm_token_types(enc["input_ids"]).to(self.device), **kwargs)
        except torch.cuda.OutOfMemoryError as e:
            raise PointingError(f"qwen pointer: out of GPU memory on {self.device} ({e}); lower max_pixels") from e
        answer = self.tokenizer.decode(out[0, enc["input_ids"].shape[1]:], skip_special_tokens=False)
        for tok in _END_TOKENS:
            answer = answer.replace(tok, "")
        return _THINK.sub("", answer).strip()
