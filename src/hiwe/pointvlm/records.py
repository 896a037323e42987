"""The one record every PointVLM source reader yields, and how it becomes a training conversation for a model family.

A :class:`Record` is either a **point** record (an image, an instruction, and per named object its points in
pixels of the original image, origin top-left, u right, v down; optionally the mask files it was drawn from, for
scoring) or a **vqa** record (an image and its conversation turns, verbatim). Readers never write coordinates in a
model's convention: :func:`render` does, for a :class:`Target` (the model family and its image processor's pixel
bounds), so one set of sources serves Qwen2-VL, Qwen2.5-VL and Qwen3-VL alike:

- Qwen2-VL / Qwen3-VL: integers 0-1000 of the image width and height;
- Qwen2.5-VL: integer pixels of the processor-resized image (``smart_resize`` with factor 28 and the target's
  ``min_pixels`` / ``max_pixels``, which must be those of training and inference).

A rendered point record's human turn is exactly the prompt the ``qwen`` pointer sends at inference
(:data:`hiwe.perception.vlm.DEFAULT_PROMPT` with the instruction, the number of points and the coordinate
convention filled in), and its answer is HiWE's ``{object: (x, y), ...}``: a checkpoint fine-tuned on it is used
with ``--pointer.backend qwen --pointer.qwen.model DIR`` unchanged.

On disk (a mixture shard, :mod:`hiwe.pointvlm.mixture`) one rendered record is a JSON line in the Qwen-VL /
LLaVA fine-tuning layout, ``{"id", "image", "conversations": [{"from": "human", "value": "<image>\\n..."},
{"from": "gpt", "value": ...}, ...]}``, with HiWE's extras beside it: ``source``, ``kind``, ``image_size``
([width, height]), and for point records ``instruction``, ``points`` (pixels of the original image) and ``masks``
(object -> :func:`load_mask` spec, when known: for scoring).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.formats import _SCALE, CoordFrame
from hiwe.perception.parse import format_object_points
from hiwe.perception.vlm import DEFAULT_PROMPT, clean_name, fill_prompt, smart_resize

#: model family -> coordinate convention of its answers
CONVENTIONS = {"qwen2_vl": "norm1000", "qwen2_5_vl": "resized_pixels", "qwen3_vl": "norm1000"}
IMAGE_TAG = "<image>"


@dataclass
class Record:
    """One example of a source, before rendering (see the module docstring).

    Attributes:
        id: unique within its source.
        source: the source's name in the recipe (``robopoint``, ``lvis``, ...).
        image: path of the image file.
        image_size: (width, height) of that image, pixels.
        kind: ``point`` or ``vqa``.
        instruction: a point record's question (``Point at the red cup.``); '' for vqa.
        points: a point record's object name -> (N, 2) float pixels (u, v) of the original image.
        masks: object name -> mask file (a point record drawn from masks), for scoring; may be empty.
        turns: a vqa record's (human, gpt) turns, verbatim, the image tag removed.
    """

    id: str
    source: str
    image: str
    image_size: tuple[int, int]
    kind: Literal["point", "vqa"] = "point"
    instruction: str = ""
    points: dict[str, np.ndarray] = field(default_factory=dict)
    masks: dict[str, str] = field(default_factory=dict)
    turns: list[tuple[str, str]] = field(default_factory=list)


@dataclass(frozen=True)
class Target:
    """The model family a mixture is rendered for, and its image processor's pixel bounds.

    Attributes:
        family: ``qwen2_vl``, ``qwen2_5_vl`` or ``qwen3_vl``.
        min_pixels, max_pixels: the processor's resize bounds (Qwen2.5-VL's answers are pixels of the resized
            image, so these must be the ones training and inference use).
        prompt: the prompt template (the ``qwen`` pointer's default).
    """

    family: str = "qwen2_5_vl"
    min_pixels: int = 56 * 56
    max_pixels: int = 512 * 512
    prompt: str = DEFAULT_PROMPT

    def __post_init__(self) -> None:
        if self.family not in CONVENTIONS:
            raise ConfigError(f"unknown model family {self.family!r}; valid: {', '.join(CONVENTIONS)}")
        if not 0 < self.min_pixels <= self.max_pixels:
            raise ConfigError(f"need 0 < min_pixels <= max_pixels, got {self.min_pixels}, {self.max_pixels}")

    def coords(self, image_size: tuple[int, int]) -> CoordFrame:
        """The coordinate frame this family answers in, for an image of ``image_size`` = (width, height)."""
        if CONVENTIONS[self.family] == "norm1000":
            return CoordFrame("norm1000")
        w, h = image_size
        rh, rw = smart_resize(h, w, factor=28, min_pixels=self.min_pixels, max_pixels=self.max_pixels)
        return CoordFrame("pixel", (rw, rh))


def from_pixels(points: np.ndarray, coords: CoordFrame, image_size: tuple[int, int]) -> np.ndarray:
    """(N, 2) pixels of an image of ``image_size`` -> the model's coordinates ``coords`` (the inverse of
    :meth:`CoordFrame.to_pixels`), rounded to integers and clipped to the coordinate range."""
    xy = np.asarray(points, dtype=float).reshape(-1, 2)
    w, h = image_size
    if coords.kind == "pixel":
        sw, sh = coords.size or image_size
        out, top = xy * np.array([sw / w, sh / h]), np.array([sw - 1, sh - 1])
    else:
        scale = _SCALE[coords.kind]
        out, top = xy / np.array([w, h]) * scale, np.array([scale, scale])
    return np.clip(np.rint(out), 0, top)


def point_answer(record: Record, target: Target) -> str:
    """A point record's answer in HiWE's format and ``target``'s coordinates."""
    coords = target.coords(record.image_size)
    return format_object_points({clean_name(n): from_pixels(p, coords, record.image_size)
                                 for n, p in record.points.items()})


