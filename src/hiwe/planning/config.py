"""The planning stage's configuration: which planner, and each backend's own options.

``PlannerConfig.backend`` names the planner (``rules``, ``openai``, ``hf`` or a registered third-party name); the
options of each built-in backend live in their own dataclass under the stage's config, so the command line reads
``--planner.backend openai --planner.openai.model deepseek-reasoner --planner.openai.max_tokens 4096`` and a YAML
file ``planner: {backend: openai, openai: {model: deepseek-reasoner}}``. Only the selected backend's section is
used; every section holds only that backend's fields.

The language-model backends share one definition of their common options (:class:`LLMPlannerConfig`): the
OpenAI-compatible and the local transformers planner each extend it with their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

ResponseFormat = Literal["text", "json", "json_object", "json_schema"]
Ablation = Literal["none", "2d", "one_point", "no_obstacles"]


@dataclass(frozen=True)
class RulesPlannerConfig:
    """``rules``: the scripted, non-LLM planner (reads only the scene description and the instruction)."""

    pregrasp_height: float = 0.10
    """height of the pre-grasp above the grasp, m"""
    lift_z: float = 0.15
    """height an object is lifted to, m"""
    typical_height: float = 0.05
    """assumed object height where the points say nothing, m"""
    min_grasp_z: float = 0.015
    """lowest grasp height above the table, m"""
    place_clearance: float = 0.01
    """gap left under a placed object, m"""
    retreat_height: float = 0.10
    """retreat above the last waypoint, m"""
    obstacle_clearance: float = 0.03
    """clearance kept from obstacle points, m"""
    corridor: float = 0.08
    """half-width of the corridor checked for obstacles along a carry, m"""
    put_skill: Literal["auto", "pick_and_place", "push"] = "auto"
    """how 'put X on Y' is solved: auto pushes when the instruction says push / slide, else picks and places"""
    push_standoff: float = 0.05
    """distance behind the object where a push starts, m"""
    push_tilt_deg: float = 45.0
    """how far the fingers lean into a push from vertical, degrees (the hand trails behind the fingertips)"""


@dataclass(frozen=True)
class LLMPlannerConfig:
    """Options every language-model planner (3DLLM backend) takes."""

    response_format: ResponseFormat = "text"
    """text | json (JSON form in the prompt) | json_object (JSON mode, DeepSeek) | json_schema (structured output
    from the plan schema: vLLM, OpenAI)"""
    ablation: Ablation = "none"
    """planner ablation: none | 2d (plan in front-image pixels, then lift) | one_point | no_obstacles"""
    temperature: float | None = None
    """sampling temperature (None: the endpoint's default; greedy for hf)"""
    max_tokens: int = 8192
    """answer token limit, reasoning included (doubled, up to 4x, to retry a truncated answer)"""
    plan_retries: int = 2
    """attempts after the first for a rejected, blank or truncated answer (the error is fed back)"""
    send_seed: bool = True
    """send a seed drawn from the episode seed"""
    cache: bool = True
    """cache answers on disk, keyed by model, messages and parameters (never API keys)"""
    cache_dir: str | None = None
    """cache directory (default $HIWE_LLM_CACHE_DIR, else ~/.cache/hiwe/llm)"""
    max_points_per_object: int = 8
    """3D points per object in the prompt"""
    max_obstacle_points: int = 30
    """obstacle points in the prompt"""


@dataclass(frozen=True)
class OpenAIPlannerConfig(LLMPlannerConfig):
    """``openai``: any OpenAI-compatible chat endpoint (DeepSeek, vLLM, Ollama). The API key comes from the
    environment only."""

    model: str | None = None
    """model name at the endpoint (default $HIWE_LLM_MODEL), e.g. deepseek-reasoner"""
    base_url: str | None = None
    """endpoint (default $HIWE_LLM_BASE_URL), e.g. https://api.deepseek.com, http://localhost:8000/v1 (vLLM),
    http://localhost:11434/v1 (Ollama)"""
    api_key_env: str | None = None
    """environment variable holding the API key (default $HIWE_LLM_API_KEY, then $DEEPSEEK_API_KEY for
    deepseek.com or $OPENAI_API_KEY)"""
    timeout_s: float = 120.0
    """limit of one HTTP request, s"""
    max_retries: int = 2
    """HTTP tries after the first on 429/5xx/timeouts"""
    retry_backoff_s: float = 1.0
    """first wait between HTTP tries, s (doubles)"""


@dataclass(frozen=True)
class HFPlannerConfig(LLMPlannerConfig):
    """``hf``: a local transformers chat model (nothing is downloaded)."""

    model: str | None = None
    """model directory (default $HIWE_LLM_MODEL)"""
    device: str = "cpu"
    """torch device: cpu, cuda, cuda:1, mps"""


@dataclass(frozen=True)
class PlannerConfig:
    """The planning stage: which planner, what it is given, and each built-in backend's options."""

    backend: str = "rules"
    """planner: rules (scripted, non-LLM), openai (chat endpoint), hf (local model), or a registered name"""
    obstacles: bool = True
    """give the planner obstacle points"""
    rules: RulesPlannerConfig = field(default_factory=RulesPlannerConfig)
    openai: OpenAIPlannerConfig = field(default_factory=OpenAIPlannerConfig)
    hf: HFPlannerConfig = field(default_factory=HFPlannerConfig)

    def backend_config(self) -> object | None:
        """The selected backend's own section (None for a backend without one, e.g. a third-party planner)."""
        return getattr(self, self.backend, None) if self.backend in ("rules", "openai", "hf") else None
