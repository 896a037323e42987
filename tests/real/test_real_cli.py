"""``hiwe real execute`` (dry run) and ``hiwe real record`` from the command line; no device is opened."""

from __future__ import annotations

import json

import numpy as np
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
    import pytest

    pytest.importorskip("pyrealsense2")
    assert main(["real", "record", "--output_dir", str(tmp_path / "f"), "--frames", "2"]) == 2
    assert "could not be started" in capsys.readouterr().err
