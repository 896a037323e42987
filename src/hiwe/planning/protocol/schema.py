"""The plan protocol's constants and its JSON Schema (for endpoints with structured output)."""

from __future__ import annotations

from typing import Any

from hiwe.geometry.rotations import APPROACH_DIRECTIONS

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


#: How a step is written, quoted in error messages.
STEP_SYNTAX = 'a step is "move X Y Z [approach=DIR] [yaw=DEG] [linear] [grasp=\\"OBJECT\\"]", "open" or "close"'
