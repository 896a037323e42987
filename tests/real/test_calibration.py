"""Eye-to-hand calibration on synthetic views: the ChArUco board held by the gripper is drawn into the image of a
camera at a known pose (a planar board's picture is a homography of its printed image), detected, and the
camera's pose solved back from the views and the gripper poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hiwe.errors import CalibrationError
from hiwe.real.calibration import (
    CharucoSpec,
    board_pose,
    board_view,
    read_cell,
    reproject,
    solve_eye_to_hand,
    write_cell,
)

K = np.array([[610.0, 0.0, 319.5], [0.0, 610.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = (640, 480)
PX = 120  # board image pixels per square


def _rot(axis, deg) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    return cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(deg))[0]


def _T(R: np.ndarray | None = None, t=(0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.eye(3) if R is None else R, t
    return T


def render(spec: CharucoSpec, T_camera_board: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: the board's picture as the camera at ``K`` sees it, on a grey background."""
    img = spec.image(PX)
    s = spec.square_m / PX  # metres per board pixel
    A = np.array([[s, 0, 0.5 * s], [0, s, 0.5 * s], [0, 0, 1.0]])  # board pixel -> board point (z = 0)
    H = K @ np.c_[T_camera_board[:3, 0], T_camera_board[:3, 1], T_camera_board[:3, 3]] @ A
    out = cv2.warpPerspective(img, H, SIZE, flags=cv2.INTER_LINEAR, borderValue=128)
    return np.repeat(out[..., None], 3, axis=2)


def _views(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    # the camera 0.75 m in front of the base, 0.65 m up, looking back down at the workspace
    R_bc = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]]) @ _rot([1, 0, 0], -25)
    T_base_camera = _T(R_bc, (0.75, 0.02, 0.65))
    T_gripper_board = _T(_rot([1, 0, 0], 180) @ _rot([0, 0, 1], 90), (0.02, -0.07, 0.05))
    grippers, boards = [], []
    for _ in range(n):
        axis = rng.normal(size=3)
        T_cb = _T(_rot(axis, rng.uniform(8, 30)), (rng.uniform(-0.12, 0.0), rng.uniform(-0.14, 0.0),
                                                  rng.uniform(0.55, 0.75)))
        grippers.append(T_base_camera @ T_cb @ np.linalg.inv(T_gripper_board))
        boards.append(T_cb)
    return T_base_camera, T_gripper_board, grippers, boards


def test_board_pose_is_found_in_a_rendered_view():
    spec = CharucoSpec()
    _, _, _, boards = _views(3)
    for T in boards:
        est = board_pose(render(spec, T), K, spec)
        assert est is not None
        assert np.linalg.norm(est[:3, 3] - T[:3, 3]) < 0.003
    assert board_pose(np.full((480, 640, 3), 128, np.uint8), K, spec) is None  # no board, no pose


def test_eye_to_hand_recovers_the_camera_pose_within_2_mm_and_0_2_degrees(tmp_path):
    spec = CharucoSpec()
    T_true, T_gb_true, grippers, boards = _views(15, seed=1)
    seen = [(g, board_view(render(spec, b), K, spec)) for g, b in zip(grippers, boards)]
    seen = [(g, b) for g, b in seen if b is not None]
    assert len(seen) >= 12
    res = solve_eye_to_hand([g for g, _ in seen], [b for _, b in seen], K)
    err_mm = np.linalg.norm(res.T_base_camera[:3, 3] - T_true[:3, 3]) * 1000
    dR = res.T_base_camera[:3, :3].T @ T_true[:3, :3]
    err_deg = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert err_mm < 2.0 and err_deg < 0.2, (err_mm, err_deg)
    assert res.residual_mm < 3.0 and res.residual_deg < 0.5
    np.testing.assert_allclose(res.T_gripper_board[:3, 3], T_gb_true[:3, 3], atol=0.003)
    # the check: a base-frame point lands where the true camera would image it
    p = np.array([[0.35, 0.0, 0.10]])
    true_uv = reproject(T_true, K, p)
    assert np.linalg.norm(reproject(res.T_base_camera, K, p) - true_uv) < 2.0
    cell = write_cell(tmp_path / "cell.json", res, camera="realsense", K=K, box_low=(0.05, -0.35, 0.005),
                      box_high=(0.55, 0.35, 0.5), table_plane=(0.0, 0.0, 1.0, 0.0), spec=spec)
    back = read_cell(cell)
    np.testing.assert_allclose(back["T_base_camera"], res.T_base_camera)
    assert back["calibration"]["views"] == len(seen) and back["table_plane"] == [0.0, 0.0, 1.0, 0.0]


def test_too_few_views_and_unknown_cell_files_are_typed_errors(tmp_path):
    with pytest.raises(CalibrationError, match=">= 3 paired views"):
        solve_eye_to_hand([np.eye(4)] * 2, [np.eye(4)] * 2)
    with pytest.raises(CalibrationError, match="no cell file"):
        read_cell(tmp_path / "missing.json")
    (tmp_path / "old.json").write_text('{"version": 0}')
    with pytest.raises(CalibrationError, match="version 0"):
        read_cell(tmp_path / "old.json")


@pytest.mark.slow
def test_hiwe_real_calibrate_moves_through_the_poses_and_writes_the_cell(tmp_path, capsys):
    """The capture loop end to end: the (dry-run) arm visits the poses through its guard; the replayed frames are the
    board, mounted on the gripper, drawn where a camera at a known pose sees it at each of those poses."""
    import json

    from hiwe.cli import main
    from hiwe.real.camera import FrameRecorder
    from hiwe.real.kinematics import PiperKinematics
    from hiwe.types import CameraFrame

    spec, kin = CharucoSpec(), PiperKinematics()
    ready = np.array([0.0, 1.0, -1.0, 0.0, 0.5, 0.0])
    R_bc = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]]) @ _rot([1, 0, 0], -25)
    T_bc = _T(R_bc, (0.75, 0.02, 0.65))
    # the mount: at the ready pose the board faces the camera, 0.6 m in front of it
    T_gb = np.linalg.inv(kin.fk(ready)) @ T_bc @ _T(np.eye(3), (-0.07, -0.10, 0.6))
    rng = np.random.default_rng(3)
    poses = [ready + rng.uniform(-1, 1, 6) * np.array([0.12, 0.08, 0.08, 0.25, 0.25, 0.3]) for _ in range(12)]
    rec = FrameRecorder(tmp_path / "frames")
    for q in poses:
        T_cb = np.linalg.inv(T_bc) @ kin.fk(q) @ T_gb
        rgb = render(spec, T_cb)
        rec.write(CameraFrame(name="realsense", rgb=rgb, depth=np.full(rgb.shape[:2], np.nan, np.float32), K=K,
                              T_world_camera=np.eye(4)))
    (tmp_path / "poses.json").write_text(json.dumps([q.tolist() for q in poses]))
    rc = main(["real", "calibrate", "--poses", str(tmp_path / "poses.json"), "--camera",
               f"replay:{tmp_path / 'frames'}", "--cell", str(tmp_path / "cell.json")])
    assert rc == 0, capsys.readouterr().err
    cell = read_cell(tmp_path / "cell.json")
    err_mm = np.linalg.norm(cell["T_base_camera"][:3, 3] - T_bc[:3, 3]) * 1000
    dR = cell["T_base_camera"][:3, :3].T @ T_bc[:3, :3]
    assert err_mm < 2.0 and np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 0.2
    assert cell["calibration"]["views"] >= 10
