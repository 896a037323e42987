"""RobotSpec: a TCP offset along the site's z axis and a world origin away from the model's are honoured by FK/IK."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from hiwe.motion.ik import fk, pose_error, solve_ik
from hiwe.sim.robot import PANDA, RobotSpec
from hiwe.sim.world import HOME_Q

SHIFTED = dataclasses.replace(PANDA, tcp_offset=0.02, origin=(-0.5, 0.1, 0.8))


def test_panda_spec_names_the_worlds_robot(bare_world):
    assert bare_world.robot is PANDA
    m = bare_world.model
    for name in PANDA.arm_joints + PANDA.finger_joints:
        m.joint(name)
    for name in PANDA.left_finger + PANDA.right_finger + (PANDA.hand_body,):
        m.body(name)
    assert m.site_bodyid[m.site(PANDA.tcp_site).id] == m.body(PANDA.hand_body).id


def test_fk_applies_the_offset_and_the_origin(bare_world):
    m = bare_world.model
    T = fk(m, HOME_Q)
    Ts = fk(m, HOME_Q, robot=SHIFTED)
    np.testing.assert_allclose(Ts[:3, :3], T[:3, :3], atol=1e-12)
    expected = T[:3, 3] + 0.02 * T[:3, 2] - np.array(SHIFTED.origin)
    np.testing.assert_allclose(Ts[:3, 3], expected, atol=1e-12)


def test_ik_reaches_poses_in_the_shifted_frame(bare_world):
    m = bare_world.model
    lo, hi = bare_world.joint_limits.T
    gen = np.random.default_rng(7)
    d = mujoco.MjData(m)
    n_ok = 0
    for _ in range(10):
        target = fk(m, gen.uniform(lo, hi), data=d, robot=SHIFTED)
        q = solve_ik(m, target, HOME_Q, data=d, robot=SHIFTED)
        dp, dr = pose_error(fk(m, q, data=d, robot=SHIFTED), target)
        n_ok += dp < 1e-3 and dr < 1.0
    assert n_ok >= 9


def test_robot_spec_validates():
    with pytest.raises(ValueError, match="7 arm joints"):
        RobotSpec(arm_joints=("a",), finger_joints=("f1", "f2"), tcp_site="s", left_finger=(), right_finger=(),
                  hand_body="h")
