"""The HiWE agent: observe -> point -> lift -> plan -> grasp -> move -> evaluate, with per-stage timings.

Each stage receives the previous stage's typed value only: the planner sees the scene description, HGM sees
the fused RGB-D cloud and the object's lifted points, motion sees poses. A :class:`~hiwe.errors.HiWEError`
raised by a stage ends the episode with that stage and its message recorded; nothing else is caught.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hiwe.baselines.interpreter import InterpreterLimits
from hiwe.config import check_sections
from hiwe.env import TaskEnv
from hiwe.errors import (
    HiWEError,
    ObservationError,
    PointingError,
    failure_from_exception,
    task_check_failure,
)
from hiwe.geometry.image_view import image_scene
from hiwe.grasping.hgm import HGM, HGMConfig
from hiwe.grasping.refine import grasp_steps, refine_plan
from hiwe.motion.plan_executor import MotionConfig
from hiwe.outcome import EpisodeArtefacts, EpisodeResult
from hiwe.perception import POINTERS
from hiwe.perception.config import PointerConfig, make_pointer
from hiwe.planning.config import PlannerConfig
from hiwe.registry import Registry
from hiwe.sim.sensors import SensorConfig
from hiwe.types import ObjectPoints2D, Observation, Plan, Stage
from hiwe.world.config import WorldModelConfig
from hiwe.world.stage import WorldStage


@dataclass(frozen=True)
class AgentConfig:
    """The whole agent: each stage's own configuration (:mod:`hiwe.perception.config`,
    :mod:`hiwe.planning.config`, :class:`hiwe.grasping.hgm.HGMConfig`, :class:`hiwe.motion.plan_executor.MotionConfig`,
    :mod:`hiwe.world.config`; ``sensors``: simulated sensor faults, :class:`hiwe.sim.sensors.SensorConfig`).
    """

    pointer: PointerConfig = field(default_factory=PointerConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    hgm: HGMConfig = field(default_factory=HGMConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    world: WorldModelConfig = field(default_factory=WorldModelConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    policy: Literal["hiwe", "bc", "cap", "voxposer", "robopoint"] = "hiwe"
    """the method (also --method): hiwe (the pipeline of stages above); bc (a keyframe policy trained by hiwe train
    bc, --checkpoint); the paper's comparison systems (docs/baselines.md): cap (Code-as-Policies: the planner
    backend's model writes a program over PRIVILEGED object states), voxposer (the model composes voxel value maps
    over PRIVILEGED segmented clouds), robopoint (the pointer, then one fixed pick / place / push primitive)"""
    program: InterpreterLimits = field(default_factory=InterpreterLimits)
    """cap, voxposer: the restricted interpreter's limits for the model's programs"""
    checkpoint: str = ""
    """--policy bc: the hiwe train bc output directory (or its policy.pt)"""
    max_keyframes: int = 12
    """--policy bc: keyframes executed before the episode is judged"""

    def agent(self) -> AgentConfig:
        """The agent part alone (a command's configuration extends this class with its own options)."""
        return AgentConfig(pointer=self.pointer, planner=self.planner, hgm=self.hgm, motion=self.motion,
                           world=self.world, sensors=self.sensors, policy=self.policy, program=self.program,
                           checkpoint=self.checkpoint, max_keyframes=self.max_keyframes)

    def check_suite(self, suite: str) -> None:
        """Refuse stage backends that do not model ``suite``'s scenes (the sensor-only world, the lite pointer).

        Raises:
            ConfigError: naming the option that runs the suite.
        """
        if self.policy in ("bc", "cap", "voxposer"):  # no pointer or world model runs
            return
        self.world.check_suite(suite)
        self.pointer.check_suite(suite)

    def check_sections(self) -> None:
        """Refuse a pointer or planner backend section that is set but not selected
        (:func:`hiwe.config.check_sections`); the commands that run one agent call it.

        Raises:
            ConfigError: naming the section's option and the selected backend.
        """
        check_sections([self.pointer], "pointer")
        check_sections([self.planner], "planner")


#: The methods of ``AgentConfig.policy`` (``--method``): name -> agent class taking the AgentConfig.
METHODS = Registry("method")
METHODS.add("hiwe", "hiwe.pipeline:HiWEAgent")
METHODS.add("bc", "hiwe.bc.policy:BCAgent")
METHODS.add("cap", "hiwe.baselines.cap:CaPAgent")
METHODS.add("voxposer", "hiwe.baselines.voxposer:VoxPoserAgent")
METHODS.add("robopoint", "hiwe.baselines.robopoint:RoboPointAgent")


def make_agent(config: AgentConfig | None = None):
    """The agent ``config.policy`` names (:data:`METHODS`): a :class:`HiWEAgent`, a
    :class:`hiwe.bc.policy.BCAgent`, or a baseline of :mod:`hiwe.baselines`."""
    config = config or AgentConfig()
    return METHODS.get(config.policy)(config)


class _Timer:
    def __init__(self) -> None:
        self.t: dict[str, float] = {}

    @contextmanager
    def __call__(self, key: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.t[key] = self.t.get(key, 0.0) + time.perf_counter() - t0


class HiWEAgent:
    """Runs HiWE episodes in a :class:`~hiwe.env.TaskEnv`.

    Args:
        config: the agent configuration (defaults: the lite pointer trained here, the rules planner, the
            sensor-only world — all offline).
    """

    def __init__(self, config: AgentConfig | None = None) -> None:
        from hiwe.planning.base import make_planner_from_config

        self.config = config or AgentConfig()
        self.planner = make_planner_from_config(self.config.planner)
        self.hgm = HGM(self.config.hgm)
        self.world_stage = WorldStage(self.config.world, self.config.sensors)
        self._pointer_cls = POINTERS.get(self.config.pointer.backend)
        self._is_oracle = getattr(self._pointer_cls, "name", "") == "oracle"
        # A model is loaded once per agent (here, so that a bad option fails before any episode), not per episode.
        self._pointer = None if self._is_oracle else make_pointer(self.config.pointer)

    def _make_pointer(self, env: TaskEnv):
        if self._is_oracle:  # PRIVILEGED: the oracle is told which entities the task considers relevant.
            return make_pointer(self.config.pointer, env.task.relevant_objects)
        return self._pointer

    def _point_views(self, pointer, obs: Observation, instruction: str,
                     art: EpisodeArtefacts) -> list[ObjectPoints2D]:
        """Point on every configured camera; a view that fails is recorded, all failing raises the first error."""
        answers, failures = [], {}
        first_error: PointingError | None = None
        for cam in self.config.pointer.views():
            if cam not in obs.cameras:
                raise ObservationError(f"camera {cam!r} is not observed; observed: {', '.join(obs.cameras)}")
            try:
                answers.append(pointer.point(obs.cameras[cam], instruction))
            except PointingError as e:
                failures[cam] = f"{type(e).__name__}: {e}"
                first_error = first_error or e
        if failures:
            art.pointing_failures = failures
        if not answers:
            raise first_error
        return answers

    # --- the episode --------------------------------------------------------------------------------------
    def run_episode(
        self,
        env: TaskEnv,
        seed: int,
        *,
        instruction: str | None = None,
        on_frame: Callable[[np.ndarray], None] | None = None,
        frame_every: int = 25,
        on_step: Callable[[object], None] | None = None,
    ) -> tuple[EpisodeResult, EpisodeArtefacts]:
        """Reset ``env`` with ``seed`` and run one episode.

        Args:
            env: the task environment.
            seed: episode seed (scene, planner and motion sampling).
            instruction: overrides the task's sampled instruction (a user's own wording).
            on_frame: receives a front-camera RGB frame every ``frame_every`` physics steps (video).
            on_step: called with the world once after the reset and after every physics step of the motion
                (demonstration recording, :class:`hiwe.demos.episode.Recorder`).

        Returns:
            (result, artefacts): what each stage reached produced (the fields of stages not reached stay None).
        """
        self.config.check_suite(getattr(env, "suite", "hiwe"))  # ConfigError before anything runs
        sampled = env.reset(seed)
        instruction = instruction or sampled
        rng = np.random.default_rng(seed)
        timer = _Timer()
        art = EpisodeArtefacts()
        failure = None
        sim_t0 = env.world.data.time
        world = env.world

        calls = 0

        def frame_cb(w) -> None:
            nonlocal calls
            calls += 1
            if on_step is not None:
                on_step(w)
            if on_frame is not None and (on_step is None or calls % frame_every == 0):
                on_frame(w.render_rgb("front"))

        if on_step is not None:
            on_step(world)

        try:
            with timer(Stage.OBSERVE.value):
                obs, dropped = self.world_stage.observe(world, instruction, seed)
            art.observation = obs
            if dropped:
                art.pointing_failures = {c: f"{type(e).__name__}: {e}" for c, e in dropped.items()}
            if on_frame is not None:
                on_frame(obs.cameras["front"].rgb if "front" in obs.cameras else world.render_rgb("front"))
            with timer(Stage.POINT.value):
                pointer = self._make_pointer(env)
                views = self._point_views(pointer, obs, instruction, art)
            pointed = views[0]  # the first camera's answer: pictures, the colours lifted for HGM, the image view
            art.pointed, art.pointed_views = pointed, views
            with timer(Stage.LIFT.value):
                scene, cloud_of, motion_scene = self.world_stage.describe(
                    world, obs, views, obstacles=self.config.planner.obstacles, seed=seed)
                if self.planner.reads_image:  # the planner declares that it reads the pointed image
                    scene = image_scene(scene, obs.cameras[pointed.camera], pointed)
            art.scene = scene
            with timer(Stage.PLAN.value):
                plan = self.planner.plan(scene, rng=rng)
            art.plan = plan
            with timer(Stage.GRASP.value):
                cloud = cloud_of() if grasp_steps(plan) else None
                art.cloud, art.hgm_results = cloud, []
                plan, grasps = refine_plan(plan, scene, cloud, self.hgm, rng, results=art.hgm_results)
            art.grasps, art.executed_plan = grasps, plan
            self._execute(plan, env, rng, timer, frame_cb, 1 if on_step is not None else frame_every, art,
                          motion_scene)
        except HiWEError as e:
            failure = failure_from_exception(e)
        with timer(Stage.EVALUATE.value):
            ev = env.evaluate()
        success = ev.success and failure is None
        if failure is None and not success:
            failure = task_check_failure(ev.reason)
        info = ev.info
        info["grasp_mode"] = env.world.config.grasp_mode
        if art.pointed is not None:
            info["pointer_answer"] = art.pointed.raw_text
        if len(art.pointed_views or ()) > 1:
            info["pointer_answers"] = {v.camera: v.raw_text for v in art.pointed_views}
        if art.pointing_failures is not None:
            info["pointing_failures"] = art.pointing_failures
        if art.plan is not None:
            info["plan_text"] = art.plan.raw_text
        if art.grasps is not None:
            info["grasps"] = [
                {"object": g.object_name, "position": g.pose[:3, 3].round(4).tolist(),
                 "approach": g.pose[:3, 2].round(3).tolist(), "width": round(g.width, 4),
                 "candidates": g.n_candidates, "collision_free": g.n_collision_free}
                for g in art.grasps
            ]
        if art.segments is not None:
            info["segments"] = art.segments
        result = EpisodeResult(
            task=env.task.name, seed=int(seed), instruction=instruction, success=success,
            failure=failure, timings_s=timer.t,
            sim_time_s=float(env.world.data.time - sim_t0), info=info,
        )
        return result, art

    # --- motion -------------------------------------------------------------------------------------------
    def _execute(self, plan: Plan, env: TaskEnv, rng, timer: _Timer, frame_cb, frame_every: int,
                 art: EpisodeArtefacts, scene=None) -> None:
        from hiwe.motion.plan_executor import execute_plan

        art.segments, art.paths = [], []
        execute_plan(env.world, plan, self.config.motion, rng=rng, timer=timer, on_step=frame_cb,
                     frame_every=frame_every, segments=art.segments, scene=scene, paths=art.paths)
