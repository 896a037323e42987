"""A RoboPoint-style baseline (the paper's real-world comparison) as a method of the evaluation harness:
``hiwe eval --method robopoint``.

The pointer (any backend, ``--pointer.backend``) points at the objects the instruction names and the depth lifting
turns the points into 3D points, exactly as in HiWE; then, instead of a planning stage and HGM, *one fixed
primitive* acts on the points:

- the instruction's verb picks the primitive (:func:`hiwe.planning.instruction.parse_instruction`, a keyword
  parser): pick (and lift), pick and place, or push;
- the instruction's nouns pick the pointed objects it acts on (:func:`hiwe.planning.instruction.resolve_object`);
- the primitive is :class:`hiwe.baselines.actions.ActionLog`'s (the same pick / place_on / push as the CaP
  baseline's), given each object as the box of its lifted points (its bottom assumed on the table, z = 0: a
  camera rarely sees an object's bottom) and a top-down grasp across the points' narrowest horizontal side.

It never reads the simulator's state: the pointer and the lifting are the HiWE stages (the oracle pointer, when
chosen, is PRIVILEGED as everywhere). Motion is the same IK + OMPL stack. An instruction none of the three
primitives fits (open a drawer, turn a tap...) fails in the plan stage with a typed error: the baseline has no way
to do it, which is the point of the comparison.

Differences from RoboPoint (Yuan et al. 2024): RoboPoint is a VLM fine-tuned to predict affordance points, and
its real-robot evaluation maps the points to a scripted pick-and-place; here the pointer is whichever backend is
configured (the lite pointer by default), and the primitive also pushes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hiwe.baselines.actions import ActionLog
from hiwe.baselines.objects import ObjectState, points_state
from hiwe.errors import PlanningError, ProgramError
from hiwe.geometry.top_down import top_down_yaw
from hiwe.pipeline import AgentConfig, HiWEAgent
from hiwe.planning.base import Planner
from hiwe.planning.instruction import parse_instruction, resolve_object
from hiwe.planning.protocol import parse_plan
from hiwe.types import Plan, SceneDescription, SceneObject


def pointed_state(obj: SceneObject) -> ObjectState:
    """The box of a lifted object's points, its bottom at the table (:func:`hiwe.baselines.objects.points_state`);
    a push starts behind the farthest pointed point."""
    return points_state(obj.name, obj.points, on_table=True)


class _PointedActions(ActionLog):
    """ActionLog whose top-down grasp closes across the pointed points' narrowest side (the yaw of the box of
    :func:`pointed_state` is unknown; its corners are the points)."""

    def __init__(self, scene: SceneDescription, objects: list[SceneObject]) -> None:
        super().__init__({o.name: pointed_state(o) for o in objects}, scene.tcp_position, scene.workspace)

    def grasp_yaw(self, o: ObjectState) -> float:
        return top_down_yaw(o.corners)[0]


class PrimitivePlanner(Planner):
    """The fixed primitive of the RoboPoint-style baseline (see the module docstring): not a planner of waypoints,
    but registered nowhere and given the :class:`~hiwe.planning.base.Planner` interface so that the HiWE agent's
    episode runs it in the plan stage."""

    name = "robopoint-primitive"

    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        """The primitive's plan for ``scene.instruction`` over the pointed objects of ``scene``.

        Raises:
            PlanningError: no primitive fits the instruction, an object it names was not pointed at, or a
                waypoint would leave the workspace.
        """
        try:
            intent = parse_instruction(scene.instruction)
            obj = resolve_object(intent.obj, scene)
            dest = resolve_object(intent.target, scene) if intent.skill == "put" and intent.target else None
        except PlanningError as e:
            why = str(e).removeprefix("rules planner: ")
            raise PlanningError(f"robopoint: no fixed primitive for this instruction: {why}") from None
        acts = _PointedActions(scene, [o for o in (obj, dest) if o is not None])
        try:
            if dest is None:
                primitive = f"pick {obj.name!r}"
                acts.pick(obj.name)
            elif intent.pushing:
                primitive = f"push {obj.name!r} onto {dest.name!r}"
                acts.push(obj.name, acts.objects[dest.name].center[:2])
            else:
                primitive = f"pick {obj.name!r} and place it on {dest.name!r}"
                acts.pick(obj.name)
                acts.place_on(dest.name)
        except ProgramError as e:
            raise PlanningError(f"robopoint: {e}") from None
        text = "\n".join([f"# robopoint fixed primitive: {primitive}", *acts.lines])
        return parse_plan(text, scene.workspace, max_waypoints=20, object_names=[o.name for o in scene.objects])


class RoboPointAgent(HiWEAgent):
    """``--method robopoint``: the HiWE agent's observe, point and lift stages, then one fixed primitive
    (:class:`PrimitivePlanner`) instead of the planner and HGM, executed by the same motion stack.

    Args:
        config: the agent configuration; ``pointer``, ``world``, ``sensors`` and ``motion`` are used, ``planner``
            and ``hgm`` are not.
    """

    method = "robopoint"

    def __init__(self, config: AgentConfig | None = None) -> None:
        super().__init__(config)
        self.planner = PrimitivePlanner()

    def run_episode(self, env, seed: int, **kw: Any):
        """One episode (:meth:`hiwe.pipeline.HiWEAgent.run_episode`); its info also names the method."""
        result, art = super().run_episode(env, seed, **kw)
        result.info["policy"] = self.method
        return result, art