def render(record: Record, target: Target) -> dict:
    """``record`` as a JSON-ready conversation for ``target`` (the module docstring's layout).

    Raises:
        ConfigError: a point record without points, or a vqa record without turns.
    """
    base = {"id": f"{record.source}/{record.id}", "source": record.source, "kind": record.kind,
            "image": str(record.image), "image_size": list(record.image_size)}
    if record.kind == "point":
        if not record.points:
            raise ConfigError(f"point record {record.id} has no points")
        n = min(len(p) for p in record.points.values())
        coords = target.coords(record.image_size)
        prompt = fill_prompt(target.prompt, record.instruction, n, coords.describe(record.image_size))
        turns = [(prompt, point_answer(record, target))]
        base["instruction"] = record.instruction
        base["points"] = {clean_name(k): np.asarray(v, float).round(2).tolist() for k, v in record.points.items()}
        if record.masks:
            base["masks"] = {clean_name(k): str(v) for k, v in record.masks.items()}
    else:
        if not record.turns:
            raise ConfigError(f"vqa record {record.id} has no turns")
        turns = record.turns
    conv = []
    for i, (human, gpt) in enumerate(turns):
        conv += [{"from": "human", "value": (f"{IMAGE_TAG}\n" if i == 0 else "") + human},
                 {"from": "gpt", "value": gpt}]
    return base | {"conversations": conv}


def load_mask_file(file, key: str | None = None, threshold: float = 0.0) -> np.ndarray:
    """(H, W) bool mask: array ``key`` of an ``.npz`` file, or an image's grey value above ``threshold``."""
    if key is not None:
        with np.load(file) as z:
            return np.asarray(z[key], bool)
    from PIL import Image

    with Image.open(file) as im:
        return np.asarray(im.convert("L"), dtype=float) > threshold


def load_mask(spec: str) -> np.ndarray:
    """The mask a record's ``masks`` entry names: ``FILE.npz:KEY`` or ``IMAGE@THRESHOLD``."""
    if ".npz:" in spec:
        file, key = spec.split(".npz:", 1)
        return load_mask_file(file + ".npz", key)
    file, _, threshold = spec.rpartition("@")
    return load_mask_file(file, None, float(threshold))


class ReadReport(Counter):
    """What a reader did: ``kept`` and one count per reason a record was skipped (``missing image``, ``empty
    mask``, ``malformed record``, ...), with up to ``examples`` example messages per reason."""

    def __init__(self, examples: int = 3) -> None:
        super().__init__()
        self.examples: dict[str, list[str]] = {}
        self._limit = examples

    def skip(self, reason: str, detail: str) -> None:
        """Count one skipped record under ``reason``; keep ``detail`` as an example."""
        self[reason] += 1
        shown = self.examples.setdefault(reason, [])
        if len(shown) < self._limit:
            shown.append(detail)

    def as_dict(self) -> dict:
        """Plain data: counts and examples."""
        return {"counts": dict(self), "examples": dict(self.examples)}
