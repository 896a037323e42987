"""Run a task's PRIVILEGED scripted reference solution through the agent's motion stack.

As RLBench's built-in demos, this proves a task solvable with this robot, these grasp mechanics and this
motion stack; it reads true object poses and is never part of the agent.
"""

from __future__ import annotations

import time

import numpy as np

from hiwe.env import TaskEnv
from hiwe.errors import HiWEError
from hiwe.motion.plan_executor import MotionConfig, execute_plan


def run_reference(env: TaskEnv, seed: int, motion: MotionConfig | None = None) -> dict:
    """Reset ``env`` with ``seed``, execute the task's reference plan, and judge it.

    Returns:
        ``{"task", "seed", "grasp_mode", "success", "failed_stage", "reason", "wall_s", "sim_s", "plan"}``.
    """
    env.reset(seed)
    t0, sim0 = time.perf_counter(), env.world.data.time
    failed, reason, plan_text = None, "", ""
    try:
        plan = env.task.reference_plan(env.world)
        plan_text = plan.raw_text
        execute_plan(env.world, plan, motion, rng=np.random.default_rng(seed))
    except HiWEError as e:
        failed = e.stage.value if e.stage is not None else "config"
        reason = f"{type(e).__name__}: {e}"
    ev = env.evaluate()
    ok = ev.success and failed is None
    if failed is None and not ok:
        reason = f"task check failed: {ev.reason}"
    return {
        "task": env.task.name, "seed": int(seed), "grasp_mode": env.world.config.grasp_mode, "success": ok,
        "failed_stage": failed, "reason": reason, "wall_s": time.perf_counter() - t0,
        "sim_s": float(env.world.data.time - sim0), "plan": plan_text,
    }
