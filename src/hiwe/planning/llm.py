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

import typing
from abc import abstractmethod
from collections import Counter
from dataclasses import replace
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
from hiwe.planning.config import Ablation, LLMPlannerConfig, ResponseFormat
from hiwe.planning.exchange import Attempt, Completion, PlanTrace, strip_reasoning_text
from hiwe.types import Plan, SceneDescription

#: The planner ablations of the paper (Table "Ablation Study on 3DLLM"): ``none`` = the full scene; ``2d`` = plan in
#: the pointed (front) image's pixel coordinates, then lift (:mod:`hiwe.planning.image2d`); ``one_point`` = one
#: point per object, no extent; ``no_obstacles`` = no obstacle points (the same prompt as the agent's
#: ``obstacles=False``).
ABLATIONS: tuple[str, ...] = typing.get_args(Ablation)

#: How the plan is asked for: ``text`` = the line protocol after ``PLAN:``; ``json`` = the JSON form, asked in the
#: prompt only; ``json_object`` = the JSON form with the endpoint's JSON mode (DeepSeek:
#: ``response_format={"type": "json_object"}``); ``json_schema`` = the JSON form with structured output from
#: :data:`hiwe.planning.protocol.PLAN_JSON_SCHEMA` (vLLM >= 0.12, OpenAI, Ollama).
RESPONSE_FORMATS: tuple[str, ...] = typing.get_args(ResponseFormat)

#: A truncated answer is retried with twice the token limit, up to this multiple of ``max_tokens``.
MAX_TOKENS_GROWTH = 4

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

    Args:
        config: the options every language-model planner takes (:class:`hiwe.planning.config.LLMPlannerConfig`;
            a backend passes its own config, which extends it). ``send_seed`` sends a seed drawn from the
            episode's generator with each request (reproducible sampling where the server honours it);
            ``max_points_per_object`` and ``max_obstacle_points`` go to :func:`hiwe.planning.prompt.describe_scene`.

    Raises:
        ConfigError: an option out of its range (a negative retry count, a 2d ablation with a JSON format...).
    """

    #: the ``output_format`` the response formats ask for.
    _FORMAT_OF = {"text": "text", "json": "json", "json_object": "json", "json_schema": "json"}

    @classmethod
    def from_config(cls, config: object | None) -> Planner:
        """Construct from the backend's own config dataclass (None, for a backend without a section: its
        defaults)."""
        return cls() if config is None else cls(config)  # type: ignore[call-arg]

    def __init__(self, config: LLMPlannerConfig) -> None:
        c = config
        if c.response_format not in RESPONSE_FORMATS:
            raise ConfigError(f"unknown response_format {c.response_format!r}; valid: {', '.join(RESPONSE_FORMATS)}")
        if c.ablation not in ABLATIONS:
            raise ConfigError(f"unknown planner ablation {c.ablation!r}; valid: {', '.join(ABLATIONS)}")
        if c.ablation == "2d" and c.response_format != "text":
            raise ConfigError("the 2d ablation asks for the text protocol only; use response_format=text")
        if int(c.plan_retries) < 0:
            raise ConfigError(f"plan_retries must be >= 0, got {c.plan_retries}")
        if int(c.max_tokens) < 1:
            raise ConfigError(f"max_tokens must be >= 1, got {c.max_tokens}")
        if c.temperature is not None and not (np.isfinite(c.temperature) and c.temperature >= 0):
            raise ConfigError(f"temperature must be >= 0 or None, got {c.temperature}")
        if c.max_points_per_object < 1 or c.max_obstacle_points < 0:
            raise ConfigError("max_points_per_object must be >= 1 and max_obstacle_points >= 0")
        self.config = c
        self.response_format = c.response_format
        self.output_format = self._FORMAT_OF[c.response_format]
        self.ablation = c.ablation
        self.plan_retries = int(c.plan_retries)
        self.max_tokens = int(c.max_tokens)
        self.temperature = None if c.temperature is None else float(c.temperature)
        self.send_seed = bool(c.send_seed)
        self.max_points_per_object = int(c.max_points_per_object)
        self.max_obstacle_points = int(c.max_obstacle_points)
        self.cache = ResponseCache(c.cache_dir, secrets=self._secrets()) if c.cache else None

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

    def feedback(self, err: PlanningError) -> str:
        """The user message that sends a rejected answer's error back to the model (:func:`feedback_message`)."""
        return feedback_message(err, self.output_format)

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
                    f"'length'); raise --planner.<backend>.max_tokens")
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
                                 {"role": "user", "content": self.feedback(e)}]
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
    err = type(last)(f"{prefix}no valid plan in {n} attempt{'s' if n != 1 else ''}; the last one: {last}",
                     step=last.step, line=last.line)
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
