"""``hiwe real execute`` (dry run) and ``hiwe real record`` from the command line; no device is opened."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_execute import PICK

from hiwe.cli import main
from hiwe.real.kinematics import PiperKinematics


def test_dry_run_writes_the_command_stream_inside_the_box(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text(PICK)
    assert main(["real", "execute", "--plan", str(plan), "--output_dir", str(tmp_path / "out")]) == 0
    assert "dry run: 5 steps" in capsys.readouterr().out
    cmds = [json.loads(line) for line in (tmp_path / "out" / "commands.jsonl").read_text().splitlines()]
    joints = [c["joints_rad"] for c in cmds if c["call"] == "JointCtrl"]
    assert len(joints) > 10
    tcp = PiperKinematics().fk(np.array(joints[-1]))[:3, 3]
    np.testing.assert_allclose(tcp, [0.30, 0.05, 0.10], atol=1e-3)
    assert json.loads((tmp_path / "out" / "execute.json").read_text())["dry_run"] is True


def test_a_plan_outside_the_box_exits_2_and_sends_no_motion(tmp_path, capsys):
    plan = tmp_path / "plan.txt"
    plan.write_text("open\nmove 0.30 0.05 0.10 approach=down\nmove 0.30 0.05 0.58")
    rc = main(["real", "execute", "--plan", str(plan), "--output_dir", str(tmp_path / "out"),
               "--safety.box_high", "0.55", "0.35", "0.45"])
    assert rc == 2 and "outside" in capsys.readouterr().err
    stream = tmp_path / "out" / "commands.jsonl"
    assert not stream.exists() or all(json.loads(x)["call"] not in ("JointCtrl", "GripperCtrl")
                                      for x in stream.read_text().splitlines())


def test_record_without_a_camera_is_a_clear_error(tmp_path, capsys):
    pytest.importorskip("pyrealsense2")
    assert main(["real", "record", "--output_dir", str(tmp_path / "f"), "--frames", "2"]) == 2
    assert "could not be started" in capsys.readouterr().err


#: The rules planner's general (Panda) heights; ``hiwe real`` defaults to the Piper's (piper_planner), whose
#: TCP points straight down only up to about z = 0.08 m at 0.37 m from its base.
PANDA_RULES = ["--planner.rules.pregrasp_height", "0.10", "--planner.rules.lift_z", "0.15",
               "--planner.rules.retreat_height", "0.10", "--planner.rules.push_tilt_deg", "45"]


#: The replayed frame here is the simulation's (a Panda standing where the Piper's base is, seen from 1.5 m at 256 px),
#: not a Piper cell's: without the sensor world (the Panda would be an obstacle around the Piper's base) and HGM the
#: plans are executed as written. Both are tested on the twin's frames (test_real_world.py, test_real_grasping.py).
SIM_FRAME = ["--hgm", "False", "--obstacles", "False"]


def _replayed_scene(tmp_path):
    """One front-camera frame of the put_block scene (seed 0), recorded as a replay directory."""
    from hiwe.env import TaskEnv
    from hiwe.real.camera import FrameRecorder

    env = TaskEnv("put_block")
    try:
        env.reset(0)
        FrameRecorder(tmp_path / "frames").write(env.world.render("front", segmentation=False))
    finally:
        env.close()
    return tmp_path / "frames"


@pytest.mark.slow
@pytest.mark.parametrize("instruction", ["put the block on the target", "push the block onto the target"])
def test_a_real_run_on_replayed_frames_produces_a_guarded_command_stream(tmp_path, capsys, instruction):
    frames = _replayed_scene(tmp_path)
    out = tmp_path / "run"
    rc = main(["real", "run", "--camera", f"replay:{frames}", "--instruction", instruction, "--output_dir", str(out),
               "--viz", "rerun", *SIM_FRAME])
    assert rc == 0, capsys.readouterr().out
    ep = json.loads((out / "real_episode.json").read_text())
    assert ep["failure"] is None and ep["pointer_answer"].startswith("{") and "block" in ep["pointer_answer"]
    cmds = [json.loads(line) for line in (out / "commands.jsonl").read_text().splitlines()]
    joints = np.array([c["joints_rad"] for c in cmds if c["call"] == "JointCtrl"])
    assert len(joints) > 20
    kin = PiperKinematics()
    for q in joints:
        assert kin.within_limits(q)
        assert 0.005 <= kin.fk(q)[2, 3] <= 0.5
    strokes = [c["stroke_m"] for c in cmds if c["call"] == "GripperCtrl"]
    assert 0.0 in strokes[1:]  # the gripper closed (to grasp, or the fingers closed for the push)
    pytest.importorskip("rerun")
    from hiwe.recording import RRD_FILE, read_recording

    rows = read_recording(out / RRD_FILE)  # the recording: one robot sample per joint command
    assert len([r for r in rows["robot/joints"] if r["t"] is not None]) == len(joints)
    assert "world/cameras/front/points" in rows and "world/plan/planned" in rows


@pytest.mark.slow
def test_an_unreachable_plan_fails_before_any_motion(tmp_path):
    frames = _replayed_scene(tmp_path)
    out = tmp_path / "run"
    rc = main(["real", "run", "--camera", f"replay:{frames}", "--instruction", "put the block on the target",
               "--output_dir", str(out), *PANDA_RULES, *SIM_FRAME])  # out of the Piper's reach
    assert rc == 1
    ep = json.loads((out / "real_episode.json").read_text())
    assert ep["failure"]["stage"] == "motion" and ep["failure"]["error_type"] == "IKError"
    calls = [json.loads(line)["call"] for line in (out / "commands.jsonl").read_text().splitlines()]
    assert "JointCtrl" not in calls  # every waypoint is solved before the first command


def test_the_oracle_pointer_is_refused_on_the_real_cell(tmp_path, capsys):
    assert main(["real", "run", "--instruction", "pick up the cup", "--pointer.backend", "oracle",
                 "--output_dir", str(tmp_path)]) == 2
    assert "the real cell has none" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["run", "--instruction", "pick up the cup"], ["calibrate", "--poses", "P"]])
def test_the_real_arm_is_refused_replayed_frames(tmp_path, capsys, monkeypatch, command):
    from hiwe.real.piper import PiperArm

    def no_arm(cls, can="can0", **kw):
        raise AssertionError("the arm was connected")

    monkeypatch.setattr(PiperArm, "open", classmethod(no_arm))
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps([[0.0] * 6]))
    args = [str(poses) if a == "P" else a for a in command]
    assert main(["real", *args, "--camera", f"replay:{tmp_path}", "--dry_run", "False"]) == 2
    assert "needs the live camera" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("answer, moved", [("n\n", False), ("y\n", True)])
def test_the_real_arm_moves_only_after_the_operator_approves_the_plan(tmp_path, capsys, monkeypatch, answer, moved):
    import io

    from fake_piper import FakePiperSDK

    from hiwe.real.camera import ReplayCamera
    from hiwe.real.piper import PiperArm

    frames = _replayed_scene(tmp_path)
    sdk = FakePiperSDK(joints_mdeg=[0, 57296, -57296, 0, 28648, 0])  # the ready pose
    monkeypatch.setattr(PiperArm, "open", classmethod(lambda cls, can="can0", **kw: cls(sdk, **kw)))

    def live(camera, serial="", cell="", need_pose=False):  # the "RealSense": the recorded frame, pose included
        assert camera == "realsense" and need_pose
        cam = ReplayCamera(frames)
        cam.start()
        return cam

    monkeypatch.setattr("hiwe.commands.real._camera", live)
    monkeypatch.setattr("sys.stdin", io.StringIO(answer))
    monkeypatch.setattr("time.sleep", lambda s: None)
    out = tmp_path / "run"
    rc = main(["real", "run", "--camera", "realsense", "--instruction", "put the block on the target",
               "--output_dir", str(out), "--dry_run", "False", "--cell", "", *SIM_FRAME])
    text = capsys.readouterr()
    assert "Move the arm? [y/N]" in text.out and (out / "points.png").exists()
    joint_calls = [c for c in sdk.calls if c[0] == "JointCtrl"]
    assert bool(joint_calls) == moved
    ep = json.loads((out / "real_episode.json").read_text())
    if not moved:
        assert rc == 1 and ep["failure"]["error_type"] == "NotApprovedError"
