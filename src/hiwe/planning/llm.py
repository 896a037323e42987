"""The 3DLLM planner: a language model reads the textual 3D scene and the instruction and writes the plan.

:class:`LLMPlanner` holds everything that does not depend on where the model runs; a backend subclass only sends
chat messages and returns a :class:`Completion` (:mod:`hiwe.planning.openai_chat`: any OpenAI-compatible endpoint;
:mod:`hiwe.planning.hf`: a local transformers model). One :meth:`LLMPlanner.plan` call:

1. **Prompt.** :func:`hiwe.planning.prompt.build_messages` (the system prompt teaches the plan protocol with a
   worked example; the user message holds the scene and the instruction), after the ablation's change to the scene
   (:func:`ablate_scene`); the ``2d`` ablation uses :func:`hiwe.planning.image2d.build_messages_2d` instead.
2. **Answer.** The backend's completion, through the :class:`~hiwe.planning.cache.ResponseCache` (on by default,
   ``cache=False`` turns it off). Reasoning (``reasoning_content``, ``reasoning`` or a ``<think>`` block) is kept
   for the trace and never sent back.
3. **Parse and validate.** :func:`hiwe.planning.protocol.parse_plan`: tolerant of reasoning text, code fences, a
   ``PLAN:`` line and the JSON form, strict on content (the workspace, at most 20 waypoints, finite numbers, known
   object names, a grasp followed by ``close``). The answer is data: parsed, never executed.
4. **Retry, bounded.** ``plan_retries`` more attempts (default 2) after the first:

   - a rejected plan: the answer (without its reasoning) and a user message holding the validation error
     (``str(err)``, which names the step and line) are appended, and the model answers again;
   - a blank answer (DeepSeek's JSON mode returns one when its JSON would be invalid): asked again;
   - a truncated answer (``finish_reason == "length"``): never parsed; asked again with twice the token limit
     (at most 4x ``max_tokens``).

   When every attempt fails, the last error's type is raised (:class:`~hiwe.errors.PlanParseError`,
   :class:`~hiwe.errors.OutOfWorkspaceError`, :class:`~hiwe.errors.LLMTruncatedError`, ...), its message saying
   how many attempts were made. Endpoint failures (HTTP errors, timeouts) are the backend's retries and raise
   :class:`~hiwe.errors.LLMError` subclasses.

:meth:`LLMPlanner.plan_with_trace` returns the whole exchange (:class:`PlanTrace`), which ``hiwe plan`` prints.
"""

from __future__ import annotations

import re
from abc import abstractmethod
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hiwe.errors import (
    ConfigError,
    LLMEmptyAnswerError,
    LLMError,
    LLMTruncatedError,
    PlanningError,
)
from hiwe.planning.base import Planner
from hiwe.planning.cache import ResponseCache, canonical_json
from hiwe.types import Plan, SceneDescription

#: The planner ablations of the paper (Table "Ablation Study on 3DLLM"): ``none`` = the full scene; ``2d`` = plan in
#: the pointed (front) image's pixel coordinates, then lift (:mod:`hiwe.planning.image2d`); ``one_point`` = one
#: point per object, no extent; ``no_obstacles`` = no obstacle points (the same prompt as the agent's
#: ``obstacles=False``).
ABLATIONS = ("none", "2d", "one_point", "no_obstacles")

#: How the plan is asked for: ``text`` = the line protocol after ``PLAN:``; ``json`` = the JSON form, asked in the
#: prompt only; ``json_object`` = the JSON form with the endpoint's JSON mode (DeepSeek:
#: ``response_format={"type": "json_object"}``); ``json_schema`` = the JSON form with structured output from
#: :data:`hiwe.planning.protocol.PLAN_JSON_SCHEMA` (vLLM >= 0.12, OpenAI, Ollama).
RESPONSE_FORMATS = ("text", "json", "json_object", "json_schema")

#: A truncated answer is retried with twice the token limit, up to this multiple of ``max_tokens``.
MAX_TOKENS_GROWTH = 4

