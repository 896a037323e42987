"""A task in its world: build once, reset by seed, judge.

>>> env = TaskEnv("pick_and_lift")        # doctest: +SKIP
>>> instruction = env.reset(seed=0)       # doctest: +SKIP
"""

from __future__ import annotations

import mujoco
import numpy as np

from hiwe.outcome import Evaluation
from hiwe.sim.world import World, WorldBuilder, WorldConfig
from hiwe.tasks import TASKS
from hiwe.tasks.base import Task


class TaskEnv:
    """One task's world. The model is compiled once; :meth:`reset` re-samples the episode from its seed.

    Args:
        task: a registered task name (``hiwe tasks`` lists them) or a Task instance.
        world_config: camera/physics options.
    """

    #: the suite's name (HiWE's own tasks)
    suite = "hiwe"

    def __init__(self, task: str | Task, world_config: WorldConfig | None = None) -> None:
        self.task: Task = TASKS.make(task) if isinstance(task, str) else task
        builder = WorldBuilder(world_config)
        self.task.build(builder)
        self.world: World = builder.build()
        self.seed: int | None = None
        self.instruction = ""

    def reset(self, seed: int) -> str:
        """Reset physics, the robot and the task's objects from ``seed``; returns the sampled instruction."""
        self.seed = int(seed)
        rng = np.random.default_rng(self.seed)
        w = self.world
        mujoco.mj_resetData(w.model, w.data)
        w.reset_robot()
        self.instruction = self.task.sample_instruction(rng)
        self.task.initialize_episode(w, rng)
        mujoco.mj_forward(w.model, w.data)
        return self.instruction

    def evaluate(self) -> Evaluation:
        """The task's success check on the current state."""
        mujoco.mj_forward(self.world.model, self.world.data)
        return self.task.evaluate(self.world)

    def close(self) -> None:
        """Release rendering resources."""
        self.world.close()
