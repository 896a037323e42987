"""What every model-backed pointer shares: the prompt, the answer -> pixels conversion, and the contract.

A backend (:mod:`hiwe.perception.qwen`, :mod:`hiwe.perception.openai_api`) implements only
``_prepare(frame) -> (encoded image, CoordFrame)`` and ``_generate(encoded, prompt) -> answer text``: how to
ask its model and what the model's coordinates mean.
:class:`VLMPointer` builds the prompt, parses the answer (any format of :mod:`hiwe.perception.formats`) and
returns named pixels of the input image:

- :meth:`VLMPointer.predict` returns the points *as predicted*, converted to pixels, possibly outside the image
  (the point-accuracy benchmark counts those as misses);
- :meth:`VLMPointer.point` (the :class:`~hiwe.perception.base.Pointer` contract) keeps the points inside the
  image, drops objects left without any, and re-parses them through the HiWE text like every pointer.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

import numpy as np

from hiwe.errors import ConfigError, PointParseError
from hiwe.perception.formats import DEFAULT_NAME, FORMATS, CoordFrame, parse_answer
from hiwe.perception.parse import format_object_points, parse_object_points
from hiwe.types import CameraFrame, ObjectPoints2D

#: The default prompt. ``{instruction}``, ``{n_points}`` and ``{coordinates}`` are filled in (plain replacement:
#: other braces stay as written, so the answer format needs no escaping).
DEFAULT_PROMPT = (
    "Instruction: {instruction}\n"
    "Name each object in the image that the robot must interact with to carry out the instruction, and point at "
    "each of them with {n_points} points spread over that object. Answer in exactly this form, on one line:\n"
    "{object name: (x, y), (x, y), (x, y); other object name: (x, y), (x, y), (x, y)}\n"
    "where {coordinates}. Do not add anything else."
)
_FIELDS = ("{instruction}", "{n_points}", "{coordinates}")


def fill_prompt(template: str, instruction: str, n_points: int, coordinates: str) -> str:
    """Fill ``{instruction}``, ``{n_points}`` and ``{coordinates}`` in ``template`` (other braces are kept)."""
    return (template.replace("{n_points}", str(n_points)).replace("{coordinates}", coordinates)
            .replace("{instruction}", instruction.strip()))


def smart_resize(height: int, width: int, factor: int = 28, min_pixels: int = 56 * 56,
                 max_pixels: int = 14 * 14 * 4 * 16384) -> tuple[int, int]:
    """(height, width) Qwen2/2.5-VL's image processor resizes an image to (multiples of ``factor``).

    The same rule as ``transformers``' Qwen2-VL processor: round each side to a multiple of ``factor`` (patch 14
    x merge 2), then scale both to fit ``min_pixels <= h * w <= max_pixels`` (defaults of Qwen2.5-VL's processor,
    3136 and 12,845,056 pixels). Used where the client cannot see the processor (an OpenAI-compatible server).
    """
    if max(height, width) / min(height, width) > 200:
        raise ConfigError(f"aspect ratio of a {width}x{height} image exceeds Qwen-VL's limit of 200")
    h_bar = max(factor, round(height / factor) * factor)
    w_bar = max(factor, round(width / factor) * factor)
    if h_bar * w_bar > max_pixels:
        beta = math.sqrt((height * width) / max_pixels)
        h_bar = max(factor, math.floor(height / beta / factor) * factor)
        w_bar = max(factor, math.floor(width / beta / factor) * factor)
    elif h_bar * w_bar < min_pixels:
        beta = math.sqrt(min_pixels / (height * width))
        h_bar = math.ceil(height * beta / factor) * factor
        w_bar = math.ceil(width * beta / factor) * factor
    return h_bar, w_bar


def clean_name(name: str) -> str:
    """An object name usable in the HiWE format: ``:;{}()`` and line breaks become spaces, runs of spaces one."""
    cleaned = " ".join(re.sub(r"[:;{}()\[\]\n\r]", " ", str(name)).split()).strip("'\" ")
    return cleaned or DEFAULT_NAME


def in_image(points: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(N,) True where the (rounded) pixel lies inside a ``(width, height)`` image."""
    w, h = image_size
    iuv = np.rint(np.asarray(points, dtype=float).reshape(-1, 2))
    return (iuv[:, 0] >= 0) & (iuv[:, 0] <= w - 1) & (iuv[:, 1] >= 0) & (iuv[:, 1] <= h - 1)


