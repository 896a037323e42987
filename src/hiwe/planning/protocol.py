"""The plan protocol: how a planner (a language model, or the scripted ``rules`` baseline) writes a plan.

A plan is an ordered list of *steps*; each step is a waypoint (``move``) or a gripper command (``open`` /
``close``). It comes in two equivalent forms, both parsed by :func:`parse_plan` into a :class:`hiwe.types.Plan`.

**Text form** (one step per line; ``#`` starts a comment; blank lines ignored)::

    open
    move 0.450 0.100 0.150 approach=down yaw=0
    move 0.450 0.100 0.025 approach=down yaw=0 linear grasp="red block"
    close
    move 0.450 0.100 0.250 linear

``move X Y Z [approach=DIR] [yaw=DEG] [linear] [grasp="OBJECT"]``:

- ``X Y Z``: the tool-centre-point (TCP, midway between the fingertip pads) position in the world frame = robot
  base frame, metres; x forward (away from the robot), y left, z up, table top at z = 0. The three numbers may
  be separated by spaces and/or commas and may be wrapped in ``( )`` or ``[ ]``.
- ``approach=DIR``: the gripper's approach axis (where the fingers point), a name of
  :data:`hiwe.geometry.rotations.APPROACH_DIRECTIONS` (``down up forward backward left right``) or a vector
  ``approach=(0,0,-1)`` (any non-zero length; it is normalised). Omitted = keep the current orientation.
- ``yaw=DEG``: degrees about the approach axis, as :func:`hiwe.geometry.rotations.gripper_rotation` defines it
  (approach ``down``: yaw 0 closes the fingers along world y, yaw 90 along world x). Needs ``approach``.
- ``linear``: move the TCP along a straight line (contact moves: final approach, lift, place, push).
- ``grasp="OBJECT"``: this waypoint grasps the scene object so named; the next step must be ``close``.

Gripper commands: ``open``, ``close`` (also written ``gripper open`` / ``gripper close``). Keywords are
case-insensitive. A step may carry a list marker (``-``, ``*``, ``3.``, ``3)``) before its command.

**JSON form** (``PLAN_JSON_SCHEMA`` states it for endpoints with structured output)::

    {"steps": [{"gripper": "open"},
               {"move": [0.45, 0.1, 0.15], "approach": "down", "yaw": 0, "linear": false, "grasp": null}, ...]}

**Where the plan is in an answer.** ``<think>...</think>`` reasoning is dropped. If a line ``PLAN:`` is present
(at most one), the plan is what follows it (to the end of its fence if that line is inside one); if the remaining
text holds one ``` fence, the plan is the fence's content and text around the fence is ignored; otherwise every
remaining non-blank line must be a step. More than one ``PLAN:`` line or more than one fence is ambiguous and
raises. The body is JSON when its fence is tagged ``json`` or it starts with ``{``.

**Never guessing.** Any malformed, ambiguous or rule-breaking plan raises a typed error from
:mod:`hiwe.errors` whose message names the 1-based step (and, in the text form, the line) and says how to fix
it. Errors carry ``err.step`` (1-based step number or None) and ``err.line`` (1-based line in the raw answer or
None) as attributes.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable
from typing import Any

import numpy as np

from hiwe.errors import (
    NonFiniteValueError,
    OutOfWorkspaceError,
    PlanningError,
    PlanParseError,
    PlanValidationError,
    TooManyWaypointsError,
    UnknownCommandError,
)
from hiwe.geometry.rotations import APPROACH_DIRECTIONS
from hiwe.types import GripperCommand, Plan, PlanStep, Waypoint, Workspace

#: The paper's cap on the number of waypoints in one plan.
MAX_WAYPOINTS = 20

_NUMBER_SCHEMA: dict[str, Any] = {"type": "number"}

#: JSON Schema (draft 2020-12 subset accepted by vLLM's json_schema and OpenAI's strict structured outputs) of
#: the JSON form. The waypoint cap, finiteness, the workspace and the grasp-then-close rule are checked by
#: :func:`parse_plan`, not by the schema.
PLAN_JSON_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {
        "steps": {
            "type": "array",
            "minItems": 1,
            "items": {
                "anyOf": [
                    {
                        "type": "object",
                        "description": "An end-effector waypoint.",
                        "properties": {
                            "move": {
                                "type": "array",
                                "description": "TCP position [x, y, z], world (robot base) frame, metres.",
                                "items": _NUMBER_SCHEMA,
                                "minItems": 3,
                                "maxItems": 3,
                            },
                            "approach": {
                                "description": "Approach direction: a name, a 3-vector, or null to keep the current.",
                                "anyOf": [
                                    {"type": "string", "enum": list(APPROACH_DIRECTIONS)},
                                    {"type": "array", "items": _NUMBER_SCHEMA, "minItems": 3, "maxItems": 3},
                                    {"type": "null"},
                                ],
                            },
                            "yaw": {
                                "description": "Degrees about the approach axis, or null to keep the current.",
                                "type": ["number", "null"],
                            },
                            "linear": {"type": "boolean", "description": "Straight-line TCP motion."},
                            "grasp": {
                                "description": "Name of the object grasped here (next step must close), or null.",
                                "type": ["string", "null"],
                            },
                        },
                        "required": ["move", "approach", "yaw", "linear", "grasp"],
                        "additionalProperties": False,
                    },
                    {
                        "type": "object",
                        "description": "A gripper command.",
                        "properties": {"gripper": {"type": "string", "enum": ["open", "close"]}},
                        "required": ["gripper"],
                        "additionalProperties": False,
                    },
                ]
            },
        }
    },
    "required": ["steps"],
    "additionalProperties": False,
}


def json_schema_response_format(name: str = "hiwe_plan", *, strict: bool = True) -> dict[str, Any]:
    """The ``response_format`` argument of an OpenAI-compatible chat completion that enforces the JSON form.

    Works with vLLM (>= 0.12) and OpenAI structured outputs:
    ``client.chat.completions.create(..., response_format=json_schema_response_format())``.
    """
    return {"type": "json_schema", "json_schema": {"name": name, "schema": PLAN_JSON_SCHEMA, "strict": strict}}


_STEP_SYNTAX = 'a step is "move X Y Z [approach=DIR] [yaw=DEG] [linear] [grasp=\\"OBJECT\\"]", "open" or "close"'


# ---------------------------------------------------------------------------------------------------------------
# errors


def _err(cls: type[PlanningError], msg: str, step: int | None = None, line: int | None = None) -> PlanningError:
    """Build an error of class ``cls`` with ``step`` / ``line`` attributes (1-based, or None)."""
    e = cls(msg)
    e.step = step  # type: ignore[attr-defined]
    e.line = line  # type: ignore[attr-defined]
    return e


class _Where:
    """Where a step is: its 1-based step number and, for the text form, its line; formats message prefixes."""

    def __init__(self, step: int, line: int | None = None, text: str | None = None) -> None:
        self.step, self.line, self.text = step, line, text

    def __str__(self) -> str:
        if self.line is None:
            return f"step {self.step}"
        shown = self.text if self.text is not None and len(self.text) <= 80 else (self.text or "")[:77] + "..."
        return f"step {self.step} (line {self.line}: {shown!r})"

    def fail(self, cls: type[PlanningError], why: str) -> PlanningError:
        return _err(cls, f"{self}: {why}", self.step, self.line)


# ---------------------------------------------------------------------------------------------------------------
# numbers and values

_NUM_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE_RE = re.compile(r"[+-]?(?:nan|inf(?:inity)?)", re.IGNORECASE)


def _number(tok: str, what: str, where: _Where) -> float:
    """A finite float from a plain decimal token (no units, no underscores, no nan/inf)."""
    tok = tok.strip()
    if _NONFINITE_RE.fullmatch(tok):
        raise where.fail(NonFiniteValueError, f"{what} is {tok}; every number must be finite")
    if not _NUM_RE.fullmatch(tok):
        raise where.fail(
            PlanParseError, f"{what} {tok!r} is not a number; write plain decimals (metres, degrees) without units"
        )
    v = float(tok)
    if not math.isfinite(v):
        raise where.fail(NonFiniteValueError, f"{what} {tok} overflows to infinity; every number must be finite")
    return v


def _json_number(v: Any, what: str, where: _Where) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise where.fail(PlanParseError, f"{what} must be a number, got {json.dumps(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise where.fail(NonFiniteValueError, f"{what} is {v}; every number must be finite")
    return v


def _approach_vector(v: Iterable[float], where: _Where) -> np.ndarray:
    a = np.asarray(list(v), dtype=float)
    n = float(np.linalg.norm(a))
    if n < 1e-9:
        raise where.fail(PlanValidationError, "approach vector has zero length; give a direction such as (0,0,-1)")
    return a / n


def _approach_name(name: str, where: _Where) -> np.ndarray:
    key = name.strip().lower()
    if key not in APPROACH_DIRECTIONS:
        raise where.fail(
            PlanParseError,
            f"unknown approach direction {name!r}; use one of {', '.join(APPROACH_DIRECTIONS)} or a vector (x,y,z)",
        )
    return np.array(APPROACH_DIRECTIONS[key], dtype=float)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------------------------------------------
# finding the plan in an answer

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
        raise _err(PlanParseError, "the answer has a <think> block that is never closed, so it holds no plan")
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
        raise _err(PlanParseError, f"the answer has {len(markers)} 'PLAN:' lines (lines {nums}); write exactly one")
    if markers:
        at = markers[0]
        fences = [i for i, (_, ln) in enumerate(lines) if _FENCE_RE.fullmatch(ln)]
        before = [i for i in fences if i < at]
        if len(before) % 2 == 1:  # the PLAN: line is inside a fence: the plan runs to that fence's end
            lang = _FENCE_RE.fullmatch(lines[before[-1]][1]).group(1).lower()
            closing = next((i for i in fences if i > at), None)
            if closing is None:
                num = lines[before[-1]][0]
                raise _err(PlanParseError, f"the ``` fence opened on line {num} is never closed", line=num)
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
            raise _err(PlanParseError, f"line {num}: a ``` fence opens inside another; close the first fence", line=num)
        else:
            blocks.append((lang, region[open_at + 1 : k]))
            open_at = None
    if open_at is not None:
        num = region[open_at][0]
        raise _err(PlanParseError, f"the ``` fence opened on line {num} is never closed", line=num)
    if len(blocks) > 1:
        raise _err(
            PlanParseError,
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


# ---------------------------------------------------------------------------------------------------------------
# text form

_OPTION_RE = re.compile(
    r"""[\s,]*(?P<key>[A-Za-z_]+)\s*=\s*
        (?P<value>"[^"]*"|'[^']*'|\([^()]*\)|\[[^\[\]]*\]|[^\s,"'()\[\]]+)""",
    re.VERBOSE,
)
_FLAG_RE = re.compile(r"[\s,]*(?P<flag>[A-Za-z_]+)(?=[\s,]|$)")
_LIST_MARKER_RE = re.compile(r"\s*(?:[-*\u2022]|\d{1,3}[.)])\s+")
_WORD_RE = re.compile(r"[A-Za-z_]+")


