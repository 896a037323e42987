"""Keyframe training samples from recorded demonstrations (:mod:`hiwe.demos`).

As in PerAct / RVT, the observations are those at the start of an episode and at each keyframe but the last; each
is paired with the next keyframe: the TCP position (world frame, metres) and rotation it reaches, the gripper state
there, and whether the demonstration's path to it was a straight line (the TCP stayed within ``LINEAR_TOL`` of
the segment between the two poses: a linear move, allowed to touch objects). A keyframe that leaves the robot as
the previous one did (TCP within ``SAME_POSITION`` and ``SAME_ROTATION_DEG``, gripper unchanged: the rest before
the first move, the pause after a grasp) is skipped: from the same observation it would teach "stay". Only the
robot's own records are read: the cameras' RGB-D and calibration, the joint state and gripper, the TCP pose, the
instruction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hiwe.bc.views import cloud_from_frames
from hiwe.demos.episode import Episode

#: a demonstrated path whose TCP stays this close to the straight segment is a linear move, metres
LINEAR_TOL = 0.01
#: a keyframe this close to the previous kept one (metres, degrees; same gripper state) is skipped
SAME_POSITION, SAME_ROTATION_DEG = 0.005, 5.0


@dataclass(frozen=True)
class Sample:
    """One observation and the keyframe to predict from it.

    Attributes:
        points, colors: (N, 3) world-frame cloud, metres, and its uint8 RGB.
        instruction: the episode's instruction.
        gripper_open: the gripper's state at the observation; tcp: (3,) its TCP position, metres.
        target_position: (3,) next keyframe's TCP position; target_rotation: (3, 3); target_open: bool;
        target_linear: bool (see the module docstring).
        episode: ``task/seed`` of the demonstration.
    """

    points: np.ndarray
    colors: np.ndarray
    instruction: str
    gripper_open: bool
    tcp: np.ndarray
    target_position: np.ndarray
    target_rotation: np.ndarray
    target_open: bool
    target_linear: bool
    episode: str


def observation_cloud(ep: Episode, i: int, cameras: tuple[str, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The fused cloud of frame ``i`` of ``ep`` (its cameras, or ``cameras``)."""
    cams = cameras or ep.cameras
    return cloud_from_frames([ep.rgb[c][i] for c in cams], [ep.depth[c][i] for c in cams],
                             [ep.K[c] for c in cams], [ep.T_world_camera[c][i] for c in cams])


def is_linear(path: np.ndarray, tol: float = LINEAR_TOL) -> bool:
    """Whether the (T, 3) TCP path stays within ``tol`` metres of the segment between its ends."""
    a, b = path[0], path[-1]
    d = b - a
    n = float(d @ d)
    if n < 1e-12:
        return bool(np.max(np.linalg.norm(path - a, axis=1)) <= tol)
    s = np.clip((path - a) @ d / n, 0.0, 1.0)
    return bool(np.max(np.linalg.norm(path - (a + s[:, None] * d), axis=1)) <= tol)


def effective_keyframes(ep: Episode) -> list[int]:
    """``ep``'s keyframes without those that leave the robot's TCP pose and gripper as the previous kept one (or
    the first frame) did."""
    kept, last = [], 0
    for k in ep.keyframes:
        a, b = ep.ee_pose[last], ep.ee_pose[k]
        c = (np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2
        moved = (np.linalg.norm(b[:3, 3] - a[:3, 3]) > SAME_POSITION
                 or np.degrees(np.arccos(np.clip(c, -1, 1))) > SAME_ROTATION_DEG)
        if moved or ep.gripper_open[k] != ep.gripper_open[last]:
            kept.append(k)
            last = k
    return kept


def episode_samples(ep: Episode, cameras: tuple[str, ...] | None = None) -> list[Sample]:
    """The keyframe samples of one demonstration (empty when it has no effective keyframe)."""
    keys = effective_keyframes(ep)
    if not keys:
        return []
    starts = [0, *keys[:-1]]
    out = []
    for s, k in zip(starts, keys):
        pts, cols = observation_cloud(ep, s, cameras)
        out.append(Sample(points=pts, colors=cols, instruction=ep.instruction, gripper_open=bool(ep.gripper_open[s]),
                          tcp=ep.ee_pose[s, :3, 3].copy(), target_position=ep.ee_pose[k, :3, 3].copy(),
                          target_rotation=ep.ee_pose[k, :3, :3].copy(), target_open=bool(ep.gripper_open[k]),
                          target_linear=is_linear(ep.ee_pose[s:k + 1, :3, 3]), episode=f"{ep.task}/{ep.seed}"))
    return out
