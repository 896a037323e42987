"""A collected episode round-trips through each writer and its reader (frames, actions, keyframes equal), and the
LeRobot v3 dataset is what lerobot's loader reads: every field of meta/info.json, the episodes and tasks tables, the
stats, and the data parquet loaded by Hugging Face ``datasets`` with the features lerobot builds from info.json."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from hiwe.demos.episode import Episode, depth_from_u16, depth_to_u16
from hiwe.demos.lerobot import features, hf_features, read_lerobot, write_lerobot
from hiwe.demos.rlbench import depth_to_rgb, read_rlbench, rgb_to_depth, write_rlbench
from hiwe.demos.robomimic import read_robomimic, write_robomimic

CAMS = ("front", "wrist")



@pytest.fixture
def episode(demo_episode):
    """The recorded episode of the session's demo store (tests/conftest.py)."""
    return demo_episode


def _same(a: Episode, b: Episode, *, cameras: bool = True, depth_atol: float = 1e-4) -> None:
    assert (a.task, a.seed, a.instruction, a.source, a.fps) == (b.task, b.seed, b.instruction, b.source, b.fps)
    assert a.keyframes == b.keyframes and len(a) == len(b)
    np.testing.assert_allclose(a.time, b.time, atol=1e-6)
    for k in ("joint_positions", "joint_velocities", "finger_width", "action_joints"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), atol=1e-5, err_msg=k)
    np.testing.assert_array_equal(a.gripper_open, b.gripper_open)
    np.testing.assert_array_equal(a.action_gripper_open, b.action_gripper_open)
    np.testing.assert_allclose(a.ee_pose, b.ee_pose, atol=1e-5)
    for c in a.cameras:
        np.testing.assert_array_equal(a.rgb[c], b.rgb[c])
        np.testing.assert_array_equal(np.isnan(a.depth[c]), np.isnan(b.depth[c]))
        np.testing.assert_allclose(np.nan_to_num(a.depth[c]), np.nan_to_num(b.depth[c]), atol=depth_atol)
        if cameras:
            np.testing.assert_allclose(a.K[c], b.K[c], atol=1e-4)
            np.testing.assert_allclose(a.T_world_camera[c], b.T_world_camera[c], atol=1e-5)


def test_the_recording_is_what_the_robot_did(episode):
    ep = episode
    assert ep.cameras == CAMS and ep.image_size == 32 and ep.rgb["front"].shape == (len(ep), 32, 32, 3)
    np.testing.assert_allclose(ep.time, np.arange(len(ep)) / ep.fps, atol=1e-9)  # the 10 Hz grid, no gaps
    assert ep.gripper_open[0] and not ep.gripper_open[-1]  # pick_and_lift ends holding the block
    assert ep.ee_pose[-1, 2, 3] > ep.ee_pose[:, 2, 3].min() + 0.05  # lifted
    # the wrist camera moves with the hand, the front camera does not
    assert np.ptp(ep.T_world_camera["wrist"][:, :3, 3], axis=0).max() > 0.05
    assert np.ptp(ep.T_world_camera["front"][:, :3, 3], axis=0).max() < 1e-9
    # at every keyframe but the gripper's, the arm is at rest; frames between keyframes include motion
    rest = np.all(np.abs(ep.joint_velocities) <= 0.1, axis=1)
    change = np.flatnonzero(ep.gripper_open[1:] != ep.gripper_open[:-1]) + 1
    assert set(change) <= set(ep.keyframes)
    assert all(rest[k] for k in ep.keyframes if k not in change and k != len(ep) - 1)
    assert not rest.all() and len(ep.keyframes) >= 4
    assert ep.sim_state is not None and ep.joint_limits.shape == (7, 2)


def test_depth_codecs_round_trip():
    d = np.array([[0.5, np.nan], [1.23456, 4.0]], np.float32)
    back = depth_from_u16(depth_to_u16(d))
    assert np.isnan(back[0, 1]) and np.allclose(back[[0, 1, 1], [0, 0, 1]], [0.5, 1.2346, 4.0], atol=1e-4)
    back = rgb_to_depth(depth_to_rgb(d, 0.01, 4.5), 0.01, 4.5)
    assert back[0, 1] == pytest.approx(4.5) and np.allclose(back[[0, 1], [0, 0]], [0.5, 1.23456], atol=1e-6)


def test_the_episode_store_round_trips(episode, tmp_path):
    episode.save(tmp_path / "copy")
    _same(episode, Episode.load(tmp_path / "copy"))


