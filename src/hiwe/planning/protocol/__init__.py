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

**Modules.** :mod:`.schema` (the waypoint cap, ``PLAN_JSON_SCHEMA``), :mod:`.extract` (where the plan is in an
answer), :mod:`.text` and :mod:`.json_form` (the two parsers), :mod:`.validate` (``parse_plan``), :mod:`.write`
(``move_line``, the one writer of ``move`` lines, and ``plan_to_text`` / ``plan_to_json``).
"""

from hiwe.planning.protocol.extract import extract_plan_body
from hiwe.planning.protocol.schema import MAX_WAYPOINTS, PLAN_JSON_SCHEMA, json_schema_response_format
from hiwe.planning.protocol.validate import parse_plan
from hiwe.planning.protocol.write import move_line, plan_to_json, plan_to_steps, plan_to_text, yaw_for

__all__ = [
    "MAX_WAYPOINTS",
    "PLAN_JSON_SCHEMA",
    "extract_plan_body",
    "json_schema_response_format",
    "move_line",
    "parse_plan",
    "plan_to_json",
    "plan_to_steps",
    "plan_to_text",
    "yaw_for",
]
