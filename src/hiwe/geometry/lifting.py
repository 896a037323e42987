"""Depth lifting: named image points -> named 3D points in the robot base frame, plus obstacles.

This is HiWE's bridge between PointVLM and 3DLLM. Each 2D point takes the depth under it (nearest pixel; the
median of its valid 3x3 neighbours when that pixel is invalid), is deprojected with K and T_world_camera, and
keeps its object's name. Points with no valid depth are dropped; an object left with none is a LiftingError.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hiwe.errors import LiftingError
from hiwe.geometry.camera import deproject
from hiwe.types import CameraFrame, ObjectPoints2D, Observation, SceneDescription, SceneObject, Workspace

#: Entities never reported as obstacles.
_NOT_OBSTACLES = ("table", "robot")


def depth_at(frame: CameraFrame, uv: np.ndarray) -> np.ndarray:
    """(N,) depth under each (u, v) pixel (metres): nearest pixel, else the median of its valid 3x3 block."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    h, w = frame.depth.shape
    out = np.full(len(uv), np.nan)
    for i, (u, v) in enumerate(uv):
        iu, iv = int(round(u)), int(round(v))
        if not (0 <= iu < w and 0 <= iv < h):
            continue
        d = frame.depth[iv, iu]
        if not np.isfinite(d):
            block = frame.depth[max(iv - 1, 0) : iv + 2, max(iu - 1, 0) : iu + 2]
            d = np.nanmedian(block) if np.isfinite(block).any() else np.nan
        out[i] = d
    return out


def lift_points(frame: CameraFrame, uv: np.ndarray) -> np.ndarray:
    """World points (M, 3) of the pixels with valid depth (M <= N; invalid ones dropped)."""
    d = depth_at(frame, uv)
    ok = np.isfinite(d)
    return deproject(np.asarray(uv, dtype=float).reshape(-1, 2)[ok], d[ok], frame.K, frame.T_world_camera)


def colors_at(frame: CameraFrame, uv: np.ndarray) -> np.ndarray | None:
    """(M, 3) uint8 RGB under the (N, 2) pixels ``uv`` (each rounded to the nearest pixel), in order, those outside
    the image left out (M <= N); None when all are outside."""
    iuv = np.rint(uv).astype(int)
    h, w = frame.depth.shape
    ok = (iuv[:, 0] >= 0) & (iuv[:, 0] < w) & (iuv[:, 1] >= 0) & (iuv[:, 1] < h)
    return frame.rgb[iuv[ok, 1], iuv[ok, 0]] if ok.any() else None


def scene_object(name: str, points: np.ndarray, colors: np.ndarray | None = None) -> SceneObject:
    """A SceneObject from its (N, 3) points (and (M, 3) uint8 colours): centre and extent of their axis-aligned
    bounding box."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return SceneObject(name=name, points=points, center=(lo + hi) / 2.0, extent=hi - lo, colors=colors)


def obstacle_points(frame: CameraFrame, exclude_ids: Iterable[int], per_entity: int = 12) -> np.ndarray:
    """Points on the other segmented surfaces of ``frame`` (table, robot and ``exclude_ids`` left out).

    Uses the frame's instance segmentation (in simulation, the renderer's; on a real robot, any segmenter).
    Returns (M, 3) world points, metres, ``per_entity`` spread points per surface.
    """
    from hiwe.perception.oracle import spread_points

    if frame.segmentation is None:
        return np.zeros((0, 3))
    skip = set(exclude_ids) | {i for i, n in frame.id_to_name.items() if n in _NOT_OBSTACLES} | {-1}
    pts = []
    for eid in np.unique(frame.segmentation):
        if int(eid) in skip:
            continue
        uv = spread_points(frame.segmentation == eid, per_entity, erode=1)
        if len(uv):
            pts.append(lift_points(frame, uv))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def lift_scene(
    obs: Observation,
    pointed: ObjectPoints2D | list[ObjectPoints2D],
    workspace: Workspace | None = None,
    *,
    obstacles: bool = True,
    obstacle_points_per_entity: int = 12,
) -> SceneDescription:
    """Lift a pointer's answer(s) into the scene description a planner reads.

    Args:
        obs: the observation whose frames were pointed on.
        pointed: one answer, or answers from several cameras (points of the same object merge).
        workspace: end-effector workspace (default :class:`Workspace`).
        obstacles: include obstacle points (the ``no_obstacles`` planner ablation turns this off).
        obstacle_points_per_entity: points per obstacle surface per camera.

    Each object's ``colors`` are those under its pixels in the first answer's image (:func:`colors_at`).

    Raises:
        LiftingError: an object has no valid depth under any of its points, or a camera is missing.
    """
    answers = [pointed] if isinstance(pointed, ObjectPoints2D) else list(pointed)
    colors: dict[str, np.ndarray | None] = {}
    merged: dict[str, list[np.ndarray]] = {}
    n_given: dict[str, int] = {}
    obstacle_sets = []
    for ans in answers:
        if ans.camera not in obs.cameras:
            raise LiftingError(f"points are on camera {ans.camera!r}, which the observation lacks")
        frame = obs.cameras[ans.camera]
        own_ids: set[int] = set()
        for name, uv in ans.points.items():
            if ans is answers[0]:
                colors[name] = colors_at(frame, uv)
            n_given[name] = n_given.get(name, 0) + len(uv)
            merged.setdefault(name, []).append(lift_points(frame, uv))
            if frame.segmentation is not None:
                h, w = frame.depth.shape
                iu = np.clip(np.rint(uv[:, 0]).astype(int), 0, w - 1)
                iv = np.clip(np.rint(uv[:, 1]).astype(int), 0, h - 1)
                own_ids |= {int(i) for i in frame.segmentation[iv, iu]}
        if obstacles:
            obstacle_sets.append(obstacle_points(frame, own_ids, obstacle_points_per_entity))
    objects = []
    for name, parts in merged.items():
        pts = np.concatenate(parts)
        if len(pts) == 0:
            raise LiftingError(f"no valid depth under any of the {n_given[name]} points of {name!r}")
        objects.append(scene_object(name, pts, colors.get(name)))
    obst = np.concatenate(obstacle_sets) if obstacle_sets else np.zeros((0, 3))
    return SceneDescription(
        instruction=obs.instruction, objects=tuple(objects), obstacles=obst,
        workspace=workspace or Workspace(), gripper_open=obs.gripper_open, tcp_position=obs.tcp_position,
    )
