"""The PerAct / RVT keyframe rule on hand-made trajectories (specs/formats.md)."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.demos.keyframes import keyframes, next_keyframe


def _traj(segments: list[tuple[int, float, bool]]) -> tuple[np.ndarray, np.ndarray]:
    """Frames from (count, joint speed, gripper open) segments."""
    g = np.concatenate([np.full(n, o) for n, _, o in segments])
    v = np.concatenate([np.full((n, 7), s) for n, s, _ in segments])
    return g, v


def test_a_pause_a_gripper_change_and_the_last_frame_are_keyframes():
    # move 10 frames, rest 3, move 10, close the gripper (at rest), rest 5, move 6 (the last frame ends it)
    g, v = _traj([(10, 0.5, True), (3, 0.0, True), (10, 0.5, True), (6, 0.0, False), (6, 0.5, False)])
    assert keyframes(g, v) == [10, 23, 25, 34]  # first rest frame, the change, the rest after it, the last frame


def test_one_stop_is_one_keyframe_and_the_buffer_expires():
    g, v = _traj([(5, 0.5, True), (12, 0.0, True), (5, 0.5, True)])
    # at rest from frame 5: a stop at 5, the next 4 frames cannot count, so 10 and 15 are new stops
    assert keyframes(g, v) == [5, 10, 15, 21]


def test_speeds_within_the_tolerance_are_rest_and_slightly_above_are_not():
    g, v = _traj([(5, 0.5, True), (3, 0.099, True), (5, 0.5, True)])
    assert keyframes(g, v) == [5, 12]
    g, v = _traj([(5, 0.5, True), (3, 0.101, True), (5, 0.5, True)])
    assert keyframes(g, v) == [12]


def test_frames_beside_a_gripper_change_are_not_stops_and_adjacent_last_keyframes_merge():
    g = np.array([True, True, True, False, False, False])
    v = np.zeros((6, 7))
    # 3 is the change; 4 sees the change two frames back, so it is no stop; 5 is the last frame and 4 would
    # be adjacent to it anyway
    assert keyframes(g, v) == [3, 5]
    g, v = _traj([(6, 0.5, True), (1, 0.5, False), (1, 0.5, False)])
    assert keyframes(g, v) == [7]  # the change at 6 and the last frame 7 are adjacent: 6 is dropped


def test_next_keyframe_of_each_frame():
    assert next_keyframe([3, 7], 9).tolist() == [3, 3, 3, 7, 7, 7, 7, 7, 7]
    with pytest.raises(ValueError):
        next_keyframe([], 3)
    with pytest.raises(ValueError, match="joint_velocities"):
        keyframes(np.ones(4, bool), np.zeros((3, 7)))
