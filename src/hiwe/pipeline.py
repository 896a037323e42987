"""The HiWE agent: observe -> point -> lift -> plan -> grasp -> move -> evaluate, with per-stage timings.

Each stage receives the previous stage's typed value only: the planner sees the scene description, HGM sees
the fused RGB-D cloud and the object's lifted points, motion sees poses. A :class:`~hiwe.errors.HiWEError`
raised by a stage ends the episode with that stage and its message recorded; nothing else is caught.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from hiwe.env import TaskEnv
from hiwe.errors import HiWEError, ObservationError, PointingError
from hiwe.geometry.cloud import fuse_frames
from hiwe.geometry.image_view import image_scene
from hiwe.geometry.lifting import lift_scene
from hiwe.grasping.hgm import HGM, HGMConfig
from hiwe.grasping.refine import grasp_steps, refine_plan
from hiwe.motion.plan_executor import MotionConfig
from hiwe.perception import POINTERS
from hiwe.types import (
    EpisodeArtefacts,
    EpisodeResult,
    ObjectPoints2D,
    Observation,
    Plan,
    Stage,
    Workspace,
)


@dataclass
class PointerConfig:
    """Which pointer, on which camera(s), with which model.

    ``model``, ``base_url``, ``coords`` and ``device`` go to the backend's constructor only when set, so a
    backend that does not take one says so (ConfigError listing its options).
    """

    backend: str = field(default="oracle", metadata={"help": "pointer backend: oracle (PRIVILEGED ground "
                                                             "truth), qwen (local Qwen-VL), openai (endpoint)"})
    camera: str = field(default="front", metadata={"help": "camera to point on"})
    cameras: tuple[str, ...] = field(default=(), metadata={
        "help": "point on each of these cameras and merge the lifted points by object name (comma list; "
                "empty = camera only)"})
    n_points: int = field(default=5, metadata={"help": "points per object"})
    model: str | None = field(default=None, metadata={
        "help": "qwen: local checkpoint directory; openai: the served model's name"})
    base_url: str | None = field(default=None, metadata={
        "help": "openai: endpoint, e.g. http://localhost:8000/v1 (key from OPENAI_API_KEY)"})
    coords: str | None = field(default=None, metadata={
        "help": "openai: coordinates asked for (norm1000, qwen2.5, pixel, norm1, percent)"})
    device: str | None = field(default=None, metadata={"help": "qwen: auto, cpu, cuda"})

    def views(self) -> tuple[str, ...]:
        """The cameras pointed on, in order."""
        return tuple(self.cameras) or (self.camera,)

    def backend_options(self) -> dict:
        """Constructor options for the backend (``n_points`` and whichever of the model options are set)."""
        opts = {"n_points": self.n_points}
        for key in ("model", "base_url", "coords", "device"):
            if getattr(self, key) is not None:
                opts[key] = getattr(self, key)
        return opts


@dataclass
class PlannerConfig:
    """Which planner and its options: ``rules`` (scripted, non-LLM, the offline default) or a 3DLLM backend,
    ``openai`` (any OpenAI-compatible endpoint: DeepSeek, vLLM, Ollama) or ``hf`` (a local transformers model).

    Fields marked ``agent`` are the agent's; the others go to the backend through ``Planner.from_config``, which
    passes those its constructor takes and refuses one it does not take that is set away from its default. API
    keys are never options: they come from the environment (``api_key_env`` names the variable).
    """

    backend: str = field(default="rules", metadata={
        "agent": True, "help": "planner backend: rules (scripted, non-LLM), openai (chat endpoint), hf (local model)"})
    obstacles: bool = field(default=True, metadata={"agent": True, "help": "give the planner obstacle points"})
    model: str | None = field(default=None, metadata={
        "help": "model name at the endpoint (openai; default $HIWE_LLM_MODEL) or model directory (hf)"})
    base_url: str | None = field(default=None, metadata={
        "help": "OpenAI-compatible endpoint (default $HIWE_LLM_BASE_URL), e.g. https://api.deepseek.com, "
                "http://localhost:8000/v1 (vLLM), http://localhost:11434/v1 (Ollama)"})
    api_key_env: str | None = field(default=None, metadata={
        "help": "environment variable holding the API key (default $HIWE_LLM_API_KEY, then $DEEPSEEK_API_KEY "
                "for deepseek.com or $OPENAI_API_KEY)"})
    response_format: str = field(default="text", metadata={
        "help": "text | json (JSON form in the prompt) | json_object (JSON mode, DeepSeek) | json_schema "
                "(structured output from the plan schema: vLLM, OpenAI)"})
    ablation: str = field(default="none", metadata={
        "help": "planner ablation: none | 2d (plan in front-image pixels, then lift) | one_point | no_obstacles"})
    temperature: float | None = field(default=None, metadata={
        "help": "sampling temperature (None: the endpoint's default; greedy for hf)"})
    max_tokens: int = field(default=8192, metadata={
        "help": "answer token limit, reasoning included (doubled, up to 4x, to retry a truncated answer)"})
    plan_retries: int = field(default=2, metadata={
        "help": "attempts after the first for a rejected, blank or truncated answer (the error is fed back)"})
    timeout_s: float = field(default=120.0, metadata={"help": "limit of one HTTP request, s (openai)"})
    max_retries: int = field(default=2, metadata={"help": "HTTP tries after the first on 429/5xx/timeouts (openai)"})
    retry_backoff_s: float = field(default=1.0, metadata={"help": "first wait between HTTP tries, s; doubles (openai)"})
    send_seed: bool = field(default=True, metadata={"help": "send a seed drawn from the episode seed"})
    cache: bool = field(default=True, metadata={
        "help": "cache answers on disk, keyed by model, messages and parameters (never API keys)"})
    cache_dir: str | None = field(default=None, metadata={
        "help": "cache directory (default $HIWE_LLM_CACHE_DIR, else ~/.cache/hiwe/llm)"})
    device: str = field(default="cpu", metadata={"help": "torch device of the local model (hf)"})


@dataclass
class AgentConfig:
    """The whole agent."""

    pointer: PointerConfig = field(default_factory=PointerConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    hgm: HGMConfig = field(default_factory=HGMConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)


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
        config: the agent configuration (defaults: oracle pointer, rules planner — both offline).
    """

    def __init__(self, config: AgentConfig | None = None) -> None:
        from hiwe.planning.base import make_planner_from_config

        self.config = config or AgentConfig()
        self.planner = make_planner_from_config(self.config.planner)
        self.hgm = HGM(self.config.hgm)
        self._pointer_cls = POINTERS.get(self.config.pointer.backend)
        self._pointer = None

    def _make_pointer(self, env: TaskEnv):
        cfg = self.config.pointer
        if getattr(self._pointer_cls, "name", "") == "oracle":
            # PRIVILEGED: the oracle is told which entities the task considers relevant.
            return POINTERS.make(cfg.backend, env.task.relevant_objects, **cfg.backend_options())
        if self._pointer is None:  # a model is loaded once per agent, not per episode
            opts = cfg.backend_options()
            try:
                takes_n = "n_points" in inspect.signature(self._pointer_cls).parameters
            except (TypeError, ValueError):
                takes_n = True
            if not takes_n:  # a pointer without a points-per-object option (the set model options still go)
                opts.pop("n_points")
            self._pointer = POINTERS.make(cfg.backend, **opts)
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
    ) -> tuple[EpisodeResult, EpisodeArtefacts]:
        """Reset ``env`` with ``seed`` and run one episode.

        Args:
            env: the task environment.
            seed: episode seed (scene, planner and motion sampling).
            instruction: overrides the task's sampled instruction (a user's own wording).
            on_frame: receives a front-camera RGB frame every ``frame_every`` physics steps (video).

        Returns:
            (result, artefacts): what each stage reached produced (the fields of stages not reached stay None).
        """
        sampled = env.reset(seed)
        instruction = instruction or sampled
        rng = np.random.default_rng(seed)
        timer = _Timer()
        art = EpisodeArtefacts()
        failed_stage, reason = None, ""
        sim_t0 = env.world.data.time
        world = env.world

        def frame_cb(w) -> None:
            if on_frame is not None:
                on_frame(w.render_rgb("front"))

        try:
            with timer(Stage.OBSERVE.value):
                obs = world.observe(instruction)
            art.observation = obs
            if on_frame is not None:
                on_frame(obs.cameras["front"].rgb if "front" in obs.cameras else world.render_rgb("front"))
            with timer(Stage.POINT.value):
                pointer = self._make_pointer(env)
                views = self._point_views(pointer, obs, instruction, art)
            pointed = views[0]  # the first camera's answer: pictures, the colours lifted for HGM, the image view
            art.pointed, art.pointed_views = pointed, views
            with timer(Stage.LIFT.value):
                scene = lift_scene(obs, views, Workspace(), obstacles=self.config.planner.obstacles)
                if self.planner.reads_image:  # the planner declares that it reads the pointed image
                    scene = image_scene(scene, obs.cameras[pointed.camera], pointed)
            art.scene = scene
            with timer(Stage.PLAN.value):
                plan = self.planner.plan(scene, rng=rng)
            art.plan = plan
            with timer(Stage.GRASP.value):
                cloud = fuse_frames(obs.cameras.values()) if grasp_steps(plan) else None
                plan, grasps = refine_plan(plan, scene, cloud, self.hgm, rng)
            art.grasps, art.executed_plan = grasps, plan
            self._execute(plan, env, rng, timer, frame_cb, frame_every, art)
        except HiWEError as e:
            failed_stage = e.stage.value if e.stage is not None else "config"
            reason = f"{type(e).__name__}: {e}"
        with timer(Stage.EVALUATE.value):
            ev = env.evaluate()
        success = ev.success and failed_stage is None
        if failed_stage is None and not success:
            reason = f"task check failed: {ev.reason}"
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
            failed_stage=failed_stage, failure_reason=reason, timings_s=timer.t,
            sim_time_s=float(env.world.data.time - sim_t0), info=info,
        )
        return result, art

    # --- motion -------------------------------------------------------------------------------------------
    def _execute(self, plan: Plan, env: TaskEnv, rng, timer: _Timer, frame_cb, frame_every: int,
                 art: EpisodeArtefacts) -> None:
        from hiwe.motion.plan_executor import execute_plan

        art.segments = []
        execute_plan(env.world, plan, self.config.motion, rng=rng, timer=timer, on_step=frame_cb,
                     frame_every=frame_every, segments=art.segments)
