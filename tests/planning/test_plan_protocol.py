"""The plan protocol: parsing, validation errors, round trips, answer extraction and the JSON schema."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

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
from hiwe.planning.protocol import (
    MAX_WAYPOINTS,
    PLAN_JSON_SCHEMA,
    json_schema_response_format,
    parse_plan,
    plan_to_json,
    plan_to_text,
)
from hiwe.types import GripperCommand, Plan, Waypoint, Workspace

WS = Workspace()  # x [0.05, 0.75], y [-0.45, 0.45], z [0, 0.6]

BRIEF_EXAMPLE = """\
move 0.450 0.100 0.200 approach=down yaw=0
open
move 0.450 0.100 0.030 approach=down yaw=0 linear grasp="red block"
close
move 0.450 0.100 0.250
"""


def assert_same_steps(a: Plan, b: Plan, atol: float = 0.0) -> None:
    """Equal content (raw_text aside); approach vectors to 1e-12 (they are re-normalised), the rest to atol."""
    assert len(a.steps) == len(b.steps)
    for sa, sb in zip(a.steps, b.steps):
        assert type(sa) is type(sb)
        if isinstance(sa, GripperCommand):
            assert sa == sb
            continue
        np.testing.assert_allclose(sa.position, sb.position, rtol=0, atol=atol)
        assert (sa.approach is None) == (sb.approach is None)
        if sa.approach is not None:
            np.testing.assert_allclose(sa.approach, sb.approach, rtol=0, atol=max(atol, 1e-12))
        assert (sa.yaw_deg is None) == (sb.yaw_deg is None)
        if sa.yaw_deg is not None:
            assert abs(sa.yaw_deg - sb.yaw_deg) <= atol
        assert sa.linear == sb.linear
        assert sa.grasp == sb.grasp


def raises(cls: type[Exception], text: str, **kw):
    """Parse ``text`` expecting exactly ``cls`` (not a parent or a sibling); returns the error."""
    with pytest.raises(PlanningError) as info:
        parse_plan(text, WS, **kw)
    assert type(info.value) is cls, f"expected {cls.__name__}, got {type(info.value).__name__}: {info.value}"
    return info.value


# ---------------------------------------------------------------------------------------------------------------
# valid plans


def test_brief_example_parses_to_the_expected_steps():
    plan = parse_plan(BRIEF_EXAMPLE, WS, object_names=["red block", "target"])
    kinds = [s if isinstance(s, GripperCommand) else "move" for s in plan.steps]
    assert kinds == ["move", GripperCommand.OPEN, "move", GripperCommand.CLOSE, "move"]
    w0, w1, w2 = plan.waypoints
    np.testing.assert_array_equal(w0.position, [0.45, 0.10, 0.20])
    np.testing.assert_array_equal(w0.approach, APPROACH_DIRECTIONS["down"])
    assert w0.yaw_deg == 0.0 and not w0.linear and w0.grasp is None
    assert w1.linear and w1.grasp == "red block" and w1.position[2] == pytest.approx(0.03)
    assert w2.approach is None and w2.yaw_deg is None
    assert plan.raw_text == BRIEF_EXAMPLE
    with pytest.raises(ValueError):
        w0.position[0] = 1.0  # read-only arrays


def test_text_form_tolerates_spelling_variants():
    text = """
    # comments and blank lines are ignored
    1. OPEN
    2) Move (0.45, 0.1, 0.2), approach = forward, yaw=-45.5   # trailing comment
    - move 0.45, 0.1, 0.03 grasp='red block' linear approach=(0, 0, -2) yaw=90
    * gripper close
    move [0.45 0.1 0.25] linear
    """
    plan = parse_plan(text, WS, object_names=["Red Block"])
    assert plan.steps[0] == GripperCommand.OPEN and plan.steps[3] == GripperCommand.CLOSE
    w0, w1, w2 = plan.waypoints
    np.testing.assert_array_equal(w0.approach, [1.0, 0.0, 0.0])
    assert w0.yaw_deg == -45.5 and not w0.linear
    np.testing.assert_allclose(w1.approach, [0, 0, -1])  # normalised
    assert w1.grasp == "Red Block"  # the scene's spelling, matched up to letter case
    np.testing.assert_array_equal(w2.position, [0.45, 0.1, 0.25])
    assert w2.linear


def test_workspace_borders_are_inside():
    plan = parse_plan("move 0.05 -0.45 0.0\nmove 0.75 0.45 0.6", WS)
    assert len(plan.waypoints) == 2


def test_exactly_the_maximum_number_of_waypoints_is_allowed():
    text = "\n".join(f"move 0.4 0.0 {0.1 + 0.01 * i:.2f}" for i in range(MAX_WAYPOINTS))
    assert len(parse_plan(text, WS).waypoints) == MAX_WAYPOINTS
    assert len(parse_plan(text + "\nopen\nclose\nopen", WS).steps) == MAX_WAYPOINTS + 3  # gripper steps do not count


# ---------------------------------------------------------------------------------------------------------------
# one typed error per kind of malformed plan, each naming the step


@pytest.mark.parametrize(
    "text, step",
    [
        ("open\nmove 0.4 0.1\nclose", 2),  # two coordinates
        ("move 0.4m 0.1 0.2", 1),  # units
        ("open\nmove 0.4 0.1 0.2 0.3", 2),  # four coordinates
        ("move 0.4 0.1 0.2 approach=sideways", 1),  # unknown direction name
        ("move 0.4 0.1 0.2 approach=(0,1)", 1),  # two-component vector
        ("move 0.4 0.1 0.2 speed=3", 1),  # unknown option
        ("move 0.4 0.1 0.2 yaw=10 yaw=20 approach=down", 1),  # repeated option
        ("move 0.4 0.1 0.2 grasp=red block\nclose", 1),  # unquoted name with a space
        ("move 1_0 0 0.1", 1),  # Python-only number syntax
        ("open\n{0.4, 0.1, 0.2}", 2),  # unreadable line
    ],
)
def test_plan_parse_error(text, step):
    err = raises(PlanParseError, text)
    assert f"step {step}" in str(err) and err.step == step


def test_plan_parse_error_for_bad_json():
    err = raises(PlanParseError, '```json\n{"steps": [{"move": [0.4, 0.1, 0.2]},]}\n```')
    assert "not valid JSON" in str(err)
    err = raises(PlanParseError, '{"steps": [{"gripper": "open"}, {"move": [0.4, "0.1", 0.2]}]}')
    assert "step 2" in str(err) and "number" in str(err)
    raises(PlanParseError, '{"steps": [{"move": [0.4, 0.1, 0.2], "orientation": "down"}]}')  # unknown key
    raises(PlanParseError, '{"steps": [{"move": [0.4, 0.1, 0.2], "move": [0.4, 0.1, 0.3]}]}')  # duplicate key
    raises(PlanParseError, '{"steps": [{"move": [true, 0.1, 0.2]}]}')  # a boolean is not a number
    raises(PlanParseError, '{"plan": []}')


@pytest.mark.parametrize(
    "text, step, word",
    [
        ("open\nrotate 90\nclose", 2, "rotate"),
        ("open\ngripper half", 2, "half"),
        ('{"steps": [{"gripper": "open"}, {"rotate": 90}]}', 2, "rotate"),
        ('{"steps": [{"gripper": "half"}]}', 1, "half"),
    ],
)
def test_unknown_command_error(text, step, word):
    err = raises(UnknownCommandError, text)
    assert f"step {step}" in str(err) and word in str(err) and err.step == step


def test_too_many_waypoints_error():
    text = "open\n" + "\n".join(f"move 0.4 0.0 {0.1 + 0.01 * i:.2f}" for i in range(MAX_WAYPOINTS + 3))
    err = raises(TooManyWaypointsError, text)
    assert f"step {MAX_WAYPOINTS + 2}" in str(err)  # the 21st waypoint, after the 'open'
    assert "at most 20" in str(err) and "23" in str(err)
    err = raises(TooManyWaypointsError, "move 0.4 0 0.1\nmove 0.4 0 0.2\nmove 0.4 0 0.3", max_waypoints=2)
    assert err.step == 3


@pytest.mark.parametrize(
    "text, step",
    [
        ("open\nmove nan 0.1 0.2", 2),
        ("move 0.4 -inf 0.2", 1),
        ("move 0.4 0.1 1e999", 1),  # overflows to inf
        ("move 0.4 0.1 0.2 approach=down yaw=NaN", 1),
        ("move 0.4 0.1 0.2 approach=(0,nan,-1)", 1),
        ('{"steps": [{"gripper": "open"}, {"move": [0.4, 0.1, NaN]}]}', 2),
        ('{"steps": [{"move": [0.4, 0.1, 0.2], "approach": "down", "yaw": Infinity}]}', 1),
    ],
)
def test_non_finite_value_error(text, step):
    err = raises(NonFiniteValueError, text)
    assert f"step {step}" in str(err)


@pytest.mark.parametrize(
    "text, step, waypoint, bound",
    [
        ("open\nmove 0.4 0.1 0.2\nmove 0.9 0.1 0.2", 3, 2, "x must be <= 0.750"),
        ("move 0.4 -0.5 0.2", 1, 1, "y must be >= -0.450"),
        ("move 0.4 0.0 -0.01", 1, 1, "z must be >= 0.000"),
        ('{"steps": [{"move": [0.4, 0.0, 0.7]}]}', 1, 1, "z must be <= 0.600"),
    ],
)
def test_out_of_workspace_error_names_the_waypoint_and_the_bound(text, step, waypoint, bound):
    err = raises(OutOfWorkspaceError, text)
    msg = str(err)
    assert f"step {step}" in msg and f"waypoint {waypoint}" in msg and bound in msg


@pytest.mark.parametrize(
    "text, names, step, why",
    [
        ("", None, None, "no steps"),
        ("# only a comment\n\n", None, None, "no steps"),
        ('{"steps": []}', None, None, "no steps"),
        ('open\nmove 0.4 0.1 0.03 grasp="blue block"\nclose', ["red block", "target"], 2, "not an object"),
        ('move 0.4 0.1 0.03 grasp="red block"\nmove 0.4 0.1 0.2', None, 1, "followed directly by 'close'"),
        ('move 0.4 0.1 0.03 grasp="red block"', None, 1, "the plan ends"),
        ("move 0.4 0.1 0.2 approach=(0,0,0)", None, 1, "zero length"),
        ('{"steps": [{"move": [0.4, 0.1, 0.2], "approach": [0, 0, 0]}]}', None, 1, "zero length"),
        ("move 0.4 0.1 0.2 yaw=30", None, 1, "without approach"),
        ('move 0.4 0.1 0.2 grasp=""\nclose', None, 1, "names no object"),
    ],
)
def test_plan_validation_error(text, names, step, why):
    err = raises(PlanValidationError, text, object_names=names)
    assert why in str(err)
    if step is not None:
        assert f"step {step}" in str(err) and err.step == step


def test_unknown_grasp_object_message_lists_the_scene_objects():
    err = raises(PlanValidationError, 'move 0.4 0.1 0.03 grasp="cup"\nclose', object_names=["red block", "target"])
    assert "'red block'" in str(err) and "'target'" in str(err)


def test_error_hierarchy_lets_callers_catch_by_stage():
    for cls in (
        PlanParseError,
        UnknownCommandError,
        TooManyWaypointsError,
        NonFiniteValueError,
        OutOfWorkspaceError,
        PlanValidationError,
    ):
        assert issubclass(cls, PlanningError)
    assert issubclass(UnknownCommandError, PlanParseError)


def test_text_lines_are_reported_with_their_line_number_in_the_answer():
    answer = "Reasoning first.\n\nPLAN:\nopen\n\nmove 0.4 0.1 0.2 approach=down yaw=wide\n"
    err = raises(PlanParseError, answer)
    assert err.step == 2 and err.line == 6 and "line 6" in str(err)


# ---------------------------------------------------------------------------------------------------------------
# finding the plan in an answer


@pytest.mark.parametrize(
    "answer",
    [
        "Okay, the block is at x 0.45.\nPLAN:\n" + BRIEF_EXAMPLE + "\n",
        "**PLAN:**\n" + BRIEF_EXAMPLE,
        "Here is my plan.\n```\n" + BRIEF_EXAMPLE + "```\nIt grasps the block and lifts it.",
        "Thinking... PLAN: is what I will write.\nPLAN:\n```text\n" + BRIEF_EXAMPLE + "```\nDone.",
        "<think>\nThe block is red. move 9 9 9\n</think>\n" + BRIEF_EXAMPLE,
        "The block is red, I will lift it.\n</think>\n\nPLAN:\n" + BRIEF_EXAMPLE,  # R1 without the opening tag
        "Reasoning with an example ```inline``` mention.\n```json\n"
        + plan_to_json(parse_plan(BRIEF_EXAMPLE, WS))
        + "```\nThat is the plan.",
        "  " + plan_to_json(parse_plan(BRIEF_EXAMPLE, WS)),
        "PLAN:\n" + plan_to_json(parse_plan(BRIEF_EXAMPLE, WS)),
        "The plan:\n```\nPLAN:\n" + BRIEF_EXAMPLE + "```\nDone.",  # the PLAN: line inside the fence
        "```json\nPLAN:\n" + plan_to_json(parse_plan(BRIEF_EXAMPLE, WS)) + "```",
    ],
)
def test_fences_and_reasoning_around_the_plan_are_tolerated(answer):
    plan = parse_plan(answer, WS, object_names=["red block"])
    assert_same_steps(plan, parse_plan(BRIEF_EXAMPLE, WS))
    assert plan.raw_text == answer


@pytest.mark.parametrize(
    "answer, why",
    [
        ("Sure! Here is the plan:\n" + BRIEF_EXAMPLE, "unknown command 'Sure'"),  # prose without PLAN:/fence
        ("PLAN:\nopen\nPLAN:\n" + BRIEF_EXAMPLE, "2 'PLAN:' lines"),
        ("```\nopen\n```\nor maybe\n```\n" + BRIEF_EXAMPLE + "```", "2 ``` fenced blocks"),
        ("```\n" + BRIEF_EXAMPLE, "never closed"),
        ("<think>\nI am still thinking", "never closed"),
        ("```\nPLAN:\n" + BRIEF_EXAMPLE, "never closed"),
        ("PLAN:\n" + BRIEF_EXAMPLE + "\nThis lifts the block.", "unknown command 'This'"),
    ],
)
def test_ambiguous_or_unmarked_answers_raise(answer, why):
    with pytest.raises(PlanParseError) as info:
        parse_plan(answer, WS)
    assert why in str(info.value)


# ---------------------------------------------------------------------------------------------------------------
# round trips


def random_plan(rng: np.random.Generator, names: list[str]) -> Plan:
    lo, hi = np.asarray(WS.low), np.asarray(WS.high)
    steps = []
    for _ in range(int(rng.integers(1, 30))):
        if len([s for s in steps if isinstance(s, Waypoint)]) >= MAX_WAYPOINTS or rng.random() < 0.3:
            steps.append(GripperCommand.OPEN if rng.random() < 0.5 else GripperCommand.CLOSE)
            continue
        kind = rng.integers(3)
        if kind == 0:
            approach, yaw = None, None
        elif kind == 1:
            approach = np.asarray(APPROACH_DIRECTIONS[rng.choice(list(APPROACH_DIRECTIONS))], dtype=float)
            yaw = None if rng.random() < 0.3 else float(rng.uniform(-180, 180))
        else:
            v = rng.normal(size=3)
            approach, yaw = v / np.linalg.norm(v), float(rng.uniform(-180, 180))
        grasp = str(rng.choice(names)) if rng.random() < 0.3 else None
        steps.append(Waypoint(rng.uniform(lo, hi), approach, yaw, bool(rng.random() < 0.5), grasp))
        if grasp is not None:
            steps.append(GripperCommand.CLOSE)
    return Plan(tuple(steps))


NAMES = ["red block", "target", "o'brien's cup", 'the "big" box']


@pytest.mark.parametrize("seed", range(5))
def test_text_and_json_round_trip_random_plans(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        plan = random_plan(rng, NAMES)
        text = plan_to_text(plan)
        assert_same_steps(parse_plan(text, WS, object_names=NAMES), plan)
        js = plan_to_json(plan)
        assert_same_steps(parse_plan(js, WS, object_names=NAMES), plan)
        assert_same_steps(parse_plan(plan_to_text(parse_plan(js, WS)), WS), plan)


def test_fixed_decimals_round_trip_to_that_precision():
    rng = np.random.default_rng(11)
    for _ in range(40):
        plan = random_plan(rng, ["red block"])
        # positions drawn inside the box stay inside after rounding to mm only if the box is on a mm grid (it is)
        assert_same_steps(parse_plan(plan_to_text(plan, decimals=3), WS), plan, atol=5e-4 + 1e-12)


# ---------------------------------------------------------------------------------------------------------------
# the JSON schema


def check_schema(value, schema: dict, path: str = "$") -> list[str]:
    """A tiny JSON Schema checker for the keywords PLAN_JSON_SCHEMA uses; returns the violations."""
    errors: list[str] = []
    if "anyOf" in schema:
        if all(check_schema(value, s, path) for s in schema["anyOf"]):
            errors.append(f"{path}: matches none of anyOf")
        return errors
    types = schema.get("type")
    if types is not None:
        types = types if isinstance(types, list) else [types]
        ok = {
            "object": lambda v: isinstance(v, dict),
            "array": lambda v: isinstance(v, list),
            "string": lambda v: isinstance(v, str),
            "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
            "boolean": lambda v: isinstance(v, bool),
            "null": lambda v: v is None,
        }
        if not any(ok[t](value) for t in types):
            return [f"{path}: {value!r} is not of type {types}"]
    if "enum" in schema and value not in schema["enum"]:
        errors.append(f"{path}: {value!r} not in {schema['enum']}")
    if isinstance(value, dict):
        props = schema.get("properties", {})
        errors += [f"{path}: missing {k}" for k in schema.get("required", []) if k not in value]
        if schema.get("additionalProperties") is False:
            errors += [f"{path}: extra key {k}" for k in value if k not in props]
        for k, v in value.items():
            if k in props:
                errors += check_schema(v, props[k], f"{path}.{k}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            errors.append(f"{path}: {len(value)} items")
        if "items" in schema:
            for i, v in enumerate(value):
                errors += check_schema(v, schema["items"], f"{path}[{i}]")
    return errors


def test_schema_accepts_every_written_plan():
    rng = np.random.default_rng(3)
    for _ in range(50):
        data = json.loads(plan_to_json(random_plan(rng, NAMES)))
        assert check_schema(data, PLAN_JSON_SCHEMA) == []


@pytest.mark.parametrize(
    "data",
    [
        {"steps": []},
        {"steps": [{"gripper": "half"}]},
        {"steps": [{"rotate": 90}]},
        {"steps": [{"move": [0.4, 0.1], "approach": None, "yaw": None, "linear": False, "grasp": None}]},
        {"steps": [{"move": [0.4, 0.1, 0.2], "approach": "sideways", "yaw": None, "linear": False, "grasp": None}]},
        {"steps": [{"move": [0.4, 0.1, 0.2]}]},  # strict: every key present
        {"steps": [{"gripper": "open"}], "reasoning": "..."},
    ],
)
def test_schema_rejects_malformed_plans(data):
    assert check_schema(data, PLAN_JSON_SCHEMA)


def test_schema_follows_strict_structured_output_rules():
    """OpenAI strict mode: every object lists all its properties as required and forbids additional ones."""

    def objects(s):
        if isinstance(s, dict):
            if s.get("type") == "object":
                yield s
            for v in s.values():
                yield from objects(v)
        elif isinstance(s, list):
            for v in s:
                yield from objects(v)

    for obj in objects(PLAN_JSON_SCHEMA):
        assert obj["additionalProperties"] is False
        assert sorted(obj["required"]) == sorted(obj["properties"])
    fmt = json_schema_response_format()
    assert fmt["type"] == "json_schema" and fmt["json_schema"]["schema"] is PLAN_JSON_SCHEMA
    json.dumps(fmt)


def test_schema_with_jsonschema_when_installed():
    jsonschema = pytest.importorskip("jsonschema")
    data = json.loads(plan_to_json(parse_plan(BRIEF_EXAMPLE, WS)))
    jsonschema.validate(data, PLAN_JSON_SCHEMA)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"steps": [{"gripper": "half"}]}, PLAN_JSON_SCHEMA)


# ---------------------------------------------------------------------------------------------------------------
# the protocol document stays in step with the code

DOC = Path(__file__).resolve().parents[2] / "docs" / "plan-protocol.md"


def doc_blocks(lang: str) -> list[str]:
    return re.findall(r"```" + lang + r"\n(.*?)```", DOC.read_text(), flags=re.S)


def test_document_schema_is_the_code_schema():
    assert json.loads(doc_blocks("json")[-1]) == PLAN_JSON_SCHEMA


def test_document_examples_parse_and_agree():
    text_example = next(b for b in doc_blocks("") if b.startswith("open\nmove"))
    json_example = doc_blocks("json")[0]
    names = ["block", "target"]
    a, b = parse_plan(text_example, WS, object_names=names), parse_plan(json_example, WS, object_names=names)
    assert_same_steps(a, b)
    assert len(a.waypoints) == 6 and a.waypoints[1].grasp == "block"
