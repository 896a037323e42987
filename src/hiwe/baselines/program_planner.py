"""A language model that writes *programs* instead of plans, on any 3DLLM planner backend.

:class:`ProgramPlanner` wraps the selected language-model planner (``--planner.backend openai`` or ``hf`` with its
section's options): the same client, endpoint retries, response cache and plan-level retries with the error fed
back (:meth:`hiwe.planning.llm.LLMPlanner.plan_with_trace`); only the prompt (:meth:`messages`), what an answer
becomes (:meth:`parse_answer`: the program is run in the restricted interpreter and its actions become a plan) and
the feedback wording differ. A baseline subclasses it with its prompt and primitives.
"""

from __future__ import annotations

import re
from typing import Any

from hiwe.baselines.interpreter import InterpreterLimits
from hiwe.errors import ConfigError, PlanningError, ProgramSyntaxError
from hiwe.planning.exchange import Completion, strip_reasoning_text
from hiwe.planning.llm import LLMPlanner

_FENCE = re.compile(r"```[ \t]*(?:python|py)?[ \t]*\n(.*?)```", re.DOTALL | re.IGNORECASE)


def extract_program(content: str) -> str:
    """The program in a model's answer: the fenced code blocks (```python ... ```) joined, or else the whole answer
    without its reasoning.

    Raises:
        ProgramSyntaxError: the answer holds no code.
    """
    text = strip_reasoning_text(content)
    blocks = _FENCE.findall(text)
    program = "\n".join(b.strip("\n") for b in blocks) if blocks else text.strip()
    if not program.strip():
        raise ProgramSyntaxError("the answer holds no program")
    return program


def require_language_model(method: str, planner_cls: type, name: str) -> None:
    """Refuse a planner backend that is no language model for the program baseline ``method`` (the agent's and
    the evaluation preset's check, before anything runs).

    Raises:
        ConfigError: ``planner_cls`` is not an :class:`~hiwe.planning.llm.LLMPlanner`.
    """
    if not issubclass(planner_cls, LLMPlanner):
        raise ConfigError(f"the {method} baseline writes programs with a language model: choose --planner.backend "
                          f"openai or hf (and its options); planner {name!r} writes no programs")


class ProgramPlanner(LLMPlanner):
    """An LLM planner backend (``inner``) asked for programs; subclasses define the prompt and the primitives.

    Args:
        inner: the language-model planner whose client, cache and retries are used (an
            :class:`~hiwe.planning.llm.LLMPlanner`: ``openai`` or ``hf``).
        limits: the restricted interpreter's limits for every program.

    Raises:
        ConfigError: ``inner`` is not a language-model planner, or asks for a JSON response format or an ablation
            (programs are text, and the planner ablations are the 3DLLM's).
    """

    #: the baseline's name (part of the cache key, so that a plan and a program answer never mix).
    method: str = ""

    def __init__(self, inner: object, limits: InterpreterLimits | None = None) -> None:
        require_language_model(self.method, type(inner), getattr(inner, "name", repr(inner)))
        if inner.response_format != "text" or inner.ablation != "none":
            raise ConfigError(f"the {self.method} baseline asks for a program as text: use "
                              f"--planner.{inner.name}.response_format text and ablation none")
        self.__dict__.update(inner.__dict__)  # its options, cache and counters; its client stays with it
        self._inner = inner
        self.name = inner.name
        self.limits = limits or InterpreterLimits()
        self.programs: list[str] = []
        """every program parsed in the current call, in order (the last one is the one that ran to the end)"""
        self.printed: list[str] = []

    @property
    def model_name(self) -> str:  # type: ignore[override]
        return self._inner.model_name

    def _generate(self, messages: list[dict[str, str]], params: dict[str, Any]) -> Completion:
        return self._inner._generate(messages, params)

    def _cache_identity(self) -> dict[str, Any]:
        return {**self._inner._cache_identity(), "method": self.method}

    def _secrets(self) -> tuple[str, ...]:
        return self._inner._secrets()

    @property
    def reads_image(self) -> bool:  # type: ignore[override]
        return False

    def feedback(self, err: PlanningError) -> str:
        """The error of a refused or failed program, sent back for a corrected one."""
        return (f"Your program was stopped and none of its actions were executed: {type(err).__name__}: {err}\n"
                f"Correct it and write the whole program again, only code, using only the functions of the "
                f"system prompt.")

    def _who(self) -> str:
        return f"{self.method} (planner {self.name}, model {self.model_name})"
