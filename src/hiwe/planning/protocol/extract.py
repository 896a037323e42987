"""Finding the plan in a model's answer: ``<think>`` reasoning, a ``PLAN:`` line, ``` fences, JSON or text.

See :mod:`hiwe.planning.protocol` for the rules.
"""

from __future__ import annotations

import re

from hiwe.errors import PlanParseError

_THINK_OPEN = re.compile(r"<think>", re.IGNORECASE)
_THINK_CLOSE = re.compile(r"</think>", re.IGNORECASE)
_MARKER_RE = re.compile(r"\s*(?:#+\s*)?(?:\*\*)?\s*plan\s*:\s*(?:\*\*)?\s*", re.IGNORECASE)
_FENCE_RE = re.compile(r"\s*```\s*([A-Za-z0-9_+-]*)\s*")


def _blank_out(text: str, start: int, end: int) -> str:
    """Replace text[start:end] by its newlines only, so that line numbers stay those of the raw answer."""
    return text[:start] + "\n" * text.count("\n", start, end) + text[end:]


def _strip_reasoning(text: str) -> str:
    closes = list(_THINK_CLOSE.finditer(text))
    if closes:  # everything up to the last </think> is reasoning (R1 often omits the opening tag)
        text = _blank_out(text, 0, closes[-1].end())
    m = _THINK_OPEN.search(text)
    if m:
        raise PlanParseError("the answer has a <think> block that is never closed, so it holds no plan")
    return text


def extract_plan_body(text: str) -> tuple[str, list[tuple[int, str]]]:
    """Locate the plan in a model's answer.

    Args:
        text: the answer, verbatim.

    Returns:
        ``(form, lines)``: form is ``"json"`` or ``"text"``; lines are ``(line_number, line)`` pairs of the plan
        body, numbered from 1 in the raw answer.

    Raises:
        PlanParseError: more than one ``PLAN:`` line, more than one fence, an unclosed fence.
    """
    text = _strip_reasoning(text.replace("\r\n", "\n").replace("\r", "\n"))
    lines = list(enumerate(text.split("\n"), start=1))
    markers = [i for i, (_, ln) in enumerate(lines) if _MARKER_RE.fullmatch(ln)]
    if len(markers) > 1:
        nums = ", ".join(str(lines[i][0]) for i in markers)
        raise PlanParseError(f"the answer has {len(markers)} 'PLAN:' lines (lines {nums}); write exactly one")
    if markers:
        at = markers[0]
        fences = [i for i, (_, ln) in enumerate(lines) if _FENCE_RE.fullmatch(ln)]
        before = [i for i in fences if i < at]
        if len(before) % 2 == 1:  # the PLAN: line is inside a fence: the plan runs to that fence's end
            lang = _FENCE_RE.fullmatch(lines[before[-1]][1]).group(1).lower()
            closing = next((i for i in fences if i > at), None)
            if closing is None:
                num = lines[before[-1]][0]
                raise PlanParseError(f"the ``` fence opened on line {num} is never closed", line=num)
            return _form(lang, lines[at + 1 : closing]), lines[at + 1 : closing]
    region = lines[markers[0] + 1 :] if markers else lines

    blocks: list[tuple[str, list[tuple[int, str]]]] = []
    open_at: int | None = None
    lang = ""
    for k, (num, ln) in enumerate(region):
        m = _FENCE_RE.fullmatch(ln)
        if not m:
            continue
        if open_at is None:
            open_at, lang = k, m.group(1).lower()
        elif m.group(1):
            raise PlanParseError(f"line {num}: a ``` fence opens inside another; close the first fence", line=num)
        else:
            blocks.append((lang, region[open_at + 1 : k]))
            open_at = None
    if open_at is not None:
        num = region[open_at][0]
        raise PlanParseError(f"the ``` fence opened on line {num} is never closed", line=num)
    if len(blocks) > 1:
        raise PlanParseError(
            f"the answer has {len(blocks)} ``` fenced blocks where the plan could be; put the plan in exactly one",
        )
    if blocks:
        lang, body = blocks[0]
    else:
        lang, body = "", region
    return _form(lang, body), body


def _form(lang: str, body: list[tuple[int, str]]) -> str:
    """``"json"`` when the fence is tagged json or the body starts with ``{``, else ``"text"``."""
    first = next((ln.strip() for _, ln in body if ln.strip()), "")
    return "json" if lang == "json" or first.startswith("{") else "text"
