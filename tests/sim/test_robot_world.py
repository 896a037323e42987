"""HiWE's world through the robot-world interface: servo gains, gripper, TCP, segmentation ids."""

import numpy as np
import pytest

from hiwe.sim.robot import PANDA_PAD_CENTRE_Z
from hiwe.sim.robot_world import ARM_KP, ARM_KV, FINGER_OPEN, ExitCloser, RobotWorld
from hiwe.sim.world import HOME_Q, World, WorldBuilder


@pytest.fixture(scope="module")
def world():
    w = WorldBuilder().build()
    yield w
    w.close()


def test_world_is_a_robot_world_with_the_shared_servo_gains(world):
    assert isinstance(world, World) and isinstance(world, RobotWorld)
    m = world.model
    np.testing.assert_array_equal(m.actuator_gainprm[world.arm_act, 0], ARM_KP)
    np.testing.assert_array_equal(m.actuator_biasprm[world.arm_act, 1], -ARM_KP)
    np.testing.assert_array_equal(m.actuator_biasprm[world.arm_act, 2], -ARM_KV)


def test_reset_opens_the_gripper_and_holds_home(world):
    world.reset_robot()
    assert world.gripper_open and world.attached is None and world.step_hooks == []
    assert world.finger_width() == pytest.approx(2 * FINGER_OPEN)
    np.testing.assert_allclose(world.q, HOME_Q)
    world.set_gripper(False)
    assert not world.gripper_open
    np.testing.assert_array_equal(world.data.ctrl[world.finger_act], [0.0, 0.0])
    world.reset_robot()


def test_tcp_is_the_pads_centre_on_the_hand_axis(world):
    T = world.tcp_pose()
    hand = world.model.body(world.robot.hand_body).id
    R_h, p_h = world.data.xmat[hand].reshape(3, 3), world.data.xpos[hand]
    np.testing.assert_allclose(T[:3, 3], p_h + PANDA_PAD_CENTRE_Z * R_h[:, 2], atol=1e-9)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_robot_and_table_segmentation_ids(world):
    assert world.entity_ids["table"] == 0 and world.entity_ids["robot"] == 1
    assert np.all(world.geom_entity[world.robot_geoms] == 1)
    assert world.geom_entity[world.model.geom("table_top").id] == 0
    np.testing.assert_allclose(world.body_pos("table"), world.data.xpos[world.model.body("table").id])


def test_exit_closer_closes_what_is_alive():
    closed = []

    class Thing:
        def close(self):
            closed.append(self)

    c, a, b = ExitCloser(), Thing(), Thing()
    c.add(a)
    c.add(b)
    c.discard(b)
    c.close_all()
    assert closed == [a]


def test_mujoco_camera_becomes_an_opencv_camera(world):
    from hiwe.sim.cameras import opencv_extrinsics

    cid = world.camera_ids["front"]
    T = opencv_extrinsics(world.data.cam_xmat[cid], world.data.cam_xpos[cid])
    # MuJoCo cameras look along their -z: OpenCV's +z is that direction.
    np.testing.assert_allclose(T[:3, 2], -world.data.cam_xmat[cid].reshape(3, 3)[:, 2])
