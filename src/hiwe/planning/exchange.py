"""What a language-model planner exchanges with its model: one answer (:class:`Completion`), one attempt
(:class:`Attempt`) and the whole exchange of a plan call (:class:`PlanTrace`), which ``hiwe plan`` prints."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from hiwe.errors import PlanningError
from hiwe.types import Plan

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