_THINK_RE = re.compile(r"<think>(.*?)</think>", re.IGNORECASE | re.DOTALL)
_THINK_CLOSE_RE = re.compile(r"</think>", re.IGNORECASE)


@dataclass(frozen=True)
class Completion:
    """One answer of a language model.

    Attributes:
        content: the answer text (``""`` when blank).
        reasoning: the chain of thought the endpoint returned beside the content (``reasoning_content`` of
            DeepSeek, ``reasoning`` of vLLM), or ``""``; a ``<think>`` block inside ``content`` stays there.
        finish_reason: ``"stop"``, ``"length"`` (cut at the token limit), or what the backend said.
        model: the model that answered, as the backend names it.
        usage: token counts, as the backend reports them (may be empty).
        cached: True when it came from the response cache.
    """

    content: str
    reasoning: str = ""
    finish_reason: str = "stop"
    model: str = ""
    usage: dict[str, int] = field(default_factory=dict)
    cached: bool = False

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the cache (``cached`` left out)."""
        return {"content": self.content, "reasoning": self.reasoning, "finish_reason": self.finish_reason,
                "model": self.model, "usage": dict(self.usage)}

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, cached: bool = False) -> Completion:
        return cls(content=str(d.get("content") or ""), reasoning=str(d.get("reasoning") or ""),
                   finish_reason=str(d.get("finish_reason") or "stop"), model=str(d.get("model") or ""),
                   usage=dict(d.get("usage") or {}), cached=cached)

    @property
    def all_reasoning(self) -> str:
        """The reasoning field, else the text of the answer's ``<think>`` blocks (or before a lone ``</think>``)."""
        if self.reasoning.strip():
            return self.reasoning.strip()
        blocks = [b.strip() for b in _THINK_RE.findall(self.content)]
        if not blocks and _THINK_CLOSE_RE.search(self.content):
            blocks = [_THINK_CLOSE_RE.split(self.content)[0].strip()]
        return "\n\n".join(b for b in blocks if b)


@dataclass(frozen=True)
class Attempt:
    """One request and its answer.

    Attributes:
        messages: the chat messages sent (roles ``system`` / ``user`` / ``assistant``, content only).
        params: the generation parameters sent (``max_tokens``, ``temperature``, ``seed``, ``response_format``).
        completion: the answer.
        error: why the answer was not accepted (``"TypeName: message"``), or ``""`` for the accepted one.
    """

    messages: tuple[dict[str, str], ...]
    params: dict[str, Any]
    completion: Completion
    error: str = ""


@dataclass(frozen=True)
class PlanTrace:
    """The whole exchange of one :meth:`LLMPlanner.plan_with_trace` call.

    Attributes:
        planner: the backend's registry name.
        model: the model (name at the endpoint, or model directory).
        ablation: one of :data:`ABLATIONS`.
        messages: the first prompt (system + user).
        attempts: every request, in order.
        plan: the accepted plan (world frame; for ``2d``, already lifted), or None.
        error: the error :meth:`LLMPlanner.plan` raises, or None.
    """

    planner: str
    model: str
    ablation: str
    messages: tuple[dict[str, str], ...]
    attempts: tuple[Attempt, ...]
    plan: Plan | None
    error: PlanningError | None


def strip_reasoning_text(content: str) -> str:
    """``content`` without its ``<think>`` reasoning (everything up to the last ``</think>``), stripped."""
    closes = list(_THINK_CLOSE_RE.finditer(content))
    return (content[closes[-1].end():] if closes else content).strip()


