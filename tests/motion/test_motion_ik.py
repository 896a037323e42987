"""IK and FK properties: sampled reachable poses are reached, unreachable ones raise, the 180-degree flip."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hiwe.errors import IKError
from hiwe.motion.ik import FLIP_Z, fk, pose_error, so3_exp, so3_log, solve_ik
from hiwe.sim.world import HOME_Q


def test_fk_matches_the_simulated_tcp_site(bare_world):
    bare_world.reset_robot(HOME_Q)
    np.testing.assert_allclose(fk(bare_world.model, HOME_Q), bare_world.tcp_pose(), atol=1e-12)


def test_so3_log_exp_round_trip(rng):
    for angle in [0.0, 1e-8, 0.3, 2.0, np.pi - 1e-6, np.pi]:
        axis = rng.normal(size=3)
        w = axis / np.linalg.norm(axis) * angle
        R = so3_exp(w)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-7)


def test_ik_reaches_sampled_reachable_poses(bare_world):
    m = bare_world.model
    lo, hi = bare_world.joint_limits.T
    gen = np.random.default_rng(1234)
    d = mujoco.MjData(m)
    n_ok = 0
    for _ in range(30):
        target = fk(m, gen.uniform(lo, hi), data=d)
        q = solve_ik(m, target, HOME_Q, data=d)
        assert np.all(q >= lo) and np.all(q <= hi)
        dp, dr = pose_error(fk(m, q, data=d), target)
        n_ok += dp < 1e-3 and dr < 1.0
    assert n_ok >= 27, f"only {n_ok}/30 sampled poses reached"


def test_ik_is_reproducible_and_leaves_the_live_data_alone(bare_world):
    bare_world.reset_robot(HOME_Q)
    qpos = bare_world.data.qpos.copy()
    target = fk(bare_world.model, HOME_Q + 0.3)
    q1 = solve_ik(bare_world.model, target, HOME_Q)
    q2 = solve_ik(bare_world.model, target, HOME_Q)
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(bare_world.data.qpos, qpos)


def test_unreachable_pose_raises_with_the_residual(bare_world):
    target = fk(bare_world.model, HOME_Q)
    target[:3, 3] += [2.0, 0.0, 0.0]
    with pytest.raises(IKError, match="residual"):
        solve_ik(bare_world.model, target, HOME_Q, max_restarts=2)


def test_malformed_target_raises(bare_world):
    with pytest.raises(IKError):
        solve_ik(bare_world.model, np.full((4, 4), np.nan), HOME_Q)


def test_allow_flip_returns_the_grasp_closer_to_the_initial_guess(bare_world):
    m = bare_world.model
    T_home = fk(m, HOME_Q)
    flipped = T_home.copy()
    flipped[:3, :3] = T_home[:3, :3] @ FLIP_Z
    # Without the flip the last joint must turn by pi; with it, HOME itself is a solution.
    q_plain = solve_ik(m, flipped, HOME_Q)
    assert abs(abs(q_plain[6] - HOME_Q[6]) - np.pi) < 0.05
    q_flip = solve_ik(m, flipped, HOME_Q, allow_flip=True)
    assert np.max(np.abs(q_flip - HOME_Q)) < 0.01
    dp, dr = pose_error(fk(m, q_flip), T_home)
    assert dp < 1e-3 and dr < 1.0


def test_is_valid_predicate_steers_the_search(bare_world):
    m = bare_world.model
    target = fk(m, HOME_Q)
    # Reject every solution with a positive first joint: the solver must find another branch or give up.
    with pytest.raises(IKError, match="rejected by is_valid"):
        solve_ik(m, target, HOME_Q, is_valid=lambda q: False, max_restarts=1)
    q = solve_ik(m, target, HOME_Q, is_valid=lambda q: q[0] < -0.2, max_restarts=20)
    assert q[0] < -0.2
    dp, dr = pose_error(fk(m, q), target)
    assert dp < 1e-3 and dr < 1.0
