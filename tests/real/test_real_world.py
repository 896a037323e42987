"""The sensor-only world on the real cell: the Piper's own model finds the arm in the camera's depth (scored against
the twin's masks, ground truth), and the obstacle points are the scene's, never the arm's."""

from __future__ import annotations

import numpy as np

from hiwe.real.kinematics import PiperKinematics
from hiwe.real.twin import CellTwin, TwinOraclePointer
from hiwe.real.twin_tasks import twin_task
from hiwe.real.world import PiperRobotModel, RealWorld
from hiwe.types import Observation, Workspace

BOX = Workspace(low=(0.05, -0.35, 0.0), high=(0.55, 0.35, 0.5))


def _observation(twin: CellTwin, instruction: str) -> Observation:
    frame = twin.render()
    q = twin.data.qpos[twin.arm_qpos].copy()
    return Observation(cameras={frame.name: frame}, instruction=instruction, gripper_open=twin.width > 0.01,
                       tcp_position=twin.kin.fk(q)[:3, 3], joint_positions=q, finger_width=twin.width)


def test_the_robot_model_is_posed_like_the_kinematic_model():
    model, kin = PiperRobotModel(), PiperKinematics()
    q = np.array([0.3, 1.2, -1.1, 0.2, 0.6, -0.4])
    model.set_state(q, 0.05)
    np.testing.assert_allclose(model.data.site_xpos[model.model.site("tcp").id], kin.fk(q)[:3, 3], atol=1e-8)
    assert model.data.qpos[model.finger_qpos].tolist() == [0.025, 0.025]


def test_the_self_filter_finds_the_arm_where_the_twin_draws_it():
    twin = CellTwin(twin_task("open_drawer", 0), q0=np.array([0.2, 1.4, -1.2, 0.0, 0.6, 0.0]))
    obs = _observation(twin, "open the drawer")
    world = RealWorld()
    mask = world.model.filter.masks(obs)["realsense"]
    truth = twin.render(segmentation=True).mask("robot")  # ground truth, for scoring only
    iou = (mask & truth).sum() / (mask | truth).sum()
    assert truth.sum() > 2000 and iou > 0.85, iou
    world.close()
    twin.close()


def test_obstacles_come_from_the_scene_and_never_from_the_arm():
    task = twin_task("open_drawer", 0)
    twin = CellTwin(task, q0=np.array([0.2, 1.4, -1.2, 0.0, 0.6, 0.0]))
    obs = _observation(twin, task.instruction)
    pointed = TwinOraclePointer(twin, task.relevant).point(obs.cameras["realsense"], task.instruction)
    world = RealWorld()
    scene = world.describe(obs, pointed, BOX)
    obstacles = np.asarray(scene.obstacles)
    assert len(obstacles) > 0  # the cabinet's shell beyond the pointed drawer
    # each obstacle point is far from every arm link (capsules of radius <= 5 cm between the frames' origins)
    frames = [np.eye(4)] + PiperKinematics().frames(obs.joint_positions)
    origins = np.array([f[:3, 3] for f in frames])
    for a, b in zip(origins[:-1], origins[1:]):
        ab = b - a
        t = np.clip(((obstacles - a) @ ab) / max(float(ab @ ab), 1e-12), 0, 1)
        d = np.linalg.norm(obstacles - (a + t[:, None] * ab), axis=1)
        assert d.min() > 0.05
    # and they lie on the cabinet, which the twin knows (ground truth)
    cab = twin.body_pos("cabinet")
    assert np.max(np.linalg.norm(obstacles[:, :2] - cab[:2], axis=1)) < 0.2
    world.close()
    twin.close()


def test_the_links_collision_cloud_holds_the_pointed_objects_too():
    task = twin_task("sort_object", 0)
    twin = CellTwin(task)
    obs = _observation(twin, task.instruction)
    pointed = TwinOraclePointer(twin, task.relevant).point(obs.cameras["realsense"], task.instruction)
    world = RealWorld()
    world.describe(obs, pointed, BOX)
    assert len(world.obstacles) > 100 and world.obstacles[:, 2].min() > 0.005  # no table
    for bin_ in ("red_bin", "blue_bin"):  # the bins' walls, which the arm must not hit, are in it
        near = np.linalg.norm(world.obstacles[:, :2] - twin.body_pos(bin_)[:2], axis=1) < 0.07
        assert near.sum() > 20
    world.close()
    twin.close()
