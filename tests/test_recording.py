"""Rerun recordings (``--viz rerun``): an episode's every stage read back from the .rrd with the SDK's own reader,
counted against what the agent produced, on the simulated-time timeline; the CLI paths; a missing SDK."""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
import pytest

pytest.importorskip("rerun")

from hiwe.cli import main  # noqa: E402
from hiwe.env import TaskEnv  # noqa: E402
from hiwe.errors import MissingDependencyError  # noqa: E402
from hiwe.pipeline import AgentConfig, HiWEAgent  # noqa: E402
from hiwe.recording import RRD_FILE, EpisodeRecording, entity_name, gripper_lines, read_recording  # noqa: E402

TASK, SEED = "pick_and_lift", 0


def _positions(row: dict, archetype: str) -> np.ndarray:
    return np.asarray(row[f"{archetype}:positions"], dtype=float)


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    """One default-agent episode recorded, the same seed unrecorded, and the recording read back."""
    path = tmp_path_factory.mktemp("rrd") / RRD_FILE
    agent, env = HiWEAgent(AgentConfig()), TaskEnv(TASK)
    try:
        plain, _ = agent.run_episode(env, SEED)
        rec = EpisodeRecording(path, f"{TASK}_seed{SEED}", fps=20.0)
        result, art = agent.run_episode(env, SEED, on_step=rec.on_step)
        rec.log_episode(result, art)
        rec.close()
    finally:
        env.close()
    return {"plain": plain, "result": result, "art": art, "rows": read_recording(path), "rec": rec}


def test_recording_is_observation_only(episode):
    plain, result = episode["plain"], episode["result"]
    assert result.success == plain.success and result.sim_time_s == pytest.approx(plain.sim_time_s, abs=1e-9)
    assert result.info["plan_text"] == plain.info["plan_text"]


def test_cameras_points_scene_and_cloud_at_the_stages_time(episode):
    rows, art = episode["rows"], episode["art"]
    for cam, frame in art.observation.cameras.items():
        base = f"world/cameras/{cam}"
        (pin,) = rows[base]
        assert pin["t"] == 0.0
        np.testing.assert_allclose(np.asarray(pin["Pinhole:image_from_camera"]).reshape(3, 3).T, frame.K)
        np.testing.assert_allclose(np.reshape(pin["Transform3D:translation"], 3), frame.T_world_camera[:3, 3],
                                   atol=1e-6)
        w, h = frame.size
        assert rows[f"{base}/rgb"][0]["Image:buffer:len"] == w * h * 3
        assert rows[f"{base}/depth"][0]["DepthImage:buffer:len"] == w * h * 4  # float32 metres
    pointed = art.pointed
    (pts,) = rows[f"world/cameras/{pointed.camera}/points"]
    labels = [n for n, p in pointed.points.items() for _ in range(len(p))]
    assert pts["Points2D:labels"] == labels and len(labels) >= 3
    np.testing.assert_allclose(_positions(pts, "Points2D"),
                               np.concatenate([np.asarray(p, float) for p in pointed.points.values()]) + 0.5)
    for o in art.scene.objects:
        (obj,) = rows[f"world/scene/objects/{entity_name(o.name)}"]
        assert len(obj["Points3D:positions"]) == np.isfinite(o.points).all(axis=1).sum() and obj["t"] == 0.0
    assert len(rows["world/scene/obstacles"][0]["Points3D:positions"]) == len(art.scene.obstacles)
    assert len(rows["world/cloud/fused"][0]["Points3D:positions"]) == len(art.cloud.points) > 1000


def test_grasp_candidates_by_verdict_and_the_selected_gripper(episode):
    rows, art = episode["rows"], episode["art"]
    assert len(art.hgm_results) == len(art.grasps) >= 1
    for i, (h, g) in enumerate(zip(art.hgm_results, art.grasps, strict=True)):
        kept, rejected = rows[f"world/grasp/{i}/kept"][0], rows[f"world/grasp/{i}/rejected"][0]
        assert len(kept["Points3D:positions"]) == g.n_collision_free
        assert len(rejected["Points3D:positions"]) == g.n_candidates - g.n_collision_free
        assert len(kept["Arrows3D:vectors"]) == g.n_collision_free
        sel = rows[f"world/grasp/{i}/selected"][0]
        np.testing.assert_allclose(_positions(sel, "Points3D")[0], g.pose[:3, 3], atol=1e-6)
        assert len(rows[f"world/grasp/{i}/target"][0]["Points3D:positions"]) == len(h.target.points)
        assert len(rows[f"world/grasp/{i}/gripper"][0]["LineStrips3D:strips"]) == 2


