"""The keyframe behaviour-cloning policy: its views and the heatmap decoding are geometric inverses; samples come
from a recording's keyframes; a tiny training run lowers the loss and resumes to the same weights; a checkpoint
loads (an unknown format is refused) and drives an episode end to end, through hiwe eval as well."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hiwe.bc.data import effective_keyframes, episode_samples, is_linear  # noqa: E402
from hiwe.bc.model import decode_position  # noqa: E402
from hiwe.bc.policy import load_policy  # noqa: E402
from hiwe.bc.train import TrainBCConfig, bins_rotation, euler_bins, train_bc  # noqa: E402
from hiwe.bc.views import SCENE_CENTER, SCENE_HALF, lift, project, render_views  # noqa: E402
from hiwe.errors import ConfigError  # noqa: E402


def test_projection_and_lifting_are_inverse():
    rng = np.random.default_rng(0)
    pts = SCENE_CENTER + rng.uniform(-0.9, 0.9, (20, 3)) * SCENE_HALF
    uv = project(pts, 64)
    assert uv.shape == (3, 20, 2) and np.all((uv > -0.5) & (uv < 63.5))
    np.testing.assert_allclose([lift(uv[:, i], 64) for i in range(20)], pts, atol=1e-12)


def test_views_show_the_nearest_point_and_decoding_finds_a_voxel():
    low, high = SCENE_CENTER + [0.013, 0.021, -0.1], SCENE_CENTER + [0.013, 0.021, 0.2]  # one above the other
    views = render_views(np.stack([low, high]), np.array([[255, 0, 0], [0, 0, 255]], np.uint8), 32)
    u, v = np.round(project(high[None], 32)[0, 0]).astype(int)
    assert views[0, 2, v, u] == 1.0 and views[0, 0, v, u] == 0.0  # the top view sees the higher (blue) point
    assert views[0, 4, v, u] == 1.0 and views[0, 4].sum() == 1.0  # one occupied pixel in the top view
    assert views[0, 3, v, u] < 0.5 and views[0, 3, 0, 0] == 1.0  # near the top face; empty pixels far
    # heatmaps peaked at a point's three projections decode to that point's voxel
    p = SCENE_CENTER + np.array([0.1, -0.2, 0.05])
    heat = np.full((3, 32, 32), -10.0)
    for k, (pu, pv) in enumerate(np.round(project(p[None], 32)[:, 0]).astype(int)):
        heat[k, pv, pu] = 10.0
    idx = decode_position(heat)
    back = ((idx + 0.5) / 32 * 2 - 1) * SCENE_HALF + SCENE_CENTER
    assert np.abs(back - p).max() <= SCENE_HALF / 32 + 1e-9  # within half a voxel


def test_the_workspace_cube_holds_every_demonstrated_pose_and_refuses_a_keyframe_outside(demo_store, demo_episode,
                                                                                         monkeypatch):
    from hiwe.bc import views
    from hiwe.bc.train import load_samples
    from hiwe.bc.views import augment_inside, inside

    tcp = demo_episode.ee_pose[:, :3, 3]  # from the home pose (0.549, 0, 0.712) through the grasp and the lift
    assert np.all(inside(tcp, margin=0.1))  # with the augmentation's translation to spare
    rng = np.random.default_rng(0)
    moved = [augment_inside(np.zeros((1, 3)), tcp[[0, -1]], np.eye(3)[None], rng, translate=0.3, yaw_deg=45)[1]
             for _ in range(50)]
    assert np.all(inside(np.concatenate(moved), views.SCENE_HALF / 64))  # redrawn until the targets stay inside
    dirs = sorted(p.parent for p in demo_store.rglob("episode.json"))
    assert len(load_samples(dirs, 0)) == len(effective_keyframes(demo_episode))
    monkeypatch.setattr(views, "SCENE_HALF", 0.2)  # a cube whose top face (z 0.55) lies under the home pose
    with pytest.raises(ConfigError, match="outside the policy's workspace cube"):
        load_samples(dirs, 0)


def test_rotation_bins_round_trip_to_within_a_bin():
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [[3.1, 0.2, -1.0], [0.0, -0.5, 2.0]]).as_matrix()
    for r, b in zip(R, euler_bins(R, 72)):
        c = (np.trace(bins_rotation(b, 72).T @ r) - 1) / 2
        assert np.degrees(np.arccos(np.clip(c, -1, 1))) < 5.0 * np.sqrt(3)


def test_samples_are_the_recording_keyframes(demo_episode):
    ep = demo_episode
    samples = episode_samples(ep)
    keys = effective_keyframes(ep)
    # the rest at the start, the pause after closing and the last frame change nothing: pre-grasp, grasp, close, lift
    assert len(keys) == 4 and set(keys) < set(ep.keyframes) and len(samples) == 4
    assert not ep.gripper_open[keys[2]] and ep.gripper_open[keys[1]]
    assert ep.ee_pose[keys[3], 2, 3] > ep.ee_pose[keys[2], 2, 3] + 0.05
    for s, k in zip(samples, keys):
        np.testing.assert_allclose(s.target_position, ep.ee_pose[k, :3, 3])
        assert s.target_open == bool(ep.gripper_open[k]) and s.instruction == ep.instruction
        assert len(s.points) > 100 and s.points.shape == s.colors.shape
    assert samples[0].gripper_open and not samples[-1].target_open  # starts open, ends holding the block
    assert any(s.target_linear for s in samples)  # the descent to the grasp and the lift are straight lines
    assert is_linear(np.linspace([0, 0, 0], [0.3, 0.1, 0], 20)) and not is_linear(
        np.array([[0, 0, 0], [0.15, 0.05, 0.05], [0.3, 0, 0]]))


def _cfg(store, out, **kw) -> TrainBCConfig:
    base = dict(data=(str(store),), output_dir=str(out), steps=24, batch=4, res=32, width=32, layers=1, lr=3e-3,
                eval_every=12, save_every=100, progress=False, translate=0.02, yaw_deg=5.0)
    return TrainBCConfig(**(base | kw))


def test_a_tiny_training_run_lowers_the_loss_and_resumes_to_the_same_weights(demo_store, demo_episode, tmp_path):
    full = train_bc(_cfg(demo_store, tmp_path / "full"))
    losses = [json.loads(x)["loss"] for x in (tmp_path / "full" / "history.jsonl").read_text().splitlines()
              if "loss" in json.loads(x)]
    assert full["finished"] and np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])
    assert (tmp_path / "full" / "loss.png").is_file()
    assert full["train_samples"] == len(effective_keyframes(demo_episode))
    leg = train_bc(_cfg(demo_store, tmp_path / "legs", stop_after=10))
    assert not leg["finished"] and leg["steps"] == 10 and not (tmp_path / "legs" / "policy.pt").exists()
    resumed = train_bc(_cfg(demo_store, tmp_path / "legs"))
    assert resumed["finished"] and resumed["steps"] == 24
    a, b = load_policy(tmp_path / "full")[0].state_dict(), load_policy(tmp_path / "legs")[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ConfigError, match="another run"):
        train_bc(_cfg(demo_store, tmp_path / "legs", steps=30, stop_after=1))


def test_a_checkpoint_drives_an_episode_and_an_unknown_format_is_refused(demo_store, tmp_path):
    from hiwe.env import TaskEnv
    from hiwe.pipeline import AgentConfig, make_agent

    train_bc(_cfg(demo_store, tmp_path / "bc", steps=4))
    agent = make_agent(AgentConfig(policy="bc", checkpoint=str(tmp_path / "bc"), max_keyframes=2))
    env = TaskEnv("pick_and_lift")
    try:
        result, _ = agent.run_episode(env, 5)
    finally:
        env.close()
    keys = result.info["keyframes"]
    assert 1 <= len(keys) <= 2 and result.info["policy"] == "bc" and len(keys[0]["position"]) == 3
    assert result.success or (result.failure is not None and result.failure_reason)  # judged, with a reason
    assert result.sim_time_s > 0 or result.failed_stage is not None  # it moved, or a motion stage refused
    data = torch.load(tmp_path / "bc" / "policy.pt", weights_only=False)
    torch.save({**data, "format": 99}, tmp_path / "bad.pt")
    with pytest.raises(ConfigError, match="format 99"):
        load_policy(tmp_path / "bad.pt")
    with pytest.raises(ConfigError, match="needs --checkpoint"):
        make_agent(AgentConfig(policy="bc"))


def test_hiwe_eval_runs_the_policy(demo_store, tmp_path):
    from hiwe.cli import main

    train_bc(_cfg(demo_store, tmp_path / "bc", steps=2))
    rc = main(["eval", "--policy", "bc", "--checkpoint", str(tmp_path / "bc"), "--max_keyframes", "1", "--tasks",
               "pick_and_lift", "--seeds", "1", "--episodes", "1", "--backend", "inline", "--output_dir",
               str(tmp_path / "eval")])
    assert rc in (0, 1)
    rows = [json.loads(x) for x in (tmp_path / "eval" / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 1 and rows[0]["info"]["policy"] == "bc" and len(rows[0]["info"]["keyframes"]) == 1
