"""Suites: where episodes come from. ``hiwe`` (HiWE's own MuJoCo tasks) or ``robosuite`` (robosuite's own tasks,
judged by robosuite's own success checks).

A suite is an object with ``tasks() -> list[str]`` and ``make_env(task, *, grasp_mode) -> env``; the env offers
what :class:`hiwe.pipeline.HiWEAgent` uses: ``reset(seed) -> instruction``, ``world`` (the
:class:`hiwe.sim.robot_world.RobotWorld` API), ``task`` (``name``, ``instructions``, ``relevant_objects``),
``evaluate() ->`` :class:`hiwe.outcome.Evaluation` (named predicates, ``success``, ``reason``, ``info``) and
``close()``. Suites register like every other extension point::

    from hiwe.suites import SUITES
    SUITES.add("mine", "my_package.suite:SUITE")
"""

from hiwe.registry import Registry

SUITES = Registry("suite")
SUITES.add("hiwe", "hiwe.suites.native:SUITE")
SUITES.add("robosuite", "hiwe.suites.robosuite_env:SUITE")


def make_env(suite: str, task: str, *, grasp_mode: str = "friction"):
    """An environment for ``task`` of ``suite`` (UnknownNameError lists the valid names)."""
    return SUITES.get(suite).make_env(task, grasp_mode=grasp_mode)


__all__ = ["SUITES", "make_env"]