def test_plan_paths_and_the_robot_over_simulated_time(episode):
    rows, art, result, rec = episode["rows"], episode["art"], episode["result"], episode["rec"]
    planned = rows["world/plan/planned"][0]
    assert len(planned["Points3D:positions"]) == len(art.plan.waypoints)
    executed = rows["world/plan/executed"][0]
    np.testing.assert_allclose(_positions(executed, "Points3D"), [w.position for w in art.executed_plan.waypoints],
                               atol=1e-6)
    # every joint path: its TCP curve, at the simulated time its execution began, ending at its waypoint
    assert art.paths
    for p, seg in zip(art.paths, [s for s in art.segments if "planner" in s], strict=True):
        (row,) = rows[f"world/motion/planned/step_{p['step']}"]
        assert row["t"] == pytest.approx(p["t_start"] - rec.t0, abs=1e-6)
        curve = np.asarray(row["LineStrips3D:strips"][0], dtype=float)
        assert len(curve) == len(p["q"])
        goal = art.executed_plan.steps[p["step"] - 1].position
        assert np.linalg.norm(curve[-1] - goal) <= seg["tcp_error_m"] + 0.01
    tcp = [r for r in rows["world/robot/tcp"] if r["t"] is not None]  # the static row holds the styling
    ts = np.array([r["t"] for r in tcp])
    assert ts[0] == 0.0 and np.all(np.diff(ts) >= 1 / 20 - 1e-6) and ts[-1] <= result.sim_time_s + 1e-6
    assert len(tcp) >= int(result.sim_time_s * 20) - 1  # one sample per 1/20 s of simulated time
    links = [r for r in rows["world/robot/links"] if r["t"] is not None]
    assert len(links) == len(tcp) and len(links[0]["Points3D:positions"]) >= 8
    assert len(links[0]["LineStrips3D:strips"]) == len(links[0]["Points3D:positions"]) - 1  # a tree of the links
    joints = rows["robot/joints"]
    assert [r["t"] for r in joints] == list(ts) and all(len(r["Scalars:scalars"]) == 7 for r in joints)
    np.testing.assert_allclose(joints[0]["Scalars:scalars"], episode["art"].observation.joint_positions, atol=1e-6)
    assert len(rows["robot/gripper"]) == len(tcp)
    (traj,) = rows["world/motion/executed"]
    assert len(traj["LineStrips3D:strips"][0]) == len(tcp)
    (outcome,) = rows["outcome"]
    assert outcome["t"] == pytest.approx(result.sim_time_s, abs=1e-6)
    assert ("SUCCESS" in outcome["TextDocument:text"][0]) == result.success


def test_gripper_lines_span_the_width_along_the_closing_axis():
    pose = np.eye(4)
    pose[:3, 3] = [0.4, 0.0, 0.1]
    fingers, stem = gripper_lines(pose, 0.06)
    np.testing.assert_allclose(fingers[0], [0.43, 0.0, 0.1])
    np.testing.assert_allclose(fingers[-1], [0.37, 0.0, 0.1])
    assert stem[0][2] < 0.1  # the palm is behind the TCP, against the approach (+z)


def test_hiwe_run_and_eval_write_recordings_and_hiwe_view_summarises(tmp_path, capsys):
    from hiwe.eval.config import EvalConfig
    from hiwe.eval.runner import run_eval

    out = tmp_path / "run"
    main(["run", "--task", TASK, "--seed", "1", "--viz", "rerun", "--video", "False", "--output_dir", str(out)])
    ep = out / f"{TASK}_seed1"
    assert "world/grasp/0/kept" in read_recording(ep / RRD_FILE)
    capsys.readouterr()
    assert main(["view", str(ep), "--summary", "True"]) == 0
    text = capsys.readouterr().out
    assert "world/robot/tcp" in text and "world/cameras/front/rgb" in text
    assert main(["view", str(tmp_path / "empty")]) == 2

    cfg = EvalConfig(tasks=(TASK,), seeds=1, episodes=1, output_dir=str(tmp_path / "eval"), backend="inline",
                     artefacts="all", viz="rerun")
    (record,) = run_eval(cfg, progress=False).records
    assert "outcome" in read_recording(record["artefacts"]["recording"])
    kept_failures = run_eval(dataclasses.replace(cfg, output_dir=str(tmp_path / "eval2"), artefacts="failures"),
                             progress=False).records[0]
    rrds = list((tmp_path / "eval2").rglob("*.rrd"))
    assert len(rrds) == (0 if kept_failures["success"] else 1)


def test_a_missing_sdk_is_a_typed_error_before_the_episode(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(MissingDependencyError, match="hiwe\\[viz\\]"):
        EpisodeRecording(tmp_path / RRD_FILE, "x")
    assert main(["run", "--task", TASK, "--viz", "rerun", "--output_dir", str(tmp_path)]) == 2
    assert "rerun-sdk" in capsys.readouterr().err and not list(tmp_path.rglob("*.rrd"))