class VLMPointer:
    """Base of the model-backed pointers (subclasses implement :meth:`_generate`).

    Args:
        n_points: points asked for per object (the paper uses >= 3).
        answer_format: ``auto`` (detect) or one of :data:`hiwe.perception.formats.FORMATS`.
        prompt: prompt template (default :data:`DEFAULT_PROMPT`); ``{instruction}``, ``{n_points}`` and
            ``{coordinates}`` are filled in.
        points_per_box: points taken from each box an answer gives (1..5: centre, then quarter centres).
        min_points: fewer points than this for an object is a PointParseError.
    """

    name = "vlm"

    @classmethod
    def from_config(cls, config: Any, relevant_objects: tuple[str, ...] = ()) -> VLMPointer:
        """Build from the stage's :class:`~hiwe.perception.config.PointerConfig`: ``n_points`` and the backend's
        own section (``relevant_objects`` is the oracle's alone and is not used).

        Raises:
            ConfigError: the section names no model, or an option is out of range.
        """
        section = config.backend_config()
        if section is None:  # a registered subclass outside the package
            raise ConfigError(f"pointer {config.backend!r} has no section in PointerConfig: give the class its own "
                              "from_config(config, relevant_objects)")
        if not getattr(section, "model", None):
            raise ConfigError(f"pointer {config.backend!r} needs a model: --pointer.{config.backend}.model")
        options = {f.name: getattr(section, f.name) for f in dataclasses.fields(section)}
        return cls(n_points=config.n_points, **options)

    def __init__(self, n_points: int = 5, answer_format: str = "auto", prompt: str | None = None,
                 points_per_box: int = 5, min_points: int = 1) -> None:
        if n_points < 1:
            raise ConfigError(f"n_points must be >= 1, got {n_points}")
        if answer_format != "auto" and answer_format not in FORMATS:
            raise ConfigError(f"unknown answer format {answer_format!r}; valid: auto, {', '.join(FORMATS)}")
        if not 1 <= points_per_box <= 5:
            raise ConfigError(f"points_per_box must be 1..5, got {points_per_box}")
        template = DEFAULT_PROMPT if prompt is None else prompt
        if "{instruction}" not in template:
            raise ConfigError("the prompt template must contain {instruction}")
        self.n_points = n_points
        self.answer_format = answer_format
        self.prompt_template = template
        self.points_per_box = points_per_box
        self.min_points = min_points

    # --- for subclasses ---------------------------------------------------------------------------------------
    def _prepare(self, frame: CameraFrame) -> tuple[Any, CoordFrame]:
        """Encode ``frame``'s image for the model; returns it and the coordinate frame the model answers in."""
        raise NotImplementedError

    def _generate(self, prepared: Any, prompt: str) -> str:
        """Ask the model about the prepared image; returns its answer text."""
        raise NotImplementedError

    # --- shared -----------------------------------------------------------------------------------------------
    def build_prompt(self, instruction: str, coords: CoordFrame, image_size: tuple[int, int]) -> str:
        """The prompt for ``instruction`` with the coordinate convention ``coords`` spelled out."""
        return fill_prompt(self.prompt_template, instruction, self.n_points, coords.describe(image_size))

    def answer_to_points(self, text: str, image_size: tuple[int, int], coords: CoordFrame) -> dict[str, np.ndarray]:
        """An answer -> object name -> (N, 2) pixels of the original image (possibly outside it).

        Raises:
            PointParseError: unparseable answer, or an object with fewer than ``min_points`` points.
        """
        parsed = parse_answer(text, image_size, self.answer_format, coords=coords)
        points: dict[str, np.ndarray] = {}
        for name, pts in parsed.all_points(self.points_per_box).items():
            key = clean_name(name)
            points[key] = np.concatenate([points[key], pts]) if key in points else pts
        if not points:
            raise PointParseError(f"the answer names no point: {text[:200]!r}")
        for name, pts in points.items():
            if len(pts) < self.min_points:
                raise PointParseError(f"object {name!r}: {len(pts)} point(s), at least {self.min_points} required")
        return points

    def predict(self, frame: CameraFrame, instruction: str) -> ObjectPoints2D:
        """The model's points for ``instruction`` on ``frame``, in pixels, *including* any outside the image.

        ``raw_text`` is the model's answer verbatim (in the model's own coordinates).
        """
        prepared, coords = self._prepare(frame)
        text = self._generate(prepared, self.build_prompt(instruction, coords, frame.size))
        return ObjectPoints2D(camera=frame.name, points=self.answer_to_points(text, frame.size, coords),
                              raw_text=text)

    def point(self, frame: CameraFrame, instruction: str) -> ObjectPoints2D:
        """Named pixels on ``frame`` (the Pointer contract): points outside the image are dropped.

        Raises:
            PointParseError: the answer is unparseable, or every point of every object lies outside the image.
            PointingError: the backend failed (endpoint, model).
        """
        pred = self.predict(frame, instruction)
        kept = {}
        for name, pts in pred.points.items():
            ok = in_image(pts, frame.size)
            if ok.any() and ok.sum() >= self.min_points:
                kept[name] = np.rint(pts[ok])
        if not kept:
            w, h = frame.size
            raise PointParseError(f"every point of the answer lies outside the {w}x{h} image: {pred.raw_text[:200]!r}")
        points = parse_object_points(format_object_points(kept), frame.size)
        return ObjectPoints2D(camera=frame.name, points=points, raw_text=pred.raw_text)
