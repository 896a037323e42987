"""The JSON form's parser: plan-body lines -> raw steps (gripper commands and unvalidated move fields)."""

from __future__ import annotations

import json
import math
from typing import Any

from hiwe.errors import NonFiniteValueError, PlanParseError, PlanValidationError, UnknownCommandError
from hiwe.planning.protocol.where import Where
from hiwe.types import GripperCommand


def _json_number(v: Any, what: str, where: Where) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise where.fail(PlanParseError, f"{what} must be a number, got {json.dumps(v)}")
    v = float(v)
    if not math.isfinite(v):
        raise where.fail(NonFiniteValueError, f"{what} is {v}; every number must be finite")
    return v


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for k, v in pairs:
        if k in d:
            raise PlanParseError(f"the JSON plan repeats the key {k!r} in one object; give each key once")
        d[k] = v
    return d


_MOVE_KEYS = ("move", "approach", "yaw", "linear", "grasp")


def parse_json_steps(body: list[tuple[int, str]]) -> list[tuple[Where, Any]]:
    """The steps of a JSON-form body of ``(line_number, line)`` pairs, as :func:`.text.parse_text_steps` gives them."""
    src = "\n".join(ln for _, ln in body)
    first_line = body[0][0] if body else 1
    try:
        data = json.loads(src, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as e:
        line = first_line + e.lineno - 1
        raise PlanParseError(
            f"the plan is not valid JSON: {e.msg} (line {line}, column {e.colno})", line=line
        ) from None
    if not isinstance(data, dict) or "steps" not in data:
        raise PlanParseError('the JSON plan must be an object {"steps": [...]}')
    extra = sorted(set(data) - {"steps"})
    if extra:
        raise PlanParseError(f'the JSON plan has unexpected keys {extra}; only {{"steps": [...]}} is allowed')
    if not isinstance(data["steps"], list):
        raise PlanParseError('"steps" must be a list of step objects')
    steps: list[tuple[Where, Any]] = []
    for i, st in enumerate(data["steps"]):
        where = Where(i + 1)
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
