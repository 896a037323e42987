"""robosuite's own tasks for the unchanged HiWE pipeline, judged by robosuite's own ``_check_success()``.

:class:`RobosuiteEnv` wraps a ``robosuite.make(...)`` environment (Panda, robosuite 1.5.2) and offers what
:class:`hiwe.pipeline.HiWEAgent` uses from :class:`hiwe.env.TaskEnv`: ``reset(seed) -> instruction``, ``world``,
``task``, ``evaluate()``. :class:`~hiwe.suites.robosuite_world.RobosuiteWorld` gives robosuite's simulation
HiWE's robot-world API (frames, cameras and the servo conversion are described there), so perception, planning,
HGM and the motion stack run on it as they are.

**Success** is ``env._check_success()`` and nothing else.

Episodes are reset with ``hard_reset=False`` (the model is compiled once, so the servo conversion persists) and
robosuite's own random generator re-seeded in place from the episode seed, so the same seed gives the same
placement.
"""

from __future__ import annotations

import importlib
import logging

import mujoco
import numpy as np

from hiwe.errors import MissingDependencyError, UnknownNameError
from hiwe.outcome import Evaluation
from hiwe.sim.robot_world import ExitCloser
from hiwe.suites.robosuite_tasks import ROBOSUITE_TASKS, RobosuiteTask
from hiwe.suites.robosuite_world import CAMERAS, RobosuiteConfig, RobosuiteWorld

__all__ = ["CAMERAS", "SUITE", "RobosuiteConfig", "RobosuiteEnv", "RobosuiteSuite", "RobosuiteWorld"]

#: robosuite environments still holding a GL context, closed at exit before EGL is torn down.
_LIVE = ExitCloser()


def _robosuite():
    """The robosuite module (imported on first use: it is slow and prints at import)."""
    try:
        rs = importlib.import_module("robosuite")
    except ImportError as e:
        raise MissingDependencyError(
            f"the robosuite suite needs robosuite: pip install 'robosuite==1.5.2' ({e})"
        ) from e
    logging.getLogger("robosuite_logs").setLevel(logging.WARNING)
    return rs


class RobosuiteEnv:
    """A robosuite task as a HiWE environment (``reset`` / ``world`` / ``task`` / ``evaluate``).

    Args:
        task: a name in :data:`hiwe.suites.robosuite_tasks.ROBOSUITE_TASKS` (``Lift``, ``Stack``, ``PickPlaceCan``,
            ``NutAssemblySquare``, ``Door``) or a :class:`~hiwe.suites.robosuite_tasks.RobosuiteTask`.
        config: cameras and image size.
    """

    #: the suite's name (the sensor-only world refuses it: :meth:`hiwe.world.config.WorldModelConfig.check_suite`)
    suite = "robosuite"

    def __init__(self, task: str | RobosuiteTask, config: RobosuiteConfig | None = None) -> None:
        if isinstance(task, str):
            if task not in ROBOSUITE_TASKS:
                raise UnknownNameError("robosuite task", task, list(ROBOSUITE_TASKS))
            task = ROBOSUITE_TASKS[task]
        self.task = task
        self.config = config or RobosuiteConfig()
        rs = _robosuite()
        kwargs = dict(robots="Panda", has_renderer=False, has_offscreen_renderer=True, use_camera_obs=False,
                      ignore_done=True, hard_reset=False, seed=0)
        kwargs.update(task.env_kwargs)
        self.env = rs.make(task.name, **kwargs)
        _LIVE.add(self)
        self.env.reset()
        self.world = RobosuiteWorld(self.env, task, self.config)
        self.world.reset_robot()
        self.seed: int | None = None
        self.instruction = ""

    def reset(self, seed: int) -> str:
        """robosuite's reset with its generator re-seeded from ``seed``; returns the sampled instruction."""
        self.seed = int(seed)
        # robosuite's placement samplers and robot-noise share env.rng: re-seed that generator in place.
        self.env.rng.bit_generator.state = np.random.default_rng(self.seed).bit_generator.state
        self.env.reset()
        self.world.reset_robot()
        self.instruction = self.task.sample_instruction(np.random.default_rng([self.seed, 1]))
        return self.instruction

    def evaluate(self) -> Evaluation:
        """robosuite's own success check, ``env._check_success()``, on the current state (one predicate)."""
        mujoco.mj_forward(self.world.model, self.world.data)
        check = f"robosuite {self.task.name}._check_success()"
        return Evaluation.judge([("check_success", bool(self.env._check_success()), f"{check} is False")], check=check)

    def close(self) -> None:
        """Close the robosuite environment (its renderer)."""
        if getattr(self, "env", None) is not None:
            self.env.close()
            self.env = None
        _LIVE.discard(self)


class RobosuiteSuite:
    """The ``robosuite`` suite: robosuite's tasks through :class:`RobosuiteEnv`."""

    name = "robosuite"

    def tasks(self) -> list[str]:
        """The task names."""
        return sorted(ROBOSUITE_TASKS)

    def make_env(self, task: str, *, grasp_mode: str = "friction") -> RobosuiteEnv:
        """The task's environment (robosuite grasps physically: ``grasp_mode`` must be ``friction``)."""
        return RobosuiteEnv(task, RobosuiteConfig(grasp_mode=grasp_mode))


SUITE = RobosuiteSuite()
