"""HiWE's world's cameras: RLBench's poses, MuJoCo -> OpenCV camera models, and the offscreen renderer.

The one place where MuJoCo's camera frame (looking along -z, y up) becomes OpenCV's (z forward, y down), see
:mod:`hiwe.types`. Camera poses are RLBench's (specs/rlbench-tasks.md), moved into the robot base frame.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hiwe.geometry.rotations import mat_to_quat
from hiwe.sim.robot_world import ExitCloser

#: RLBench world -> robot base frame offset (base at RLBench (-0.02, 0, 0.752)).
RLBENCH_BASE = np.array([-0.02, 0.0, 0.752])
CAMERA_NAMES = ("front", "left_shoulder", "right_shoulder", "wrist")
#: Clipping planes, metres: depth at (or within 1 % of) either is invalid.
NEAR, FAR = 0.01, 4.5

# Camera-to-world rotations from RLBench (PyRep convention, pairs with -f intrinsics) and positions in the RLBench
# world. R_opencv = R_pyrep @ diag(-1, -1, 1); R_mujoco = R_pyrep @ diag(-1, 1, -1).
_RLBENCH_CAMERAS = {
    "front": ((1.35, 0.0, 1.58), [[0, -0.4226, -0.9063], [-1, 0, 0], [0, 0.9063, -0.4226]], 40.0),
    "left_shoulder": (
        (-0.175, 0.2, 1.98),
        [[0.1736, 0.8925, 0.4162], [0.9848, -0.1574, -0.0734], [0, 0.4226, -0.9063]],
        40.0,
    ),
    "right_shoulder": (
        (-0.175, -0.2, 1.98),
        [[-0.1736, 0.8925, 0.4162], [0.9848, 0.1574, 0.0734], [0, 0.4226, -0.9063]],
        40.0,
    ),
}
#: Renderers still holding a GL context, closed at exit.
_RENDERERS = ExitCloser()


def _orthonormal(R: np.ndarray) -> np.ndarray:
    u, _, vt = np.linalg.svd(np.asarray(R, dtype=float))
    return u @ vt


def add_rlbench_cameras(spec: mujoco.MjSpec) -> None:
    """Add RLBench's ``front``, ``left_shoulder`` and ``right_shoulder`` cameras to ``spec``'s world body."""
    for name, (pos, R, fov) in _RLBENCH_CAMERAS.items():
        R_mj = _orthonormal(np.asarray(R, dtype=float) @ np.diag([-1.0, 1.0, -1.0]))
        p = np.asarray(pos) - RLBENCH_BASE
        spec.worldbody.add_camera(name=name, pos=p, quat=mat_to_quat(R_mj), fovy=fov)


def fovy_intrinsics(fovy_deg: float, size: int) -> np.ndarray:
    """(3, 3) OpenCV intrinsics of a square ``size`` x ``size`` image with vertical field of view ``fovy_deg``
    (square pixels; principal point at the image centre, (size - 1) / 2)."""
    f = (size / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[f, 0.0, (size - 1) / 2.0], [0.0, f, (size - 1) / 2.0], [0.0, 0.0, 1.0]])


def opencv_extrinsics(cam_xmat: np.ndarray, cam_xpos: np.ndarray) -> np.ndarray:
    """(4, 4) camera-to-world transform, OpenCV axes, of a MuJoCo camera with world rotation ``cam_xmat`` (9,)
    and position ``cam_xpos`` (3,)."""
    T = np.eye(4)
    T[:3, :3] = cam_xmat.reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = cam_xpos
    return T


class OffscreenRenderer:
    """A lazily created square :class:`mujoco.Renderer` (shadows, reflections and sites off).

    Args:
        model: the model rendered.
        size: image width and height, pixels.
    """

    def __init__(self, model: mujoco.MjModel, size: int) -> None:
        self._model, self._size = model, size
        self._renderer: mujoco.Renderer | None = None
        self._vopt = mujoco.MjvOption()
        self._vopt.sitegroup[:] = 0

    def _scene(self, data: mujoco.MjData, camera_id: int) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self._model, self._size, self._size)
            _RENDERERS.add(self)
        r = self._renderer
        r.update_scene(data, camera=camera_id, scene_option=self._vopt)
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return r

    def rgb(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB from camera ``camera_id``."""
        return self._scene(data, camera_id).render().copy()

    def rgbd(self, data: mujoco.MjData, camera_id: int,
             segmentation: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(RGB (H, W, 3) uint8, depth (H, W) float32 metres, raw segmentation (H, W, 2) int32 (object id, object
        type) or None) from camera ``camera_id``."""
        r = self._scene(data, camera_id)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        raw = None
        if segmentation:
            r.enable_segmentation_rendering()
            raw = r.render()
            r.disable_segmentation_rendering()
        return rgb, depth, raw

    def close(self) -> None:
        """Release the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
