"""Eye-to-hand calibration of a fixed camera with a ChArUco board held by the gripper, and the cell file.

Capture: at each of several arm poses (``T_base_gripper``, the arm's forward kinematics at its measured joints) the
camera sees the board; :func:`board_pose` finds its ChArUco corners (OpenCV's ``CharucoDetector``) and solves the
board's pose in the camera (``solvePnP``). :func:`solve_eye_to_hand` then solves ``T_base_camera`` with OpenCV's
``calibrateHandEye`` (for a fixed camera it is given the base-to-gripper transforms, and returns camera-to-base)
and reports the residual: the spread, over the views, of the board's pose in the gripper that each view implies
(it is one rigid mount, so a perfect calibration gives one pose). :func:`write_cell` writes the cell file: the
camera's extrinsics, the table plane, the workspace box and the residual.

Frames: the arm's base frame (the cell's world frame), OpenCV camera axes, metres.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hiwe.errors import CalibrationError

#: Format version of the cell file.
CELL_VERSION = 1


@dataclass(frozen=True)
class CharucoSpec:
    """The printed board: squares across and down, square and marker edge (metres), ArUco dictionary name."""

    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.03
    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"

    def board(self):
        """The ``cv2.aruco.CharucoBoard``."""
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_m, self.marker_m, d)

    def image(self, px_per_square: int = 100) -> np.ndarray:
        """(H, W) uint8 picture of the board to print, no margin: pixel (u, v) is the board point
        ``((u + 0.5), (v + 0.5)) * square_m / px_per_square`` (board frame, z = 0)."""
        return self.board().generateImage((self.squares_x * px_per_square, self.squares_y * px_per_square),
                                          marginSize=0, borderBits=1)


def _pose(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    import cv2

    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=float).reshape(3))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


@dataclass(frozen=True)
class BoardView:
    """One view of the board: its pose in the camera and the corners it was solved from.

    Attributes:
        T_camera_board: (4, 4) metres.
        object_points: (N, 3) the corners in the board frame, metres.
        image_points: (N, 2) where they were found, pixels.
    """

    T_camera_board: np.ndarray
    object_points: np.ndarray
    image_points: np.ndarray


def board_view(rgb: np.ndarray, K: np.ndarray, spec: CharucoSpec | None = None, dist: np.ndarray | None = None,
               min_corners: int = 6) -> BoardView | None:
    """The board in an image, or None when fewer than ``min_corners`` ChArUco corners are found. ``rgb`` (H, W, 3)
    uint8 or (H, W) gray; ``K`` (3, 3) pixels; ``dist`` OpenCV distortion (default none: a RealSense's colour
    stream is undistorted)."""
    import cv2

    spec = spec or CharucoSpec()
    board = spec.board()
    gray = rgb if rgb.ndim == 2 else cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < min_corners:
        return None
    obj, img = board.matchImagePoints(corners, ids)
    ok, rvec, tvec = cv2.solvePnP(obj, img, np.asarray(K, dtype=float),
                                  np.zeros(5) if dist is None else np.asarray(dist, dtype=float))
    if not ok:
        return None
    return BoardView(_pose(rvec, tvec), obj.reshape(-1, 3).astype(float), img.reshape(-1, 2).astype(float))


def board_pose(rgb: np.ndarray, K: np.ndarray, spec: CharucoSpec | None = None, dist: np.ndarray | None = None,
               min_corners: int = 6) -> np.ndarray | None:
    """(4, 4) ``T_camera_board`` of :func:`board_view`, or None."""
    view = board_view(rgb, K, spec, dist, min_corners)
    return None if view is None else view.T_camera_board


@dataclass(frozen=True)
class HandEyeResult:
    """A solved calibration.

    Attributes:
        T_base_camera: (4, 4) the camera's pose in the base frame.
        T_gripper_board: (4, 4) the board's pose in the gripper frame (the mean over the views).
        residual_mm: RMS distance of each view's board position (in the gripper frame) from their mean, mm.
        residual_deg: RMS angle of each view's board rotation from their mean, degrees.
        views: views used.
    """

    T_base_camera: np.ndarray
    T_gripper_board: np.ndarray
    residual_mm: float
    residual_deg: float
    views: int


def solve_eye_to_hand(T_base_gripper: list[np.ndarray], views: list[BoardView] | list[np.ndarray],
                      K: np.ndarray | None = None) -> HandEyeResult:
    """``T_base_camera`` of a fixed camera from paired gripper poses and board views (see the module docstring).

    With :class:`BoardView` s and ``K``, the solution of ``calibrateHandEye`` is refined by least squares on every
    corner's reprojection error over all views at once (both unknowns, the camera's and the board mount's pose);
    with bare ``T_camera_board`` matrices it is ``calibrateHandEye``'s alone.

    Raises:
        CalibrationError: fewer than 3 views, unequal lists, or a solution that does not exist.
    """
    import cv2

    if len(T_base_gripper) != len(views) or len(T_base_gripper) < 3:
        raise CalibrationError(f"hand-eye calibration needs >= 3 paired views, got {len(T_base_gripper)} gripper "
                               f"poses and {len(views)} board views")
    T_camera_board = [v.T_camera_board if isinstance(v, BoardView) else np.asarray(v, dtype=float) for v in views]
    inv = [np.linalg.inv(T) for T in T_base_gripper]  # eye-to-hand: base -> gripper in place of gripper -> base
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in inv], [T[:3, 3] for T in inv],
                                [T[:3, :3] for T in T_camera_board], [T[:3, 3] for T in T_camera_board],
                                method=cv2.CALIB_HAND_EYE_PARK)
    if R is None or not np.all(np.isfinite(R)) or not np.all(np.isfinite(t)):
        raise CalibrationError("hand-eye calibration found no solution (are the views varied in rotation?)")
    T_bc = np.eye(4)
    T_bc[:3, :3], T_bc[:3, 3] = R, np.asarray(t).reshape(3)
    T_gb = _mean_pose([np.linalg.inv(Tg) @ T_bc @ Tc for Tg, Tc in zip(T_base_gripper, T_camera_board)])
    if K is not None and all(isinstance(v, BoardView) for v in views):
        T_bc, T_gb = _refine(T_bc, T_gb, T_base_gripper, views, np.asarray(K, dtype=float))  # type: ignore[arg-type]
    mounts = [np.linalg.inv(Tg) @ T_bc @ Tc for Tg, Tc in zip(T_base_gripper, T_camera_board)]
    pos = np.array([M[:3, 3] for M in mounts])
    angles = [np.degrees(np.arccos(np.clip((np.trace(T_gb[:3, :3].T @ M[:3, :3]) - 1) / 2, -1, 1))) for M in mounts]
    return HandEyeResult(T_bc, T_gb, float(np.sqrt(np.mean(np.sum((pos - T_gb[:3, 3]) ** 2, axis=1)))) * 1000,
                         float(np.sqrt(np.mean(np.square(angles)))), len(mounts))


def _mean_pose(poses: list[np.ndarray]) -> np.ndarray:
    """The pose whose position is the mean and whose rotation is the chordal mean of ``poses``."""
    u, _, vt = np.linalg.svd(sum(P[:3, :3] for P in poses))
    T = np.eye(4)
    T[:3, :3] = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    T[:3, 3] = np.mean([P[:3, 3] for P in poses], axis=0)
    return T


def _refine(T_bc: np.ndarray, T_gb: np.ndarray, T_base_gripper: list[np.ndarray], views: list[BoardView],
            K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares refinement of (T_base_camera, T_gripper_board) on the corners' reprojection errors, pixels."""
    import cv2
    from scipy.optimize import least_squares

    def unpack(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _pose(x[0:3], x[3:6]), _pose(x[6:9], x[9:12])

    def residuals(x: np.ndarray) -> np.ndarray:
        bc, gb = unpack(x)
        cb = np.linalg.inv(bc)
        out = []
        for Tg, v in zip(T_base_gripper, views):
            T = cb @ Tg @ gb
            p = (T[:3, :3] @ v.object_points.T).T + T[:3, 3]
            uv = (K @ p.T).T
            out.append((uv[:, :2] / uv[:, 2:3] - v.image_points).ravel())
        return np.concatenate(out)

    x0 = np.concatenate([cv2.Rodrigues(T_bc[:3, :3])[0].ravel(), T_bc[:3, 3],
                         cv2.Rodrigues(T_gb[:3, :3])[0].ravel(), T_gb[:3, 3]])
    sol = least_squares(residuals, x0, method="lm")
    return unpack(sol.x)


def reproject(T_base_camera: np.ndarray, K: np.ndarray, points_base: np.ndarray) -> np.ndarray:
    """(N, 2) pixels of base-frame points (N, 3) in the calibrated camera (the check: the gripper's TCP drawn where
    the image shows it)."""
    p = np.atleast_2d(np.asarray(points_base, dtype=float))
    cam = (np.linalg.inv(T_base_camera) @ np.c_[p, np.ones(len(p))].T)[:3]
    uv = np.asarray(K, dtype=float) @ cam
    return (uv[:2] / uv[2]).T


def write_cell(path: str | Path, result: HandEyeResult, *, camera: str, K: np.ndarray,
               box_low: tuple[float, float, float], box_high: tuple[float, float, float],
               table_plane: tuple[float, float, float, float] | None = None,
               spec: CharucoSpec | None = None) -> Path:
    """Write the cell file (JSON): the camera's name, K and ``T_base_camera``, the table plane ``(a, b, c, d)``
    with ``a x + b y + c z + d = 0`` in the base frame (when measured), the workspace box and the calibration's
    residual and board."""
    data = {"version": CELL_VERSION, "camera": camera, "K": np.asarray(K).tolist(),
            "T_base_camera": result.T_base_camera.tolist(), "table_plane": None if table_plane is None else
            [float(v) for v in table_plane], "box_low": list(box_low), "box_high": list(box_high),
            "calibration": {"views": result.views, "residual_mm": round(result.residual_mm, 3),
                            "residual_deg": round(result.residual_deg, 4), "board": asdict(spec or CharucoSpec()),
                            "T_gripper_board": result.T_gripper_board.tolist()}}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(data, indent=1))
    return p


def read_cell(path: str | Path) -> dict:
    """The cell file as a dict (``T_base_camera`` and ``K`` as arrays).

    Raises:
        CalibrationError: missing, or a format version this code does not know.
    """
    p = Path(path)
    if not p.exists():
        raise CalibrationError(f"no cell file at {p}: run the calibration first")
    data = json.loads(p.read_text())
    if data.get("version") != CELL_VERSION:
        raise CalibrationError(f"{p}: cell file version {data.get('version')!r} is not {CELL_VERSION}")
    data["T_base_camera"], data["K"] = np.array(data["T_base_camera"]), np.array(data["K"])
    return data
