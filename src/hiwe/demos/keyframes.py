"""Keyframes of a recorded demonstration, by the PerAct / RVT rule.

Frame ``i`` (of ``T`` frames at the control rate) is a keyframe when

- the gripper's open state changes there (``gripper_open[i] != gripper_open[i - 1]``), or
- the arm is at rest: every joint speed within ``velocity_tol`` (rad/s), the gripper state the same at
  ``i - 2, i - 1, i, i + 1``, ``i`` not the second-to-last frame, and no stop counted in the ``stop_buffer``
  frames before (one stop is one keyframe, not a run of them), or
- it is the last frame.

Frame 0 is never a keyframe. When the last two keyframes are adjacent frames, the second-to-last is dropped. A
behaviour-cloning policy is trained to predict, from each frame, the next keyframe's pose and gripper state.
"""

from __future__ import annotations

import numpy as np


def keyframes(gripper_open: np.ndarray, joint_velocities: np.ndarray, *, velocity_tol: float = 0.1,
              stop_buffer: int = 4) -> list[int]:
    """Keyframe indices of one episode.

    Args:
        gripper_open: (T,) bool, the gripper's open state per frame.
        joint_velocities: (T, J) arm joint speeds per frame, rad/s.
        velocity_tol: a joint is still when its speed is within this, rad/s.
        stop_buffer: frames after a stop that cannot count as a new stop.

    Returns:
        Increasing frame indices in 1 .. T - 1 (empty for fewer than 2 frames).

    Raises:
        ValueError: the arrays' lengths differ.
    """
    g = np.asarray(gripper_open, bool)
    v = np.asarray(joint_velocities, float)
    n = len(g)
    if v.ndim != 2 or len(v) != n:
        raise ValueError(f"gripper_open has {n} frames, joint_velocities has shape {v.shape}; want (T, J)")
    keys: list[int] = []
    buffer = 0
    for i in range(n):
        steady = 2 <= i < n - 2 and g[i] == g[i + 1] == g[i - 1] == g[i - 2]
        stopped = buffer <= 0 and steady and bool(np.all(np.abs(v[i]) <= velocity_tol))
        buffer = stop_buffer if stopped else buffer - 1
        if i > 0 and (g[i] != g[i - 1] or i == n - 1 or stopped):
            keys.append(i)
    if len(keys) > 1 and keys[-1] - 1 == keys[-2]:
        keys.pop(-2)
    return keys


def next_keyframe(keys: list[int], n_frames: int) -> np.ndarray:
    """(T,) int: for each frame, the first keyframe strictly after it (the last keyframe for frames past it)."""
    if not keys:
        raise ValueError("an episode without keyframes has nothing to predict")
    k = np.asarray(keys)
    idx = np.searchsorted(k, np.arange(n_frames), side="right")
    return k[np.minimum(idx, len(k) - 1)]