def ablate_scene(scene: SceneDescription, ablation: str) -> SceneDescription:
    """The scene a planner reads under ``ablation`` (see :data:`ABLATIONS`).

    ``one_point``: each object keeps the one point nearest its bounding-box centre
    (:func:`hiwe.planning.prompt.subsample_points` with k = 1), with that point as centre and zero extent.
    ``no_obstacles``: no obstacle points. ``none`` and ``2d``: unchanged (``2d`` changes how the scene is written).
    """
    from hiwe.planning.prompt import subsample_points
    from hiwe.types import SceneObject

    if ablation not in ABLATIONS:
        raise ConfigError(f"unknown planner ablation {ablation!r}; valid: {', '.join(ABLATIONS)}")
    if ablation == "no_obstacles":
        return replace(scene, obstacles=np.zeros((0, 3)))
    if ablation == "one_point":
        objs = []
        for o in scene.objects:
            p = subsample_points(np.asarray(o.points, dtype=float).reshape(-1, 3), 1)
            objs.append(SceneObject(name=o.name, points=p, center=p[0].copy(), extent=np.zeros(3)))
        return replace(scene, objects=tuple(objs))
    return scene


def feedback_message(err: PlanningError, output_format: str) -> str:
    """The user message that sends a rejected plan's validation error back to the model."""
    form = ("one JSON object {\"steps\": [...]}" if output_format == "json"
            else "the line PLAN: and then the steps")
    return (f"Your plan was rejected and nothing was executed: {err}\n"
            f"Correct this and write the whole plan again, exactly in the format of the system prompt ({form}).")


