"""One exception hierarchy; every error names the stage it belongs to.

An episode that raises a :class:`HiWEError` ends with ``failure = failure_from_exception(err)`` (its stage, its
class name, its message); nothing else is caught broadly.
"""

from __future__ import annotations

from dataclasses import dataclass

from hiwe.stages import Stage


class HiWEError(Exception):
    """Base class. ``stage`` is the pipeline stage the error belongs to (None for configuration errors).

    A stage's base class names its stage once, as a class keyword: ``class GraspError(HiWEError, stage=Stage.GRASP)``;
    its subclasses inherit it.
    """

    stage: Stage | None = None

    def __init_subclass__(cls, *, stage: Stage | None = None, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if stage is not None:
            cls.stage = stage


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


class ObservationError(HiWEError, stage=Stage.OBSERVE):
    """A camera frame is malformed (wrong size, dtype) or missing."""


class MalformedFrameError(ObservationError):
    """A frame's arrays have the wrong shape or dtype (rgb (H, W, 3) uint8, depth (H, W) float32, K 3x3, T 4x4)."""


class InvalidDepthError(ObservationError):
    """A frame has no usable depth (every pixel NaN, or values that are not positive metres)."""


class CalibrationError(ObservationError):
    """A frame's intrinsics or extrinsics are unusable (non-finite, a non-positive focal length, T not rigid)."""


class CameraLostError(ObservationError):
    """A camera delivered no frame, or no usable camera is left."""


class PointingError(HiWEError, stage=Stage.POINT):
    """The pointer returned nothing usable."""


class PointParseError(PointingError):
    """A pointer answer could not be parsed into named points."""


class LiftingError(HiWEError, stage=Stage.LIFT):
    """Points could not be lifted to 3D (e.g. no valid depth under any point of an object)."""


class PlanningError(HiWEError, stage=Stage.PLAN):
    """The planner produced no valid plan.

    Args:
        message: what is wrong and how to fix it; ``str(err)`` is exactly this.
        step: 1-based plan step the error is about, or None.
        line: 1-based line of the raw answer, or None (text form only).

    Attributes:
        step: as given.
        line: as given.
    """

    def __init__(self, message: str, *, step: int | None = None, line: int | None = None) -> None:
        super().__init__(message)
        self.step = step
        self.line = line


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


class ProgramError(PlanningError):
    """A language model's *program* (a Code-as-Policies or VoxPoser baseline, :mod:`hiwe.baselines.interpreter`)
    was refused or stopped; ``line`` is the program's 1-based line where known. Nothing of the program ran outside
    the restricted interpreter."""


class ProgramSyntaxError(ProgramError):
    """The program does not parse as Python (or is too long / too deeply nested to parse safely)."""


class ProgramRefusedError(ProgramError):
    """The program uses something the interpreter does not allow (an import, an attribute outside the primitives, a
    dunder or underscore name, a call to anything but a primitive, a safe builtin or the program's own function)."""


class ProgramLimitError(ProgramError):
    """The program ran past a limit of :class:`hiwe.baselines.interpreter.InterpreterLimits` (steps, time, size of
    one value, total allocation, call depth)."""


class ProgramRuntimeError(ProgramError):
    """The program failed while running (a Python error such as a ZeroDivisionError or a KeyError, or a primitive
    refusing its arguments: an unknown object name, a position outside the workspace)."""


class GraspError(HiWEError, stage=Stage.GRASP):
    """No acceptable grasp was found."""


class MotionError(HiWEError, stage=Stage.MOTION):
    """Motion generation or execution failed."""


class IKError(MotionError):
    """No inverse-kinematics solution (unreachable pose)."""


class MotionPlanningError(MotionError):
    """No collision-free path was found (or start/goal in collision)."""


class ExecutionError(MotionError):
    """The arm did not track the path (stalled, blocked, diverged)."""


class SafetyError(MotionError):
    """A command to a real arm was refused by the safety limits below the planner (:mod:`hiwe.real.safety`):
    outside the workspace box or the joint limits, too large a step, too fast, non-finite, or sent after the
    emergency stop. Nothing of the refused command reached the arm."""


class WatchdogError(SafetyError):
    """Commands stopped arriving within the watchdog period while the arm was moving: the emergency stop was sent."""


class RobotConnectionError(MotionError):
    """The real arm did not connect, enable or answer within its timeout."""


class NotApprovedError(MotionError):
    """The operator did not approve a plan (``hiwe real run --confirm``): nothing was sent to the arm."""


# --- failures as values ---------------------------------------------------------------------------------------
#: Failure stages that are not pipeline stages: a configuration error, the task's check alone, a bug (an exception
#: that is no HiWEError), a worker process that died, an episode that ran past its time limit.
CONFIG, TASK_CHECK, ERROR, CRASH, TIMEOUT = "config", "task_check", "error", "crash", "timeout"


@dataclass(frozen=True)
class Failure:
    """Why an episode did not succeed (:attr:`hiwe.outcome.EpisodeResult.failure`).

    Attributes:
        stage: a :class:`~hiwe.stages.Stage` value, or one of :data:`CONFIG`, :data:`TASK_CHECK`, :data:`ERROR`,
            :data:`CRASH`, :data:`TIMEOUT`.
        error_type: the exception's class name (``"OutOfWorkspaceError"``); ``"task_check"`` when the task's check
            alone failed.
        message: ``str(exception)``, the task check's reason, or what happened to the worker.
    """

    stage: str
    error_type: str
    message: str

    @property
    def failed_stage(self) -> str | None:
        """The stored ``failed_stage``: the stage, or None when the task check alone failed."""
        return None if self.stage == TASK_CHECK else self.stage

    @property
    def reason(self) -> str:
        """The stored ``failure_reason``: ``"ErrorType: message"``, ``"task check failed: reason"``, or the message
        of a worker crash / timeout."""
        if self.stage == TASK_CHECK:
            return f"task check failed: {self.message}"
        if self.stage in (CRASH, TIMEOUT):
            return self.message
        return f"{self.error_type}: {self.message}"


def failure_from_exception(exc: BaseException) -> Failure:
    """The failure an exception ends an episode with: a :class:`HiWEError`'s stage (``config`` when it has none),
    ``error`` for any other exception (a bug)."""
    if isinstance(exc, HiWEError):
        stage = exc.stage.value if exc.stage is not None else CONFIG
    else:
        stage = ERROR
    return Failure(stage, type(exc).__name__, str(exc))


def task_check_failure(reason: str) -> Failure:
    """The failure of an episode that raised nothing but whose task check (``evaluate()``) failed."""
    return Failure(TASK_CHECK, TASK_CHECK, reason)
