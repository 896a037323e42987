"""The outcome stage's values: a task's judgement (:class:`Evaluation`), an episode's result
(:class:`EpisodeResult`, with its typed :class:`~hiwe.errors.Failure`) and what each stage produced on the way
(:class:`EpisodeArtefacts`). The conventions are those of :mod:`hiwe.types`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hiwe.errors import Failure
from hiwe.types import Grasp, ObjectPoints2D, Observation, Plan, SceneDescription

if TYPE_CHECKING:
    import numpy as np

    from hiwe.geometry.cloud import PointCloud
    from hiwe.grasping.hgm import HGMResult


@dataclass(frozen=True)
class Evaluation:
    """A task's judgement of the current simulator state (the outcome stage's value).

    Attributes:
        predicates: the task's named success conditions and whether each holds (e.g. ``{"over_target": True,
            "resting": True, "released": False}``), in the task's order; at least one.
        reason: what failed, for a user ("" on success).
        extras: measured quantities kept with the episode (``lifted_m``, ``lid_open_deg``, ...), by name, in order.
    """

    predicates: dict[str, bool]
    reason: str = ""
    extras: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.predicates:
            raise ValueError("Evaluation: a task judges at least one predicate")
        object.__setattr__(self, "predicates", {k: bool(v) for k, v in self.predicates.items()})

    @property
    def success(self) -> bool:
        """True when every predicate holds."""
        return all(self.predicates.values())

    @property
    def info(self) -> dict[str, object]:
        """What an episode stores of it (:attr:`EpisodeResult.info`): the extras, then ``reason``, then the named
        ``predicates``."""
        return {**self.extras, "reason": self.reason, "predicates": dict(self.predicates)}

    @classmethod
    def judge(cls, checks: list[tuple[str, bool, str]], **extras: object) -> Evaluation:
        """From ``(name, holds, why)`` checks: ``reason`` joins, with "; ", the non-empty ``why`` of each that fails.

        Args:
            checks: predicate name, whether it holds, what to say when it does not ("": nothing).
            **extras: measured quantities (see :attr:`extras`).
        """
        reason = "; ".join(why for _, ok, why in checks if not ok and why)
        return cls({name: ok for name, ok, _ in checks}, reason, dict(extras))


@dataclass(frozen=True)
class EpisodeResult:
    """The outcome of one episode.

    Attributes:
        task: task name.
        seed: episode seed.
        instruction: the instruction used.
        success: the task's success check.
        failure: why it did not succeed (the stage, the error type, the message); None on success.
        timings_s: stage -> wall seconds spent in it (summed over calls).
        sim_time_s: simulated seconds executed.
        config: the run's configuration, as plain data.
        info: task-specific details from ``evaluate()`` and artefact paths.
    """

    task: str
    seed: int
    instruction: str
    success: bool
    failure: Failure | None
    timings_s: dict[str, float]
    sim_time_s: float = 0.0
    config: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def failed_stage(self) -> str | None:
        """The stage that failed (None on success or when the task check alone failed), as stored in records."""
        return self.failure.failed_stage if self.failure is not None else None

    @property
    def failure_reason(self) -> str:
        """``"ErrorType: message"`` or ``"task check failed: reason"``; "" on success (as stored in records)."""
        return self.failure.reason if self.failure is not None else ""


@dataclass
class EpisodeArtefacts:
    """What one episode produced, stage by stage; a field stays None when its stage was not reached.

    The agent fills it as the episode proceeds (so it is not frozen); after ``run_episode`` returns it is a
    record, read by the artefact writers.

    Attributes:
        observation: the observation the pointer saw.
        pointed: the first pointed camera's answer (pictures; the view of the ``2d`` planner ablation).
        pointed_views: every pointed camera's answer, in the configured order.
        pointing_failures: camera -> ``"ErrorType: message"`` for the views whose pointing failed.
        scene: the lifted scene the planner read (an :class:`ImageScene` when the planner reads the image).
        plan: the planner's plan, before HGM refined its grasps.
        grasps: HGM's grasps, one per ``grasp=`` waypoint, in plan order.
        executed_plan: the plan executed (grasp waypoints and their pre-grasps replaced by HGM's poses).
        segments: per-segment motion records (dicts of timings and errors), in execution order.
        cloud: the fused RGB-D cloud HGM read (world frame, robot excluded), when a grasp was planned.
        hgm_results: HGM's full result per grasp (crop, target, every candidate and the collision filter's verdict,
            the selected index), in plan order.
        paths: per executed motion step ``{"step": plan step (1-based), "t_start": simulated time its execution
            started (s), "q": (T, 7) planned joint path (rad)}``.
    """

    observation: Observation | None = None
    pointed: ObjectPoints2D | None = None
    pointed_views: list[ObjectPoints2D] | None = None
    pointing_failures: dict[str, str] | None = None
    scene: SceneDescription | None = None
    plan: Plan | None = None
    grasps: list[Grasp] | None = None
    executed_plan: Plan | None = None
    segments: list[dict] | None = None
    cloud: PointCloud | None = None
    hgm_results: list[HGMResult] | None = None
    paths: list[dict] | None = None


def frame_stepper(on_step: Callable[[Any], None] | None, on_frame: Callable[[np.ndarray], None] | None,
                  frame_every: int) -> Callable[[Any], None]:
    """The per-physics-step callback of an episode's motion: ``on_step(world)`` after every step, and
    ``on_frame`` with a front-camera RGB frame every ``frame_every`` steps (a video)."""
    calls = 0

    def step(world: Any) -> None:
        nonlocal calls
        calls += 1
        if on_step is not None:
            on_step(world)
        if on_frame is not None and calls % frame_every == 0:
            on_frame(world.render_rgb("front"))

    return step
