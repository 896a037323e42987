"""The ``openai`` pointer: any OpenAI-compatible vision endpoint (vLLM or SGLang serving Qwen-VL, Ollama, GPT-4o).

The image goes as a base64 PNG data URL beside the prompt in one user message (``/v1/chat/completions``), through
the official ``openai`` client (the ``vlm`` extra). The coordinates asked for (``coords``):

- ``norm1000`` (default): 0-1000 of the width/height; Qwen2-VL's and Qwen3-VL's own convention, fine for GPT-4o.
- ``qwen2.5``: pixels of the image as Qwen2.5-VL's processor resizes it on the server (computed here with the
  processor's rule, :func:`~hiwe.perception.vlm.smart_resize`, and its default pixel bounds, which
  ``qwen_min_pixels``/``qwen_max_pixels`` override to match a server started with other ``mm_processor_kwargs``).
- ``pixel``: pixels of the image as sent; ``norm1``: RoboPoint's [0, 1]; ``percent``: Molmo's.

The API key is read from the environment variable named by ``api_key_env`` (never from a file or the command
line) and never written anywhere; a local server (``base_url`` given) needs none.
"""

from __future__ import annotations

import base64
import io
import os
from typing import Any

from hiwe.deps import require
from hiwe.errors import ConfigError, PointingError, PointParseError
from hiwe.perception.formats import CoordFrame
from hiwe.perception.vlm import VLMPointer, smart_resize
from hiwe.types import CameraFrame

COORDS = ("norm1000", "qwen2.5", "pixel", "norm1", "percent")


def png_data_url(rgb) -> str:
    """An (H, W, 3) uint8 image as a ``data:image/png;base64,...`` URL."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


class OpenAIPointer(VLMPointer):
    """PointVLM behind an OpenAI-compatible chat-completions endpoint.

    Args:
        model: the served model's name (``Qwen/Qwen2.5-VL-7B-Instruct``, ``gpt-4o``...).
        base_url: the endpoint (``http://localhost:8000/v1`` for vLLM); None = OpenAI's.
        api_key_env: environment variable holding the API key (optional when ``base_url`` is given).
        coords: coordinate convention asked for: one of :data:`COORDS`.
        n_points: points asked for per object.
        max_tokens: answer length limit.
        temperature: sampling temperature (0 = greedy where the server honours it).
        seed: sampling seed sent to the server (None = none).
        timeout_s: per-request timeout, seconds.
        max_retries: the client's retries on connection errors, 429 and 5xx (with backoff).
        qwen_min_pixels, qwen_max_pixels: the server-side processor's bounds for ``coords="qwen2.5"``.
        answer_format, prompt, points_per_box, min_points: see :class:`~hiwe.perception.vlm.VLMPointer`.
    """

    name = "openai"

    def __init__(self, model: str, base_url: str | None = None, api_key_env: str = "OPENAI_API_KEY",
                 coords: str = "norm1000", n_points: int = 5, max_tokens: int = 512, temperature: float = 0.0,
                 seed: int | None = None, timeout_s: float = 60.0, max_retries: int = 2,
                 qwen_min_pixels: int = 56 * 56, qwen_max_pixels: int = 14 * 14 * 4 * 16384,
                 answer_format: str = "auto", prompt: str | None = None, points_per_box: int = 5,
                 min_points: int = 1) -> None:
        super().__init__(n_points=n_points, answer_format=answer_format, prompt=prompt,
                         points_per_box=points_per_box, min_points=min_points)
        if coords not in COORDS:
            raise ConfigError(f"openai pointer: coords must be one of {', '.join(COORDS)}, got {coords!r}")
        if not model:
            raise ConfigError("openai pointer: give the served model's name (model=...)")
        openai = require("openai", "vlm")
        key = os.environ.get(api_key_env, "")
        if not key and base_url is None:
            raise ConfigError(f"openai pointer: set {api_key_env} in the environment, or give base_url for a "
                              "local server (vLLM, Ollama) that needs no key")
        self._openai = openai
        self.client = openai.OpenAI(api_key=key or "EMPTY", base_url=base_url, timeout=timeout_s,
                                    max_retries=max_retries)
        self.model, self.base_url, self.coords = model, base_url, coords
        self.max_tokens, self.temperature, self.seed = max_tokens, temperature, seed
        self.qwen_pixels = (qwen_min_pixels, qwen_max_pixels)

    def _prepare(self, frame: CameraFrame) -> tuple[Any, CoordFrame]:
        w, h = frame.size
        if self.coords == "qwen2.5":
            rh, rw = smart_resize(h, w, 28, *self.qwen_pixels)
            coords = CoordFrame("pixel", (rw, rh))
        elif self.coords == "pixel":
            coords = CoordFrame("pixel", (w, h))
        else:
            coords = CoordFrame(self.coords)
        return png_data_url(frame.rgb), coords

    def _generate(self, prepared: Any, prompt: str) -> str:
        openai = self._openai
        messages = [{"role": "user", "content": [
            {"type": "image_url", "image_url": {"url": prepared}},
            {"type": "text", "text": prompt},
        ]}]
        kwargs: dict[str, Any] = {"model": self.model, "messages": messages, "max_tokens": self.max_tokens,
                                  "temperature": self.temperature}
        if self.seed is not None:
            kwargs["seed"] = self.seed
        where = self.base_url or "the OpenAI API"
        try:
            resp = self.client.chat.completions.create(**kwargs)
        except openai.APITimeoutError as e:
            raise PointingError(f"openai pointer: {where} timed out ({e})") from e
        except openai.APIConnectionError as e:
            raise PointingError(f"openai pointer: cannot reach {where} ({e})") from e
        except openai.APIStatusError as e:
            raise PointingError(f"openai pointer: {where} answered HTTP {e.status_code}: {e.message}") from e
        if not resp.choices:
            raise PointParseError(f"openai pointer: {where} returned no choices")
        choice = resp.choices[0]
        text = choice.message.content or ""
        if not text.strip():
            why = " (cut at max_tokens)" if choice.finish_reason == "length" else ""
            raise PointParseError(f"openai pointer: the answer from {self.model} is empty{why}")
        return text
