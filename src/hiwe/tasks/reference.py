"""Run a task's PRIVILEGED scripted reference solution through the agent's motion stack.

As RLBench's built-in demos, this proves a task solvable with this robot, these grasp mechanics and this
motion stack; it reads true object poses and is never part of the agent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hiwe.artefacts import write_episode_artefacts
from hiwe.env import TaskEnv
from hiwe.errors import HiWEError, failure_from_exception, task_check_failure
from hiwe.motion.plan_executor import MotionConfig, execute_plan


def run_reference(env: TaskEnv, seed: int, motion: MotionConfig | None = None, *,
                  out_dir: str | Path | None = None, video: bool = False,
                  on_step: Callable[[object], None] | None = None) -> dict:
    """Reset ``env`` with ``seed``, execute the task's reference plan, and judge it.

    Args:
        env: the task environment.
        seed: episode seed.
        motion: the motion stack's options (default: the agent's).
        out_dir: when given, the returned record is also written there as ``result.json``
            (:func:`hiwe.artefacts.write_episode_artefacts`), with its ``artefacts``.
        video: with ``out_dir``, also record the front camera (every 25 physics steps) as ``episode.mp4``.
        on_step: called with the world once after the reset and after every physics step (demonstration
            recording, :class:`hiwe.demos.episode.Recorder`).

    Returns:
        ``{"task", "seed", "instruction", "grasp_mode", "success", "failed_stage", "reason", "wall_s", "sim_s",
        "plan"}``
        (plain JSON data): ``failed_stage`` and ``reason`` are those of the episode's :class:`~hiwe.errors.Failure`
        (:func:`~hiwe.errors.failure_from_exception`, :func:`~hiwe.errors.task_check_failure`); None and "" on
        success.
    """
    instruction = env.reset(seed)
    t0, sim0 = time.perf_counter(), env.world.data.time
    failure, plan_text = None, ""
    frames: list[np.ndarray] | None = [] if out_dir is not None and video else None
    calls = 0

    def step_cb(w) -> None:
        nonlocal calls
        calls += 1
        if on_step is not None:
            on_step(w)
        if frames is not None and (on_step is None or calls % 25 == 0):
            frames.append(w.render_rgb("front"))

    if on_step is not None:
        on_step(env.world)
    try:
        plan = env.task.reference_plan(env.world)
        plan_text = plan.raw_text
        execute_plan(env.world, plan, motion, rng=np.random.default_rng(seed),
                     on_step=step_cb if on_step is not None or frames is not None else None,
                     frame_every=1 if on_step is not None else 25)
    except HiWEError as e:
        failure = failure_from_exception(e)
    ev = env.evaluate()
    ok = ev.success and failure is None
    if failure is None and not ok:
        failure = task_check_failure(ev.reason)
    record = {
        "task": env.task.name, "seed": int(seed), "instruction": instruction,
        "grasp_mode": env.world.config.grasp_mode, "success": ok,
        "failed_stage": failure.failed_stage if failure else None, "reason": failure.reason if failure else "",
        "wall_s": time.perf_counter() - t0, "sim_s": float(env.world.data.time - sim0), "plan": plan_text,
    }
    if out_dir is not None:
        write_episode_artefacts(out_dir, record=record, video_frames=frames, points=False)
    return record
