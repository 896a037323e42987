"""Plan refinement by grasps: each ``grasp=<object>`` waypoint of a plan (and its pre-grasp) takes HGM's pose.

World frame = robot base frame, metres. HGM sees only the fused cloud and the lifted scene object (its 3D points
and the colours lifted with them), never the images or the pointer's pixels.

- **The grasp waypoint** takes the selected grasp's TCP position, approach (the pose's z column) and yaw.
- **Its pre-grasp**, the last waypoint before it, moves onto the grasp's approach line, as far back from the grasp
  as it was from the planned grasp waypoint (clipped to [0.05, 0.20] m), with the grasp's orientation; it stays as
  planned when that point lies outside the workspace.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from hiwe.errors import PlanValidationError
from hiwe.geometry.cloud import PointCloud
from hiwe.geometry.rotations import yaw_of
from hiwe.grasping.hgm import HGM, HGMResult
from hiwe.types import Grasp, Plan, PlanStep, SceneDescription, Waypoint

#: The pre-grasp's distance back from the grasp along its approach, metres (low, high).
PREGRASP_RANGE = (0.05, 0.20)


def grasp_steps(plan: Plan) -> list[int]:
    """Indices into ``plan.steps`` of the waypoints that name an object to grasp, in order."""
    return [i for i, s in enumerate(plan.steps) if isinstance(s, Waypoint) and s.grasp]


def _move_pregrasp(steps: list[PlanStep], i: int, planned: Waypoint, pose: np.ndarray,
                   scene: SceneDescription, pregrasp_range: tuple[float, float] = PREGRASP_RANGE) -> None:
    """Put the last waypoint before ``steps[i]`` on the (4, 4) grasp ``pose``'s approach line (in place)."""
    R, p = pose[:3, :3], pose[:3, 3]
    for j in range(i - 1, -1, -1):
        prev = steps[j]
        if isinstance(prev, Waypoint):
            d = float(np.clip(np.linalg.norm(prev.position - planned.position), *pregrasp_range))
            pre = p - R[:, 2] * d
            if scene.workspace.contains(pre):
                steps[j] = replace(prev, position=pre, approach=R[:, 2].copy(), yaw_deg=yaw_of(R))
            return


def refine_plan(
    plan: Plan, scene: SceneDescription, cloud: PointCloud | None, hgm: HGM, rng: np.random.Generator | None,
    results: list[HGMResult] | None = None, pregrasp_range: tuple[float, float] = PREGRASP_RANGE,
) -> tuple[Plan, list[Grasp]]:
    """Replace each ``grasp=<object>`` waypoint of ``plan`` (and its pre-grasp) by HGM's grasp on the object.

    Args:
        plan: the planner's plan (world frame).
        scene: the lifted scene; HGM reads the grasped object's 3D points and colours from it.
        cloud: the fused RGB-D cloud of the scene (world frame, robot excluded); may be None when the plan has no
            grasp waypoint (:func:`grasp_steps` is empty).
        hgm: the grasping module.
        rng: the episode's generator (HGM's candidate sampling draws from it, grasp by grasp in plan order).
        results: when given, each grasp's full :class:`~hiwe.grasping.hgm.HGMResult` is appended to it (the
            recording draws the candidates; the grasps are the same either way).
        pregrasp_range: the pre-grasp's distance back along the refined grasp's approach is the planned one,
            clipped to this (low, high), metres.

    Returns:
        (the refined plan, its ``raw_text`` kept; the grasps, one per grasp waypoint in plan order). A plan without
        grasp waypoints comes back as it is, with no grasps.

    Raises:
        PlanValidationError: a waypoint grasps an object that is not in the scene (with HGM's ``use_points``).
        GraspError: HGM found no grasp.
    """
    idx = grasp_steps(plan)
    if not idx:
        return plan, []
    if cloud is None:
        raise ValueError("refine_plan: the plan grasps, but no fused cloud was given")
    steps = list(plan.steps)
    names = {o.name for o in scene.objects}
    grasps = []
    for i in idx:
        wp = steps[i]
        assert isinstance(wp, Waypoint)
        obj = scene.object(wp.grasp) if wp.grasp in names else None
        if obj is None and hgm.config.use_points:
            raise PlanValidationError(f"step {i + 1} grasps {wp.grasp!r}, which is not in the scene")
        if results is None:
            g = hgm.grasp(obj, cloud, preferred_approach=wp.approach, rng=rng)
        else:
            results.append(hgm.solve(obj, cloud, preferred_approach=wp.approach, rng=rng))
            g = results[-1].grasp
        grasps.append(g)
        R, p = g.pose[:3, :3], g.pose[:3, 3]
        steps[i] = replace(wp, position=p.copy(), approach=R[:, 2].copy(), yaw_deg=yaw_of(R))
        _move_pregrasp(steps, i, wp, g.pose, scene, pregrasp_range)
    return Plan(tuple(steps), plan.raw_text), grasps


__all__ = ["PREGRASP_RANGE", "grasp_steps", "refine_plan"]
