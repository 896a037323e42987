"""The real cell's MuJoCo twin: its arm is the kinematic model's, and each of the paper's four real tasks runs as a
dry run on frames the twin rendered, replayed, with every command inside the safety limits; the twin executes the
command stream and judges the task."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from hiwe.cli import main
from hiwe.commands.real import piper_planner
from hiwe.planning.base import make_planner_from_config
from hiwe.real.camera import FrameRecorder, ReplayCamera
from hiwe.real.episode import run_real_episode
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.piper import PiperArm
from hiwe.real.safety import SafetyLimits
from hiwe.real.twin import CellTwin, TwinOraclePointer, TwinSDK
from hiwe.real.twin_eval import RESULTS_FILE
from hiwe.real.twin_tasks import TWIN_TASKS, twin_task
from hiwe.real.world import RealWorld


def test_the_twins_arm_is_the_kinematic_model():
    twin = CellTwin()
    kin = PiperKinematics()
    rng = np.random.default_rng(0)
    m, d = twin.model, twin.data
    for _ in range(10):
        q = rng.uniform(kin.limits[:, 0], kin.limits[:, 1])
        d.qpos[twin.arm_qpos] = q
        mujoco.mj_kinematics(m, d)
        frames = kin.frames(q)
        for i in range(6):
            np.testing.assert_allclose(d.xpos[m.body(f"link{i + 1}").id], frames[i][:3, 3], atol=1e-8)
            np.testing.assert_allclose(d.xmat[m.body(f"link{i + 1}").id].reshape(3, 3), frames[i][:3, :3], atol=1e-8)
        np.testing.assert_allclose(d.site_xpos[m.site("tcp").id], frames[-1][:3, 3], atol=1e-8)
    twin.close()


def test_the_twin_camera_sees_each_tasks_objects_where_they_are():
    for name in TWIN_TASKS:
        task = twin_task(name, 0)
        twin = CellTwin(task)
        frame = twin.render(segmentation=True)
        assert frame.segmentation is not None and frame.segmentation.shape == (480, 640)
        for obj in task.relevant:
            mask = frame.mask(obj)
            assert mask.sum() > 200, (name, obj)
            # the depth of the mask's pixels, lifted, lands on the object's body (within its size)
            v, u = np.argwhere(mask)[len(np.argwhere(mask)) // 2]
            z = frame.depth[v, u]
            ray = np.linalg.inv(frame.K) @ np.array([u, v, 1.0]) * z
            p = frame.T_world_camera[:3, :3] @ ray + frame.T_world_camera[:3, 3]
            body = next(b for b, e in task.entities.items() if e == obj)
            assert np.linalg.norm(p[:2] - twin.body_pos(body)[:2]) < 0.12, (name, obj, p)
        twin.close()


def _stream_within_limits(sdk: TwinSDK, limits: SafetyLimits, kin: PiperKinematics) -> int:
    joints = [c for c in sdk.commands if c["call"] == "JointCtrl"]
    qs = np.array([c["joints_rad"] for c in joints])
    ts = np.array([c["t"] for c in joints])
    lim = kin.limits
    assert np.all(qs >= lim[:, 0] + limits.joint_margin_rad - 1e-6)
    assert np.all(qs <= lim[:, 1] - limits.joint_margin_rad + 1e-6)
    for q in qs:
        p = kin.fk(q)[:3, 3]
        assert np.all(p >= np.array(limits.box_low) - 1e-9) and np.all(p <= np.array(limits.box_high) + 1e-9)
    steps = np.max(np.abs(np.diff(qs, axis=0)), axis=1)
    assert np.all(steps <= limits.max_joint_step_rad + 1e-6)
    speeds = steps / np.maximum(np.diff(ts), 1e-9)
    assert np.all(speeds <= limits.max_joint_speed_rad_s + 1e-3)
    return len(qs)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(TWIN_TASKS))
def test_each_real_task_runs_on_replayed_twin_frames_inside_the_limits_and_succeeds(tmp_path, name):
    task = twin_task(name, 0)
    twin = CellTwin(task)
    FrameRecorder(tmp_path / "frames").write(twin.render())
    camera = ReplayCamera(tmp_path / "frames")
    sdk = TwinSDK(twin)
    limits = SafetyLimits()
    arm = PiperArm(sdk, limits, clock=twin.clock, sleep=twin.sleep)
    arm.connect()
    planner = make_planner_from_config(piper_planner())
    # PRIVILEGED (the twin's masks): this test is about the command stream, not perception
    ep = run_real_episode(camera, arm, TwinOraclePointer(twin, task.relevant), planner, task.instruction,
                          out_dir=tmp_path / "run", world=RealWorld())  # the sensor world, as hiwe real run
    assert ep.failure is None, ep.failure
    assert _stream_within_limits(sdk, limits, arm.kin) > 20
    strokes = [c["stroke_m"] for c in sdk.commands if c["call"] == "GripperCtrl"]
    assert 0.07 in strokes and 0.0 in strokes[1:]
    twin.settle(1.0)
    ok, reason = twin.check()
    assert ok, reason
    saved = json.loads((tmp_path / "run" / "real_episode.json").read_text())
    assert saved["plan_text"] == ep.plan_text and saved["failure"] is None
    twin.close()


def test_a_task_check_fails_when_nothing_is_done():
    for name in TWIN_TASKS:
        twin = CellTwin(twin_task(name, 3))
        twin.settle(0.5)
        ok, reason = twin.check()
        assert not ok and reason, name
        twin.close()


def test_a_grasped_object_follows_the_hand_and_falls_when_released():
    twin = CellTwin(twin_task("open_jar", 0))
    kin = PiperKinematics()
    from hiwe.geometry.rotations import gripper_rotation

    lid = twin.body_pos("jar_lid")
    T = np.eye(4)
    T[:3, :3] = gripper_rotation(np.array([0.0, 0.0, -1.0]), 0.0)
    above, at = T.copy(), T.copy()
    above[:3, 3], at[:3, 3] = lid + [0, 0, 0.06], lid + [0, 0, 0.01]
    q_above = kin.ik(above, twin.q_target)
    twin.command_gripper(0.07)
    twin.command_joints(q_above)
    twin.sleep(3.0)
    twin.command_joints(kin.ik(at, q_above, restarts=False))
    twin.sleep(1.0)
    twin.command_gripper(0.0)
    twin.sleep(1.0)
    assert twin.held is not None and 0.04 < twin.width < 0.06  # closed on the 5.4 cm lid
    twin.command_joints(q_above)
    twin.sleep(1.0)
    assert twin.body_pos("jar_lid")[2] > lid[2] + 0.04
    twin.command_gripper(0.07)
    twin.sleep(1.0)
    assert twin.held is None and twin.body_pos("jar_lid")[2] < lid[2] + 0.02  # fell back onto the jar or table
    twin.close()


@pytest.mark.slow
def test_hiwe_real_twin_writes_results_and_resumes_without_repeating(tmp_path, capsys):
    out = tmp_path / "twin"
    args = ["real", "twin", "--tasks", "open_jar", "--groups", "1", "--episodes", "2", "--output_dir", str(out),
            "--progress", "False"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "open_jar" in text and "PRIVILEGED" in text and "HiWE (paper, real arm)" in text
    lines = (out / RESULTS_FILE).read_text().splitlines()
    assert [json.loads(x)["seed"] for x in lines] == [0, 1]
    with (out / RESULTS_FILE).open("a") as f:
        f.write('{"task": "open_jar", "se')  # a line cut by a kill
    assert main(args[:-4] + ["--episodes", "3", "--output_dir", str(out), "--progress", "False"]) == 0
    seeds = [json.loads(x)["seed"] for x in (out / RESULTS_FILE).read_text().splitlines() if x.endswith("}")]
    assert seeds == [0, 1, 2]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["tasks"]["open_jar"]["episodes"] == 3
    assert (out / "open_jar" / "seed2" / "frames" / "meta.json").exists()


def test_unknown_twin_tasks_are_refused(tmp_path, capsys):
    assert main(["real", "twin", "--tasks", "fold_laundry", "--output_dir", str(tmp_path)]) == 2
    assert "unknown real-cell tasks" in capsys.readouterr().err


def test_a_real_cell_episode_is_recorded_for_the_viewer(tmp_path):
    pytest.importorskip("rerun")
    from hiwe.real.twin_eval import run_twin_episode
    from hiwe.recording import RRD_FILE, read_recording

    out = tmp_path / "ep"
    r = run_twin_episode("open_jar", 0, "oracle", make_planner_from_config(piper_planner()), out_dir=out,
                         viz="rerun")
    assert r["success"], r["reason"]
    rows = read_recording(out / RRD_FILE)
    ep = json.loads((out / "real_episode.json").read_text())
    cam = rows["world/cameras/realsense"][0]
    assert cam["t"] == 0.0 and cam["Pinhole:resolution"] == [[640.0, 480.0]]
    assert rows["world/cameras/realsense/rgb"][0]["Image:buffer:len"] == 640 * 480 * 3
    labels = rows["world/cameras/realsense/points"][0]["Points2D:labels"]
    assert sorted(set(labels)) == ["jar", "jar lid"] and len(labels) == 10
    assert len(rows["world/scene/objects/jar_lid"][0]["Points3D:positions"]) == 5
    assert len(rows["world/plan/planned"][0]["Points3D:positions"]) == ep["plan_text"].count("\nmove ")
    # one robot sample per joint command, at the command's time on the arm's (the twin's) clock
    cmds = [json.loads(x) for x in (out / "commands.jsonl").read_text().splitlines()]
    joint_t = np.array([c["t"] for c in cmds if c["call"] == "JointCtrl"])
    tcp = [x for x in rows["world/robot/tcp"] if x["t"] is not None]
    first = next(c["t"] for c in cmds if c["call"] == "GripperCtrl" and c["stroke_m"] > 0)  # the plan's "open"
    np.testing.assert_allclose([x["t"] for x in tcp], joint_t - first, atol=1e-6)
    joints = [x for x in rows["robot/joints"] if x["t"] is not None]
    assert all(len(x["Scalars:scalars"]) == 6 for x in joints)
    last = np.array(cmds[[i for i, c in enumerate(cmds) if c["call"] == "JointCtrl"][-1]]["joints_rad"])
    np.testing.assert_allclose(tcp[-1]["Points3D:positions"][0], PiperKinematics().fk(last)[:3, 3], atol=1e-4)
    assert rows["outcome"][-1]["TextDocument:text"] == ["real cell: all stages ran"]


def test_calibration_recovers_the_twins_camera_from_board_views_it_rendered():
    """The capture loop of hiwe real calibrate on the twin: the arm (through its safety guard) carries a ChArUco
    board through 15 poses, the twin's camera renders each view, the solver recovers the camera's pose."""
    from hiwe.real.calibrate import capture_and_solve
    from hiwe.real.calibration import CharucoSpec
    from hiwe.real.twin import TwinCamera
    from hiwe.real.twin_model import charuco_tool, default_camera_pose

    kin, spec, T_cam = PiperKinematics(), CharucoSpec(), default_camera_pose()
    qc = np.array([0.0, 1.5, -1.2, 0.0, 0.4, 0.0])
    # the board faces the camera at qc, 6 cm in front of the gripper (toward the camera)
    R_f = kin.frames(qc)[5][:3, :3]
    R_fb = R_f.T @ T_cam[:3, :3]
    w, h = spec.squares_x * spec.square_m, spec.squares_y * spec.square_m
    centre = np.array([0.0, 0.0, 0.10]) + R_f.T @ (-T_cam[:3, 2]) * 0.06
    T_fb = np.eye(4)
    T_fb[:3, :3], T_fb[:3, 3] = R_fb, centre - R_fb[:, 0] * w / 2 - R_fb[:, 1] * h / 2
    twin = CellTwin(tool=charuco_tool(spec, T_fb), q0=qc)
    arm = PiperArm(TwinSDK(twin), clock=twin.clock, sleep=twin.sleep)
    arm.connect()
    rng = np.random.default_rng(0)
    poses = [qc + rng.uniform(-1, 1, 6) * np.array([0.25, 0.12, 0.12, 0.35, 0.25, 0.35]) for _ in range(15)]
    res, report = capture_and_solve(arm, TwinCamera(twin), poses, spec=spec, settle_s=0.2, log=lambda *a: None)
    assert report["views"] >= 12
    err_mm = np.linalg.norm(res.T_base_camera[:3, 3] - T_cam[:3, 3]) * 1000
    dR = res.T_base_camera[:3, :3].T @ T_cam[:3, :3]
    err_deg = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert err_mm < 2.0 and err_deg < 0.2, (err_mm, err_deg)
    T_tcp_board = np.linalg.inv(kin.frames(qc)[-1]) @ kin.frames(qc)[5] @ T_fb
    np.testing.assert_allclose(res.T_gripper_board[:3, 3], T_tcp_board[:3, 3], atol=0.002)
    twin.close()


def test_a_twin_run_resumes_only_its_own_settings(tmp_path):
    import json as _json

    from hiwe.errors import ConfigError
    from hiwe.real.twin_eval import RESULTS_FILE, SETTINGS_FILE, run_twin_eval

    def run(settings):  # no tasks: only the directory's checks run
        return run_twin_eval((), 1, 1, tmp_path, lambda: "oracle", None, progress=False, settings=settings)

    assert run({"hgm": True}) == [] and _json.loads((tmp_path / SETTINGS_FILE).read_text()) == {"hgm": True}
    (tmp_path / RESULTS_FILE).write_text(_json.dumps({"task": "open_jar", "seed": 0, "success": True}) + "\n")
    assert len(run({"hgm": True})) == 1  # the same settings resume
    with pytest.raises(ConfigError, match="hgm differ"):
        run({"hgm": False})  # another configuration's results are never mixed in
    (tmp_path / SETTINGS_FILE).unlink()
    with pytest.raises(ConfigError, match="unknown settings"):
        run({"hgm": True})