def _strip_comment(line: str) -> str:
    """The line up to a ``#`` that is outside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _split_position(rest: str, where: _Where) -> tuple[list[str], str]:
    """The three coordinate tokens of a move and what follows them."""
    s = rest.lstrip()
    if s[:1] in "([":
        close = ")" if s[0] == "(" else "]"
        end = s.find(close)
        if end < 0:
            raise where.fail(PlanParseError, f"the position opens with {s[0]!r} but never closes it with {close!r}")
        toks = [t for t in re.split(r"[\s,]+", s[1:end]) if t]
        after = s[end + 1 :]
    else:
        toks, end = [], 0
        for m in re.finditer(r"[^\s,]+", s):
            t = m.group(0)
            if len(toks) == 3 or "=" in t or t.lower() == "linear":
                break
            toks.append(t)
            end = m.end()
        after = s[end:]
    if len(toks) != 3:
        raise where.fail(
            PlanParseError,
            f"move needs exactly three coordinates X Y Z in metres (e.g. 'move 0.450 0.100 0.200'), got {len(toks)}",
        )
    return toks, after


def _parse_move_text(rest: str, where: _Where) -> dict[str, Any]:
    toks, after = _split_position(rest, where)
    pos = [_number(t, f"{'xyz'[i]} coordinate", where) for i, t in enumerate(toks)]
    out: dict[str, Any] = {"position": pos, "approach": None, "yaw": None, "linear": False, "grasp": None}
    seen: set[str] = set()
    s = after
    while s.strip():
        m = _OPTION_RE.match(s)
        if m:
            key, value = m.group("key").lower(), m.group("value")
            s = s[m.end() :]
            if key in seen:
                raise where.fail(PlanParseError, f"option {key!r} is given twice")
            seen.add(key)
            if key == "approach":
                if value[0] in "([":
                    parts = [t for t in re.split(r"[\s,]+", value[1:-1]) if t]
                    if len(parts) != 3:
                        raise where.fail(PlanParseError, f"approach vector {value} must have three components")
                    out["approach"] = [_number(p, "approach component", where) for p in parts]
                else:
                    out["approach"] = value
            elif key == "yaw":
                out["yaw"] = _number(value, "yaw", where)
            elif key == "grasp":
                name = value[1:-1] if value[0] in "\"'" else value
                if not name.strip():
                    raise where.fail(PlanValidationError, 'grasp names no object; write grasp="<object name>"')
                out["grasp"] = name.strip()
            elif key == "linear":
                raise where.fail(
                    PlanParseError, "linear is a bare flag: write 'linear' (or leave it out), not 'linear='"
                )
            else:
                raise where.fail(PlanParseError, f"unknown option {key!r}; options are approach=, yaw=, linear, grasp=")
            continue
        m = _FLAG_RE.match(s)
        if m and m.group("flag").lower() == "linear":
            if "linear" in seen:
                raise where.fail(PlanParseError, "option 'linear' is given twice")
            seen.add("linear")
            out["linear"] = True
            s = s[m.end() :]
            continue
        bad = s.split()[0]
        hint = ' (quote object names with spaces: grasp="red block")' if "grasp" in seen else ""
        raise where.fail(
            PlanParseError,
            f'cannot read {bad!r} after the position; options are approach=, yaw=, linear, grasp="..."{hint}',
        )
    return out


def _parse_text_steps(body: list[tuple[int, str]]) -> list[tuple[_Where, Any]]:
    steps: list[tuple[_Where, Any]] = []
    for num, raw in body:
        line = _strip_comment(raw).strip()
        if not line:
            continue
        where = _Where(len(steps) + 1, num, raw.strip())
        m = _LIST_MARKER_RE.match(line)
        if m:
            line = line[m.end() :]
        w = _WORD_RE.match(line)
        if not w:
            raise where.fail(PlanParseError, f"unreadable line; {_STEP_SYNTAX}")
        cmd, rest = w.group(0).lower(), line[w.end() :]
        if cmd == "gripper":
            arg = rest.strip().lower()
            if arg not in ("open", "close"):
                raise where.fail(UnknownCommandError, f"unknown gripper command {rest.strip()!r}; use open or close")
            cmd, rest = arg, ""
        if cmd in ("open", "close"):
            if rest.strip():
                raise where.fail(PlanParseError, f"{cmd!r} takes no arguments, got {rest.strip()!r}")
            steps.append((where, GripperCommand(cmd)))
        elif cmd == "move":
            if rest and not rest[0].isspace() and rest[0] not in "([":
                raise where.fail(
                    UnknownCommandError, f"unknown command {w.group(0) + rest.split()[0]!r}; {_STEP_SYNTAX}"
                )
            steps.append((where, _parse_move_text(rest, where)))
        else:
            raise where.fail(
                UnknownCommandError,
                f"unknown command {w.group(0)!r}; {_STEP_SYNTAX} (text that is not part of the plan must come "
                "before a line 'PLAN:' or outside the ``` fence holding the plan)",
            )
    return steps


# ---------------------------------------------------------------------------------------------------------------
# JSON form


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for k, v in pairs:
        if k in d:
            raise _err(PlanParseError, f"the JSON plan repeats the key {k!r} in one object; give each key once")
        d[k] = v
    return d


_MOVE_KEYS = ("move", "approach", "yaw", "linear", "grasp")


def _parse_json_steps(body: list[tuple[int, str]]) -> list[tuple[_Where, Any]]:
    src = "\n".join(ln for _, ln in body)
    first_line = body[0][0] if body else 1
    try:
        data = json.loads(src, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as e:
        line = first_line + e.lineno - 1
        raise _err(
            PlanParseError, f"the plan is not valid JSON: {e.msg} (line {line}, column {e.colno})", line=line
        ) from None
    if not isinstance(data, dict) or "steps" not in data:
        raise _err(PlanParseError, 'the JSON plan must be an object {"steps": [...]}')
    extra = sorted(set(data) - {"steps"})
    if extra:
        raise _err(PlanParseError, f'the JSON plan has unexpected keys {extra}; only {{"steps": [...]}} is allowed')
    if not isinstance(data["steps"], list):
        raise _err(PlanParseError, '"steps" must be a list of step objects')
    steps: list[tuple[_Where, Any]] = []
    for i, st in enumerate(data["steps"]):
        where = _Where(i + 1)
        if not isinstance(st, dict):
            raise where.fail(
                PlanParseError,
                f'a step must be an object ({{"move": [x, y, z], ...}} or {{"gripper": "open"}}), got {json.dumps(st)}',
            )
        if "move" in st and "gripper" in st:
            raise where.fail(PlanParseError, 'a step is either a "move" or a "gripper" command, not both')
        if "gripper" in st:
            extra = sorted(set(st) - {"gripper"})
            if extra:
                raise where.fail(PlanParseError, f"a gripper step takes no other keys, got {extra}")
            g = st["gripper"]
            if g not in ("open", "close"):
                raise where.fail(UnknownCommandError, f'unknown gripper command {json.dumps(g)}; use "open" or "close"')
            steps.append((where, GripperCommand(g)))
            continue
        if "move" not in st:
            raise where.fail(
                UnknownCommandError,
                f'unknown command with keys {sorted(st)}; a step is {{"move": [x, y, z], ...}} or {{"gripper": ...}}',
            )
        extra = sorted(set(st) - set(_MOVE_KEYS))
        if extra:
            raise where.fail(PlanParseError, f"unknown keys {extra} in a move step; allowed: {list(_MOVE_KEYS)}")
        mv = st["move"]
        if not isinstance(mv, list) or len(mv) != 3:
            raise where.fail(PlanParseError, f'"move" must be a list [x, y, z] of three numbers, got {json.dumps(mv)}')
        out: dict[str, Any] = {
            "position": [_json_number(v, f"{'xyz'[k]} coordinate", where) for k, v in enumerate(mv)],
            "approach": None,
            "yaw": None,
            "linear": False,
            "grasp": None,
        }
        ap = st.get("approach")
        if isinstance(ap, list):
            if len(ap) != 3:
                raise where.fail(PlanParseError, f"approach vector must have three components, got {json.dumps(ap)}")
            out["approach"] = [_json_number(v, "approach component", where) for v in ap]
        elif isinstance(ap, str) or ap is None:
            out["approach"] = ap
        else:
            raise where.fail(
                PlanParseError, f"approach must be a direction name, [x, y, z] or null, got {json.dumps(ap)}"
            )
        if st.get("yaw") is not None:
            out["yaw"] = _json_number(st["yaw"], "yaw", where)
        lin = st.get("linear", False)
        if not isinstance(lin, bool):
            raise where.fail(PlanParseError, f'"linear" must be true or false, got {json.dumps(lin)}')
        out["linear"] = lin
        gr = st.get("grasp")
        if gr is not None:
            if not isinstance(gr, str):
                raise where.fail(PlanParseError, f'"grasp" must be an object name or null, got {json.dumps(gr)}')
            if not gr.strip():
                raise where.fail(PlanValidationError, '"grasp" names no object; give the object name or null')
            out["grasp"] = gr.strip()
        steps.append((where, out))
    return steps


# ---------------------------------------------------------------------------------------------------------------
# validation


def _bounds_text(ws: Workspace) -> str:
    return ", ".join(f"{a} in [{lo:.3f}, {hi:.3f}]" for a, lo, hi in zip("xyz", ws.low, ws.high))


def _resolve_name(name: str, object_names: list[str] | None, where: _Where) -> str:
    if object_names is None or name in object_names:
        return name
    folded = [o for o in object_names if " ".join(o.split()).casefold() == " ".join(name.split()).casefold()]
    if len(folded) == 1:
        return folded[0]
    known = ", ".join(repr(o) for o in object_names) or "none"
    raise where.fail(
        PlanValidationError, f"grasp names {name!r}, which is not an object in the scene; objects: {known}"
    )


def _make_waypoint(
    fields: dict[str, Any], where: _Where, index: int, ws: Workspace, object_names: list[str] | None
) -> Waypoint:
    ap = fields["approach"]
    approach = None
    if isinstance(ap, str):
        approach = _approach_name(ap, where)
    elif ap is not None:
        approach = _approach_vector(ap, where)
    if fields["yaw"] is not None and approach is None:
        raise where.fail(
            PlanValidationError, "yaw is given without approach; give approach= too (yaw turns about the approach axis)"
        )
    pos = np.asarray(fields["position"], dtype=float)
    low, high = np.asarray(ws.low, dtype=float), np.asarray(ws.high, dtype=float)
    for k, axis in enumerate("xyz"):
        if pos[k] < low[k] - 1e-9 or pos[k] > high[k] + 1e-9:
            side, bound = (">=", low[k]) if pos[k] < low[k] else ("<=", high[k])
            raise where.fail(
                OutOfWorkspaceError,
                f"waypoint {index} is outside the workspace: {axis} = {pos[k]:.3f} m but {axis} must be "
                f"{side} {bound:.3f} m (workspace {_bounds_text(ws)})",
            )
    grasp = _resolve_name(fields["grasp"], object_names, where) if fields["grasp"] is not None else None
    return Waypoint(
        position=_readonly(pos),
        approach=None if approach is None else _readonly(approach),
        yaw_deg=fields["yaw"],
        linear=bool(fields["linear"]),
        grasp=grasp,
    )


def parse_plan(
    text: str,
    workspace: Workspace,
    *,
    max_waypoints: int = MAX_WAYPOINTS,
    object_names: Iterable[str] | None = None,
) -> Plan:
    """Parse and validate a plan in the text or the JSON form (see the module docstring).

    Args:
        text: the planner's answer, verbatim (reasoning, fences and a ``PLAN:`` line allowed around the plan).
        workspace: every waypoint's position (world frame, metres) must lie in this box.
        max_waypoints: the most ``move`` steps allowed.
        object_names: the scene's object names; when given, every ``grasp=`` must name one of them (an exact
            match, or the only one equal up to letter case and spacing, which is then used).

    Returns:
        The plan; ``raw_text`` is ``text`` verbatim. Approach vectors are unit length; arrays are read-only.

    Raises:
        PlanParseError: unreadable line, number, JSON or option; ambiguous placement of the plan.
        UnknownCommandError: a command other than move / open / close (e.g. ``rotate``, ``gripper half``).
        NonFiniteValueError: a NaN or infinite number.
        OutOfWorkspaceError: a waypoint outside ``workspace`` (the message names the waypoint and the bound).
        TooManyWaypointsError: more than ``max_waypoints`` moves.
        PlanValidationError: no steps; a zero-length approach vector; yaw without approach; a grasp of an
            unknown object; a grasp waypoint not followed by ``close``.
    """
    if not isinstance(text, str):
        raise _err(PlanParseError, f"the plan must be text, got {type(text).__name__}")
    names = None if object_names is None else list(object_names)
    form, body = extract_plan_body(text)
    raw_steps = _parse_json_steps(body) if form == "json" else _parse_text_steps(body)
    if not raw_steps:
        raise _err(PlanValidationError, f"the plan has no steps; {_STEP_SYNTAX}")

    steps: list[PlanStep] = []
    wheres: list[_Where] = []
    n_waypoints = 0
    for where, item in raw_steps:
        if isinstance(item, GripperCommand):
            steps.append(item)
        else:
            n_waypoints += 1
            steps.append(_make_waypoint(item, where, n_waypoints, workspace, names))
        wheres.append(where)

    if n_waypoints > max_waypoints:
        k = 0
        for where, st in zip(wheres, steps):
            k += isinstance(st, Waypoint)
            if k == max_waypoints + 1:
                raise where.fail(
                    TooManyWaypointsError,
                    f"this is waypoint {k}, but a plan may have at most {max_waypoints} waypoints (this one has "
                    f"{n_waypoints}); merge or drop waypoints",
                )
    for i, (where, st) in enumerate(zip(wheres, steps)):
        if isinstance(st, Waypoint) and st.grasp is not None:
            nxt = steps[i + 1] if i + 1 < len(steps) else None
            if nxt != GripperCommand.CLOSE:
                got = "the plan ends" if nxt is None else f"step {i + 2} is {_describe(nxt)}"
                raise where.fail(
                    PlanValidationError,
                    f"the grasp of {st.grasp!r} must be followed directly by 'close', but {got}",
                )
    return Plan(steps=tuple(steps), raw_text=text)


def _describe(step: PlanStep) -> str:
    return f"'{step.value}'" if isinstance(step, GripperCommand) else "a move"


# ---------------------------------------------------------------------------------------------------------------
# writing plans


def _fmt(x: float, decimals: int | None) -> str:
    x = float(x)
    if decimals is None:
        return repr(x)
    s = f"{x:.{decimals}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def _approach_to_name(a: np.ndarray) -> str | None:
    a = np.asarray(a, dtype=float)
    for name, v in APPROACH_DIRECTIONS.items():
        if np.array_equal(a, np.asarray(v, dtype=float)):
            return name
    return None


def _quote(name: str) -> str:
    if '"' not in name:
        return f'"{name}"'
    if "'" not in name:
        return f"'{name}'"
    raise ValueError(f"object name {name!r} holds both quote characters and cannot be written in the text form")


def plan_to_text(plan: Plan, *, decimals: int | None = None) -> str:
    """Write ``plan`` in the text form; ``parse_plan`` of the result gives the same steps.

    Args:
        plan: the plan.
        decimals: digits after the point for positions and yaw (e.g. 3 = millimetres); None writes each number
            exactly (shortest round-tripping repr), so the round trip is exact.
    """
    out = []
    for st in plan.steps:
        if isinstance(st, GripperCommand):
            out.append(st.value)
            continue
        parts = ["move", *(_fmt(v, decimals) for v in st.position)]
        if st.approach is not None:
            name = _approach_to_name(st.approach)
            vec = ",".join(_fmt(v, None if decimals is None else max(decimals, 6)) for v in st.approach)
            parts.append(f"approach={name}" if name else f"approach=({vec})")
        if st.yaw_deg is not None:
            parts.append(f"yaw={_fmt(st.yaw_deg, decimals)}")
        if st.linear:
            parts.append("linear")
        if st.grasp is not None:
            parts.append(f"grasp={_quote(st.grasp)}")
        out.append(" ".join(parts))
    return "\n".join(out) + "\n"


def plan_to_steps(plan: Plan) -> list[dict[str, Any]]:
    """The plan's steps as JSON-ready dicts (the ``"steps"`` list of the JSON form, every key present)."""
    steps: list[dict[str, Any]] = []
    for st in plan.steps:
        if isinstance(st, GripperCommand):
            steps.append({"gripper": st.value})
            continue
        ap: Any = None
        if st.approach is not None:
            ap = _approach_to_name(st.approach) or [float(v) for v in st.approach]
        steps.append(
            {
                "move": [float(v) for v in st.position],
                "approach": ap,
                "yaw": None if st.yaw_deg is None else float(st.yaw_deg),
                "linear": bool(st.linear),
                "grasp": st.grasp,
            }
        )
    return steps


def plan_to_json(plan: Plan) -> str:
    """Write ``plan`` in the JSON form (one step per line); ``parse_plan`` of the result gives the same steps."""
    rows = ",\n".join("  " + json.dumps(s, allow_nan=False) for s in plan_to_steps(plan))
    return '{"steps": [\n' + rows + "\n]}\n"
