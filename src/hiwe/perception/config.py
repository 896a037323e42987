"""The pointing stage's configuration: which pointer, on which cameras, and each backend's own options.

``PointerConfig.backend`` names the pointer (``lite``, the default; ``oracle``, ``qwen``, ``openai`` or a registered
third-party name); each built-in backend's options live in their own section: ``--pointer.backend qwen
--pointer.qwen.model DIR``, or in YAML ``pointer: {backend: qwen, qwen: {model: DIR}}``. The commands refuse a
section set away from its defaults that no run selects (:func:`hiwe.config.check_sections`: a forgotten
``--pointer.backend`` never runs another pointer silently).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from hiwe.errors import ConfigError

Coords = Literal["norm1000", "qwen2.5", "pixel", "norm1", "percent"]


@dataclass(frozen=True)
class OraclePointerConfig:
    """``oracle``: PRIVILEGED points spread over the simulator's ground-truth masks (an upper bound)."""

    erode: int = 2
    """pixels eroded from each mask before spreading the points"""

    def __post_init__(self) -> None:
        if self.erode < 0:
            raise ConfigError(f"--pointer.oracle.erode must be >= 0, got {self.erode}")


@dataclass(frozen=True)
class QwenPointerConfig:
    """``qwen``: a local Qwen2-VL / Qwen2.5-VL / Qwen3-VL checkpoint (nothing is downloaded)."""

    model: str | None = None
    """local checkpoint directory (config.json, weights, tokenizer)"""
    device: str = "auto"
    """torch device: auto, cpu, cuda, cuda:1"""
    dtype: str = "auto"
    """torch dtype: auto, float32, bfloat16, float16"""
    max_new_tokens: int = 256
    """answer token limit"""
    min_pixels: int | None = None
    """the image processor's min_pixels (None: the checkpoint's)"""
    max_pixels: int | None = None
    """the image processor's max_pixels (None: the checkpoint's)"""
    answer_format: str = "auto"
    """answer parser: auto, or one format name of hiwe.perception.formats"""


@dataclass(frozen=True)
class OpenAIPointerConfig:
    """``openai``: an OpenAI-compatible vision endpoint (vLLM, Ollama, OpenAI); the key from the environment."""

    model: str | None = None
    """the served model's name, e.g. Qwen/Qwen2-VL-7B-Instruct"""
    base_url: str | None = None
    """endpoint, e.g. http://localhost:8000/v1"""
    api_key_env: str = "OPENAI_API_KEY"
    """environment variable holding the API key"""
    coords: Coords = "norm1000"
    """coordinates asked for"""
    max_tokens: int = 512
    """answer token limit"""
    timeout_s: float = 60.0
    """limit of one request, s"""
    max_retries: int = 2
    """tries after the first on 429/5xx/timeouts"""
    answer_format: str = "auto"
    """answer parser: auto, or one format name of hiwe.perception.formats"""


@dataclass(frozen=True)
class LitePointerConfig:
    """``lite``: the small pointer this project trains on its own generated scenes (``hiwe train pointer``)."""

    checkpoint: str | None = None
    """checkpoint file written by hiwe train pointer (None: the one shipped with hiwe)"""
    threshold: float = 0.5
    """relevance probability above which an object counts as asked for"""
    presence: float = 0.5
    """heatmap peak probability below which an asked-for object counts as not in view (0.5 keeps every present
    object of the test scenes: BENCHMARKS.md, section lite)"""
    threads: int = 0
    """torch CPU threads (0: torch's default)"""

    def __post_init__(self) -> None:
        if not (0 < self.threshold < 1 and 0 < self.presence < 1) or self.threads < 0:
            raise ConfigError("--pointer.lite.threshold and presence must be in (0, 1), threads >= 0")


@dataclass(frozen=True)
class PointerConfig:
    """The pointing stage: which pointer, on which camera(s), and each built-in backend's options."""

    backend: str = "lite"
    """pointer: lite (the small pointer trained here on the task suite's scenes, the offline default), oracle
    (PRIVILEGED ground truth, the ceiling), qwen (local Qwen-VL), openai (endpoint), or a registered name"""
    camera: str = "front"
    """camera to point on"""
    cameras: tuple[str, ...] = ()
    """point on each of these cameras and merge the lifted points by object name (empty: camera only)"""
    n_points: int = 5
    """points asked for per object"""
    oracle: OraclePointerConfig = field(default_factory=OraclePointerConfig)
    lite: LitePointerConfig = field(default_factory=LitePointerConfig)
    qwen: QwenPointerConfig = field(default_factory=QwenPointerConfig)
    openai: OpenAIPointerConfig = field(default_factory=OpenAIPointerConfig)

    def __post_init__(self) -> None:
        if self.n_points < 1:
            raise ConfigError(f"--pointer.n_points must be >= 1, got {self.n_points}")
        if self.backend in ("oracle", "lite") and self.n_points < 3:
            raise ConfigError(f"--pointer.n_points must be >= 3 for the oracle and lite pointers (PointVLM's minimum), "
                              f"got {self.n_points}")

    def check_suite(self, suite: str) -> None:
        """Refuse the lite pointer on a suite whose scenes it was not trained on (it is trained on HiWE's own
        task scenes, ``hiwe data pointing``).

        Raises:
            ConfigError: naming the options that run that suite.
        """
        if self.backend == "lite" and suite != "hiwe":
            raise ConfigError(f"the lite pointer is trained on HiWE's own task scenes, not suite {suite!r}'s; run it "
                              f"with --pointer.backend oracle (PRIVILEGED) or a model pointer (qwen, openai)")

    def views(self) -> tuple[str, ...]:
        """The cameras pointed on, in order."""
        return tuple(self.cameras) or (self.camera,)

    def backend_config(self) -> Any:
        """The selected backend's own section (None for a backend without one, e.g. a third-party pointer)."""
        return getattr(self, self.backend, None) if self.backend in ("oracle", "lite", "qwen", "openai") else None


def make_pointer(config: PointerConfig, relevant_objects: tuple[str, ...] = ()) -> Any:
    """The pointer ``config.backend`` names, built from ``config`` (``n_points`` and its own section).

    A backend class with a ``from_config(config, relevant_objects)`` class method is built by it (the built-ins);
    any other registered class is called without arguments. ``relevant_objects`` reaches only the PRIVILEGED oracle.

    Raises:
        UnknownNameError: unknown backend (the message lists the valid ones).
        ConfigError: a bad option of that backend.
    """
    from hiwe.perception import POINTERS

    cls = POINTERS.get(config.backend)
    build = getattr(cls, "from_config", None)
    return build(config, relevant_objects) if build is not None else cls()
