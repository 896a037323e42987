"""The text form's parser: plan-body lines -> raw steps (gripper commands and unvalidated move fields)."""

from __future__ import annotations

import math
import re
from typing import Any

from hiwe.errors import NonFiniteValueError, PlanParseError, PlanValidationError, UnknownCommandError
from hiwe.planning.protocol.schema import STEP_SYNTAX
from hiwe.planning.protocol.where import Where
from hiwe.types import GripperCommand

_NUM_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE_RE = re.compile(r"[+-]?(?:nan|inf(?:inity)?)", re.IGNORECASE)


def _number(tok: str, what: str, where: Where) -> float:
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


def _split_position(rest: str, where: Where) -> tuple[list[str], str]:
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


def _parse_move_text(rest: str, where: Where) -> dict[str, Any]:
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


def parse_text_steps(body: list[tuple[int, str]]) -> list[tuple[Where, Any]]:
    """The steps of a text-form body of ``(line_number, line)`` pairs: ``(where, GripperCommand | move fields)``.

    Move fields are a dict ``position`` (3 floats, metres), ``approach`` (name, 3 floats or None), ``yaw``
    (degrees or None), ``linear`` (bool), ``grasp`` (name or None), checked by :mod:`.validate`.
    """
    steps: list[tuple[Where, Any]] = []
    for num, raw in body:
        line = _strip_comment(raw).strip()
        if not line:
            continue
        where = Where(len(steps) + 1, num, raw.strip())
        m = _LIST_MARKER_RE.match(line)
        if m:
            line = line[m.end() :]
        w = _WORD_RE.match(line)
        if not w:
            raise where.fail(PlanParseError, f"unreadable line; {STEP_SYNTAX}")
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
                    UnknownCommandError, f"unknown command {w.group(0) + rest.split()[0]!r}; {STEP_SYNTAX}"
                )
            steps.append((where, _parse_move_text(rest, where)))
        else:
            raise where.fail(
                UnknownCommandError,
                f"unknown command {w.group(0)!r}; {STEP_SYNTAX} (text that is not part of the plan must come "
                "before a line 'PLAN:' or outside the ``` fence holding the plan)",
            )
    return steps
