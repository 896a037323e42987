"""One exception hierarchy; every error names the stage it belongs to.

An episode that raises a :class:`HiWEError` ends with ``failed_stage = err.stage`` and
``failure_reason = str(err)``; nothing else is caught broadly.
"""

from __future__ import annotations

from hiwe.types import Stage


class HiWEError(Exception):
    """Base class. ``stage`` is the pipeline stage the error belongs to (None for configuration errors)."""

    stage: Stage | None = None


class ConfigError(HiWEError, ValueError):
    """A bad option, an unknown name, a missing optional dependency."""


class UnknownNameError(ConfigError, KeyError):
    """An unknown task/backend name; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, valid: list[str]) -> None:
        super().__init__(f"unknown {kind} {name!r}; valid: {', '.join(sorted(valid))}")
        self.kind, self.name, self.valid = kind, name, sorted(valid)

    def __str__(self) -> str:  # KeyError would repr() the message
        return self.args[0]


class MissingDependencyError(ConfigError, ImportError):
    """An optional dependency is not installed; the message holds the install command."""


class ObservationError(HiWEError):
    """A camera frame is malformed (wrong size, dtype) or missing."""

    stage = Stage.OBSERVE


class PointingError(HiWEError):
    """The pointer returned nothing usable."""

    stage = Stage.POINT


class PointParseError(PointingError):
    """A pointer answer could not be parsed into named points."""


class LiftingError(HiWEError):
    """Points could not be lifted to 3D (e.g. no valid depth under any point of an object)."""

    stage = Stage.LIFT


class PlanningError(HiWEError):
    """The planner produced no valid plan.

    Attributes:
        step: 1-based plan step the error is about, or None.
        line: 1-based line of the raw answer, or None (text form only).
    """

    stage = Stage.PLAN
    step: int | None = None
    line: int | None = None


class PlanParseError(PlanningError):
    """The plan text is not in the plan protocol (syntax)."""


class PlanValidationError(PlanningError):
    """The plan parses but breaks a rule (too many waypoints, non-finite number, outside the workspace...)."""


class TooManyWaypointsError(PlanValidationError):
    """More than the allowed number of waypoints (20)."""


class NonFiniteValueError(PlanValidationError):
    """A NaN or infinite number in a plan."""


class OutOfWorkspaceError(PlanValidationError):
    """A waypoint lies outside the workspace box."""


class UnknownCommandError(PlanParseError):
    """A step that is neither a known gripper command nor a move."""


class LLMError(PlanningError):
    """A language-model planner's backend failed: the endpoint or the local model, not the plan's content.

    Raised after the backend's bounded retries (HTTP 429/5xx, timeouts) or plan attempts (blank or truncated
    answers) are spent; the message names the endpoint or model and what to change.
    """


class LLMTimeoutError(LLMError):
    """The endpoint did not answer within the timeout (every try)."""


class LLMEndpointError(LLMError):
    """The endpoint refused the request (HTTP status, connection error), or kept failing through the retries."""


class LLMEmptyAnswerError(LLMError):
    """The model's answer had no content (e.g. DeepSeek's JSON mode when the JSON would be invalid)."""


class LLMTruncatedError(LLMError):
    """The answer was cut at the token limit (``finish_reason == "length"``) even with the enlarged budget."""


class GraspError(HiWEError):
    """No acceptable grasp was found."""

    stage = Stage.GRASP


class MotionError(HiWEError):
    """Motion generation or execution failed."""

    stage = Stage.MOTION


class IKError(MotionError):
    """No inverse-kinematics solution (unreachable pose)."""


class MotionPlanningError(MotionError):
    """No collision-free path was found (or start/goal in collision)."""


class ExecutionError(MotionError):
    """The arm did not track the path (stalled, blocked, diverged)."""
