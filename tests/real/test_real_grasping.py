"""HGM on the real cell: the Piper's gripper boxes are the twin's gripper, and HGM's grasps on the sensor world's
cloud replace the planner's grasp waypoints in a real-cell episode (run on the twin)."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.commands.real import piper_planner
from hiwe.planning.base import make_planner_from_config
from hiwe.real.grasping import PIPER_GRIPPER, piper_hgm
from hiwe.real.twin import CellTwin
from hiwe.real.twin_eval import run_twin_episode
from hiwe.real.twin_model import FINGER_HALF, FINGERTIP_BEYOND_TCP
from hiwe.real.world import RealWorld


def test_the_gripper_boxes_are_the_twins_fingers_and_palm():
    twin = CellTwin()
    m = twin.model
    fx, fy, fz = FINGER_HALF
    assert PIPER_GRIPPER.finger_tip == pytest.approx(FINGERTIP_BEYOND_TCP)
    assert PIPER_GRIPPER.finger_base_z == pytest.approx(FINGERTIP_BEYOND_TCP - 2 * fz)
    assert PIPER_GRIPPER.finger_tip_thickness == pytest.approx(2 * fx)
    assert PIPER_GRIPPER.finger_half_width == pytest.approx(fy)
    palm = m.geom("palm")
    (lo, hi) = PIPER_GRIPPER.hand_boxes[0]
    np.testing.assert_allclose(np.asarray(hi[:2]), palm.size[:2], atol=1e-9)
    tcp = twin.kin.tcp_offset_m
    assert lo[2] == pytest.approx(-tcp) and hi[2] == pytest.approx(2 * palm.size[2] - tcp)
    twin.close()


@pytest.mark.parametrize("task", ["open_jar", "sort_object"])
def test_hgm_refines_the_grasps_of_a_real_cell_episode_and_it_still_succeeds(tmp_path, task):
    r = run_twin_episode(task, 0, "oracle", make_planner_from_config(piper_planner()), out_dir=tmp_path,
                         world=RealWorld(), hgm=piper_hgm())
    assert r["success"], r["reason"]
    import json

    ep = json.loads((tmp_path / "real_episode.json").read_text())
    assert len(ep["grasps"]) == ep["plan_text"].count("grasp=")
    for g in ep["grasps"]:
        assert 0.0 < g["width"] <= 0.07 and g["approach"][2] < -0.5  # from above, within the stroke
