"""The ``hiwe`` suite: HiWE's own tasks (:data:`hiwe.tasks.TASKS`) in HiWE's MuJoCo world."""

from __future__ import annotations

from hiwe.env import TaskEnv


class HiWESuite:
    """HiWE's own tasks, one :class:`~hiwe.env.TaskEnv` each."""

    name = "hiwe"

    def tasks(self) -> list[str]:
        """Registered task names."""
        from hiwe.tasks import TASKS

        return TASKS.names()

    def make_env(self, task: str, *, grasp_mode: str = "friction") -> TaskEnv:
        """The task's environment (``grasp_mode``: ``friction`` or ``attach``)."""
        from hiwe.sim.world import WorldConfig

        return TaskEnv(task, WorldConfig(grasp_mode=grasp_mode))


SUITE = HiWESuite()