def test_lerobot_round_trip_and_the_fields_its_loader_reads(episode, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet")
    root = write_lerobot([episode, episode], tmp_path / "lerobot")
    back = read_lerobot(root)
    assert len(back) == 2
    _same(episode, back[0])
    info = json.loads((root / "meta" / "info.json").read_text())
    n = len(episode)
    assert info["codebase_version"] == "v3.0" and info["fps"] == episode.fps
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 2 * n, 1)
    assert info["splits"] == {"train": "0:2"} and info["chunks_size"] == 1000 and info["video_path"] is None
    assert info["data_path"].format(chunk_index=0, file_index=0) == "data/chunk-000/file-000.parquet"
    for k in ("timestamp", "frame_index", "episode_index", "index", "task_index", "action", "observation.state",
              "observation.images.front", "observation.depth.wrist"):
        assert {"dtype", "shape", "names"} <= set(info["features"][k]), k
    eps = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [(e["episode_index"], e["length"], e["dataset_from_index"], e["dataset_to_index"]) for e in eps] == \
        [(0, n, 0, n), (1, n, n, 2 * n)]
    assert all(e["tasks"] == [episode.instruction] and e["data/file_index"] == 0 for e in eps)
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pandas()
    assert tasks.index.name == "task" and tasks.loc[episode.instruction, "task_index"] == 0
    stats = json.loads((root / "meta" / "stats.json").read_text())
    for k, ft in info["features"].items():
        if ft["dtype"] != "bool":
            assert {"min", "max", "mean", "std", "count"} <= set(stats[k]), k
    assert np.asarray(stats["observation.images.front"]["mean"]).shape == (3, 1, 1)
    np.testing.assert_allclose(stats["observation.state"]["max"][:7], episode.joint_positions.max(0), atol=1e-5)
    # one row group per episode; the Hugging Face features are in the schema metadata
    file = pq.ParquetFile(root / "data" / "chunk-000" / "file-000.parquet")
    assert file.metadata.num_row_groups == 2
    assert json.loads(file.schema_arrow.metadata[b"huggingface"])["info"]["features"] == hf_features(info["features"])


def test_the_lerobot_data_loads_through_hugging_face_datasets_as_lerobot_loads_it(episode, tmp_path):
    datasets = pytest.importorskip("datasets")
    root = write_lerobot([episode], tmp_path / "lerobot")
    info = json.loads((root / "meta" / "info.json").read_text())
    # lerobot: Dataset.from_parquet(files, features=get_hf_features_from_features(info["features"]))
    hf = datasets.Features.from_dict(hf_features(info["features"]))
    ds = datasets.Dataset.from_parquet(sorted(str(p) for p in (root / "data").glob("*/*.parquet")), features=hf,
                                       cache_dir=str(tmp_path / "hf_cache"))
    assert len(ds) == len(episode)
    row = ds.with_format("numpy")[3]
    np.testing.assert_allclose(row["observation.state"][:7], episode.joint_positions[3], atol=1e-5)
    assert row["observation.depth.front"].shape == (32, 32) and row["action"].shape == (8,)
    img = ds[3]["observation.images.front"]  # decoded to a PIL image, as lerobot receives it
    np.testing.assert_array_equal(np.asarray(img), episode.rgb["front"][3])
    assert bool(ds[int(episode.keyframes[0])]["keyframe"]) and not ds[0]["keyframe"]
    assert features(CAMS, 32).keys() == info["features"].keys()


def test_rlbench_round_trip_with_rlbench_class_names(episode, tmp_path):
    root = write_rlbench([episode], tmp_path / "rlbench")
    d = root / "pick_and_lift" / "all_variations" / "episodes" / "episode0"
    assert (d / "front_rgb" / f"{len(episode) - 1}.png").is_file() and (d / "wrist_depth" / "0.png").is_file()
    raw = (d / "low_dim_obs.pkl").read_bytes()
    assert b"rlbench.demo" in raw and b"rlbench.backend.observation" in raw
    with open(d / "variation_descriptions.pkl", "rb") as f:
        assert pickle.load(f) == [episode.instruction]
    # depth through 24-bit PNGs: 4.49 m / 2**24 quantisation; NaN comes back as far (4.5 m)
    back = read_rlbench(root, "pick_and_lift")[0]
    for c in CAMS:
        back.depth[c][np.isclose(back.depth[c], 4.5)] = np.nan
    _same(episode, back, depth_atol=1e-6)


def test_robomimic_round_trip(episode, tmp_path):
    h5py = pytest.importorskip("h5py")
    files = write_robomimic([episode], tmp_path / "robomimic")
    with h5py.File(files["pick_and_lift"], "r") as f:
        g = f["data/demo_0"]
        assert f["data"].attrs["total"] == len(episode) and g.attrs["num_samples"] == len(episode)
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "pick_and_lift"
        a = g["actions"][()]
        assert a.shape == (len(episode), 8) and np.abs(a).max() <= 1.0
        assert g["states"].shape[0] == len(episode) and g["next_obs/robot0_joint_pos"].shape == (len(episode), 7)
        assert g["obs/front_image"].dtype == np.uint8 and g["dones"][-1] == 1
        assert [n.decode() for n in f["mask/train"][()]] == ["demo_0"]
    _same(episode, read_robomimic(files["pick_and_lift"])[0], cameras=False)