class LLMPlanner(Planner):
    """The 3DLLM planner, independent of where the model runs (a backend implements :meth:`_generate`).

    Args (keyword only):
        response_format: one of :data:`RESPONSE_FORMATS`.
        ablation: one of :data:`ABLATIONS`.
        plan_retries: attempts after the first (>= 0) for a rejected, blank or truncated answer.
        max_tokens: the answer's token limit (reasoning included, for reasoning models); grows for a retry of a
            truncated answer.
        temperature: sampling temperature, or None for the backend's default (greedy for ``hf``).
        cache: use the response cache.
        cache_dir: the cache's directory (default :func:`hiwe.planning.cache.default_cache_dir`).
        send_seed: send a seed drawn from the episode's generator with each request (reproducible sampling where
            the server honours it).
        max_points_per_object, max_obstacle_points: passed to :func:`hiwe.planning.prompt.describe_scene`.
    """

    #: the ``output_format`` the response formats ask for.
    _FORMAT_OF = {"text": "text", "json": "json", "json_object": "json", "json_schema": "json"}

    def __init__(
        self,
        *,
        response_format: str = "text",
        ablation: str = "none",
        plan_retries: int = 2,
        max_tokens: int = 8192,
        temperature: float | None = None,
        cache: bool = True,
        cache_dir: str | None = None,
        send_seed: bool = True,
        max_points_per_object: int = 8,
        max_obstacle_points: int = 30,
    ) -> None:
        if response_format not in RESPONSE_FORMATS:
            raise ConfigError(f"unknown response_format {response_format!r}; valid: {', '.join(RESPONSE_FORMATS)}")
        if ablation not in ABLATIONS:
            raise ConfigError(f"unknown planner ablation {ablation!r}; valid: {', '.join(ABLATIONS)}")
        if ablation == "2d" and response_format != "text":
            raise ConfigError("the 2d ablation asks for the text protocol only; use response_format=text")
        if int(plan_retries) < 0:
            raise ConfigError(f"plan_retries must be >= 0, got {plan_retries}")
        if int(max_tokens) < 1:
            raise ConfigError(f"max_tokens must be >= 1, got {max_tokens}")
        if temperature is not None and not (np.isfinite(temperature) and temperature >= 0):
            raise ConfigError(f"temperature must be >= 0 or None, got {temperature}")
        if max_points_per_object < 1 or max_obstacle_points < 0:
            raise ConfigError("max_points_per_object must be >= 1 and max_obstacle_points >= 0")
        self.response_format = response_format
        self.output_format = self._FORMAT_OF[response_format]
        self.ablation = ablation
        self.plan_retries = int(plan_retries)
        self.max_tokens = int(max_tokens)
        self.temperature = None if temperature is None else float(temperature)
        self.send_seed = bool(send_seed)
        self.max_points_per_object = int(max_points_per_object)
        self.max_obstacle_points = int(max_obstacle_points)
        self.cache = ResponseCache(cache_dir, secrets=self._secrets()) if cache else None

    @property
    def reads_image(self) -> bool:  # type: ignore[override]
        """The ``2d`` ablation plans in the pointed image (it is given an :class:`~hiwe.types.ImageScene`)."""
        return self.ablation == "2d"

    # -- what a backend provides -----------------------------------------------------------------------------------

    @property
    @abstractmethod
    def model_name(self) -> str:
        """The model, as shown to users (a name at the endpoint, or a directory)."""

    @abstractmethod
    def _generate(self, messages: list[dict[str, str]], params: dict[str, Any]) -> Completion:
        """Send ``messages`` with generation ``params`` (``max_tokens``, ``temperature`` or None, ``seed`` or None,
        ``response_format`` or None) and return the answer; endpoint failures raise :class:`LLMError`."""

    def _cache_identity(self) -> dict[str, Any]:
        """What, besides messages and parameters, decides the answer (backend and model); part of the cache key."""
        return {"backend": self.name, "model": self.model_name}

    def _secrets(self) -> tuple[str, ...]:
        """Strings the cache must never store (a backend's API key)."""
        return ()

    # -- the plan --------------------------------------------------------------------------------------------------

    def messages(self, scene: SceneDescription) -> list[dict[str, str]]:
        """The first prompt for ``scene`` under this planner's ablation and response format."""
        seen = ablate_scene(scene, self.ablation)
        if self.ablation == "2d":
            from hiwe.planning.image2d import build_messages_2d

            return build_messages_2d(seen, max_points_per_object=self.max_points_per_object,
                                     max_obstacle_points=self.max_obstacle_points)
        from hiwe.planning.prompt import build_messages

        return build_messages(seen, output_format=self.output_format,  # type: ignore[arg-type]
                              max_points_per_object=self.max_points_per_object,
                              max_obstacle_points=self.max_obstacle_points)

    def parse_answer(self, content: str, scene: SceneDescription) -> Plan:
        """The validated plan in ``content`` (world frame; a ``2d`` plan is lifted first).

        Raises:
            PlanningError: the typed error of :func:`hiwe.planning.protocol.parse_plan` (or of the 2D lifting).
        """
        names = [o.name for o in scene.objects]
        if self.ablation == "2d":
            from hiwe.planning.image2d import parse_and_lift

            return parse_and_lift(content, scene, object_names=names)
        from hiwe.planning.protocol import MAX_WAYPOINTS, parse_plan

        return parse_plan(content, scene.workspace, max_waypoints=MAX_WAYPOINTS, object_names=names)

    def _response_format_param(self) -> dict[str, Any] | None:
        if self.response_format == "json_object":
            return {"type": "json_object"}
        if self.response_format == "json_schema":
            from hiwe.planning.protocol import json_schema_response_format

            return json_schema_response_format()
        return None

    def _complete(self, messages: list[dict[str, str]], params: dict[str, Any], repeat: int) -> Completion:
        """:meth:`_generate` through the cache (``repeat`` = earlier identical requests in this plan)."""
        key = None
        if self.cache is not None:
            key = {**self._cache_identity(), "messages": messages, "params": params, "repeat": repeat}
            hit = self.cache.get(key)
            if hit is not None:
                return Completion.from_dict(hit, cached=True)
        c = self._generate(messages, params)
        if self.cache is not None and key is not None:
            try:
                self.cache.put(key, c.to_dict())
            except ValueError:  # the answer echoes an API key: it is used, but never written to disk
                pass
        return c

    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        """Plan for ``scene.instruction`` (see the module docstring for the steps and the retries).

        Raises:
            PlanningError: no valid plan within the attempts (the last answer's typed error), or
                :class:`~hiwe.errors.LLMError` when the backend fails.
        """
        trace = self.plan_with_trace(scene, rng=rng)
        if trace.error is not None:
            raise trace.error
        assert trace.plan is not None
        return trace.plan

    def plan_with_trace(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> PlanTrace:
        """Like :meth:`plan`, but returns the whole exchange; a failure is in ``trace.error`` (not raised).

        A backend failure (:class:`~hiwe.errors.LLMError` after the backend's own retries: endpoint error, timeout)
        ends the call at once; blank, truncated and rejected answers take the plan-level retries.
        """
        first = self.messages(scene)
        conversation = [dict(m) for m in first]
        seed = int(rng.integers(2**31)) if (rng is not None and self.send_seed) else None
        max_tokens = self.max_tokens
        attempts: list[Attempt] = []
        repeats: Counter[str] = Counter()
        last: PlanningError | None = None
        n = 1 + self.plan_retries
        for _ in range(n):
            params = {"max_tokens": max_tokens, "temperature": self.temperature, "seed": seed,
                      "response_format": self._response_format_param()}
            sig = canonical_json([conversation, params])
            sent = tuple(dict(m) for m in conversation)
            try:
                c = self._complete([dict(m) for m in conversation], params, repeats[sig])
            except LLMError as e:  # the backend's own retries are spent: no plan-level retry
                return PlanTrace(self.name, self.model_name, self.ablation, tuple(first), tuple(attempts), None, e)
            repeats[sig] += 1
            if c.finish_reason == "length":
                last = LLMTruncatedError(
                    f"{self._who()}: the answer was cut at the token limit (max_tokens={max_tokens}, finish_reason "
                    f"'length'); raise --planner.max_tokens")
                attempts.append(Attempt(sent, params, c, _describe_error(last)))
                max_tokens = min(2 * max_tokens, MAX_TOKENS_GROWTH * self.max_tokens)
                continue
            if not strip_reasoning_text(c.content):
                last = LLMEmptyAnswerError(
                    f"{self._who()}: the answer has no content (finish_reason {c.finish_reason!r})"
                    + (" after its reasoning" if c.all_reasoning else "")
                    + ("; DeepSeek's JSON mode answers blank when its JSON would be invalid"
                       if self.response_format == "json_object" else ""))
                attempts.append(Attempt(sent, params, c, _describe_error(last)))
                continue
            try:
                plan = self.parse_answer(c.content, scene)
            except PlanningError as e:
                last = e
                attempts.append(Attempt(sent, params, c, _describe_error(e)))
                # Only the answer goes back, never its reasoning (DeepSeek refuses reasoning_content in the input).
                conversation += [{"role": "assistant", "content": strip_reasoning_text(c.content)},
                                 {"role": "user", "content": feedback_message(e, self.output_format)}]
                continue
            attempts.append(Attempt(sent, params, c, ""))
            return PlanTrace(self.name, self.model_name, self.ablation, tuple(first), tuple(attempts), plan, None)
        assert last is not None
        return PlanTrace(self.name, self.model_name, self.ablation, tuple(first), tuple(attempts), None,
                         _exhausted(last, n, self._who()))

    def _who(self) -> str:
        return f"planner {self.name} (model {self.model_name})"


def _describe_error(e: Exception) -> str:
    return f"{type(e).__name__}: {e}"


def _exhausted(last: PlanningError, n: int, who: str) -> PlanningError:
    """``last``'s type, its message prefixed with the number of attempts; ``step`` / ``line`` kept."""
    prefix = "" if isinstance(last, LLMError) else f"{who}: "
    err = type(last)(f"{prefix}no valid plan in {n} attempt{'s' if n != 1 else ''}; the last one: {last}")
    err.step, err.line = last.step, last.line
    err.__cause__ = last
    return err


__all__ = [
    "ABLATIONS",
    "RESPONSE_FORMATS",
    "Attempt",
    "Completion",
    "LLMPlanner",
    "PlanTrace",
    "ablate_scene",
    "feedback_message",
    "strip_reasoning_text",
]
