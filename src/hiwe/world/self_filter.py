"""Robot self-filter: which pixels of each RGB-D frame show the robot, from the robot's own model alone.

The robot knows its body. :class:`RobotSelfFilter` poses the robot-only model (:class:`~hiwe.world.robot_model.
RobotModel`) at the observation's measured joint state and finger width, renders its depth from a virtual camera
placed at each frame's calibrated pose (``T_world_camera``, OpenCV axes) with that frame's intrinsics ``K``, and
marks the observed pixels whose depth agrees with the robot's surface. No segmentation image, object pose or contact
is read: only ``rgb``/``depth`` sizes and values, ``K``, ``T_world_camera``, ``joint_positions`` and
``finger_width``.

The virtual camera is set on the OpenGL camera of the scene (position, forward and up vectors, and a frustum from
``K``, so any principal point and fx != fy render exactly), so the robot model needs no camera of its own and the
wrist camera, which moves with the hand, is rendered from where the frame says it was.
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np
from scipy import ndimage

from hiwe.geometry.cloud import PointCloud, fuse_frames
from hiwe.sim.cameras import _RENDERERS
from hiwe.types import CameraFrame, Observation
from hiwe.world.robot_model import RobotModel


def robot_depth_camera(scene: mujoco.MjvScene, K: np.ndarray, T_world_camera: np.ndarray, size: tuple[int, int],
                       near: float, far: float) -> None:
    """Point ``scene``'s OpenGL cameras along an OpenCV camera.

    Args:
        scene: a scene after ``mjv_updateScene`` (both of its GL cameras are overwritten).
        K: (3, 3) OpenCV intrinsics, pixels (pixel centres at integer (u, v)).
        T_world_camera: (4, 4) camera-to-world transform, OpenCV axes (x right, y down, z forward), metres.
        size: (width, height) of the image, pixels.
        near, far: clipping distances, metres (must be the model's ``znear * extent`` and ``zfar * extent``, which
            the renderer uses to linearise depth).
    """
    w, h = size
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R, p = np.asarray(T_world_camera[:3, :3], dtype=float), np.asarray(T_world_camera[:3, 3], dtype=float)
    # The viewport's edges lie half a pixel beyond the outer pixel centres; OpenGL's y is OpenCV's -y.
    left, right = near * (-0.5 - cx) / fx, near * (w - 0.5 - cx) / fx
    top, bottom = near * (cy + 0.5) / fy, -near * (h - 0.5 - cy) / fy
    for cam in scene.camera:
        cam.pos[:] = p
        cam.forward[:] = R[:, 2]
        cam.up[:] = -R[:, 1]
        cam.frustum_center = (left + right) / 2.0
        cam.frustum_width = (right - left) / 2.0
        cam.frustum_top, cam.frustum_bottom = top, bottom
        cam.frustum_near, cam.frustum_far = near, far
        cam.orthographic = 0


class RobotSelfFilter:
    """Masks of the robot's pixels in each frame of an observation, from the robot's own model.

    A pixel is the robot's when its observed depth lies within ``depth_tol`` of the robot's rendered depth range
    in the (2 ``dilate_px`` + 1)-pixel square around it: the robot's silhouette grown by ``dilate_px`` pixels
    (calibration and finger-width error at the edges), but never something in front of the robot (a held object,
    an occluder nearer than the robot's surface by more than ``depth_tol``) nor the background behind it.

    Args:
        robot_model: the robot's model (a new :class:`RobotModel` when None). :meth:`masks` poses it at each
            observation's joint state.
        depth_tol: depth agreement tolerance, metres (> 0).
        dilate_px: silhouette growth, pixels (>= 0).

    The filter holds one offscreen renderer per image size; :meth:`close` releases them (also a context manager).
    """

    def __init__(self, robot_model: RobotModel | None = None, *, depth_tol: float = 0.01, dilate_px: int = 2) -> None:
        if not depth_tol > 0:
            raise ValueError(f"depth_tol must be > 0 metres, got {depth_tol}")
        if int(dilate_px) != dilate_px or dilate_px < 0:
            raise ValueError(f"dilate_px must be an integer >= 0, got {dilate_px}")
        self.robot_model = robot_model if robot_model is not None else RobotModel()
        self.depth_tol = float(depth_tol)
        self.dilate_px = int(dilate_px)
        m = self.robot_model.model
        self._near = float(m.vis.map.znear * m.stat.extent)
        self._far = float(m.vis.map.zfar * m.stat.extent)
        self._vopt = mujoco.MjvOption()
        self._vopt.sitegroup[:] = 0
        groups = np.flatnonzero(self._vopt.geomgroup)
        self._drawn = np.flatnonzero(np.isin(m.geom_group, groups) & (m.geom_rgba[:, 3] > 0))
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._cache: dict[tuple, np.ndarray] = {}  # (K, T, size) -> depth, for the robot posed as _cache_pose
        self._cache_pose = b""

    # --- rendering ----------------------------------------------------------------------------------------
    def _renderer(self, size: tuple[int, int]) -> mujoco.Renderer:
        r = self._renderers.get(size)
        if r is None:
            vis = self.robot_model.model.vis.global_
            vis.offwidth, vis.offheight = max(vis.offwidth, size[0]), max(vis.offheight, size[1])
            r = mujoco.Renderer(self.robot_model.model, height=size[1], width=size[0])
            r.enable_depth_rendering()
            self._renderers[size] = r
            _RENDERERS.add(self)  # closed at exit like the simulator's renderers (GL contexts)
        return r

    def _in_view(self, K: np.ndarray, T_world_camera: np.ndarray, size: tuple[int, int]) -> bool:
        """Whether any drawn robot geom's bounding sphere meets the camera's view frustum (a frame the robot is not
        in is not rendered)."""
        m, d = self.robot_model.model, self.robot_model.data
        T = np.asarray(T_world_camera, dtype=float)
        c = (d.geom_xpos[self._drawn] - T[:3, 3]) @ T[:3, :3]  # (G, 3) sphere centres, camera frame
        rad = m.geom_rbound[self._drawn]
        (w, h), (fx, fy, cx, cy) = size, (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        ok = c[:, 2] > self._near - rad
        # Side planes through the optical centre: x = a z with a the slope of each image edge (and so for y).
        for axis, f, cc, n in ((0, fx, cx, w), (1, fy, cy, h)):
            lo, hi = (-0.5 - cc) / f, (n - 0.5 - cc) / f
            ok &= (c[:, axis] - lo * c[:, 2]) / np.hypot(1.0, lo) >= -rad
            ok &= (hi * c[:, 2] - c[:, axis]) / np.hypot(1.0, hi) >= -rad
        return bool(ok.any())

    def robot_depth(self, K: np.ndarray, T_world_camera: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """(H, W) float64 depth (metres along the camera's z axis) of the robot as posed now, seen by an OpenCV
        camera with intrinsics ``K`` (3, 3) at ``T_world_camera`` (4, 4, camera-to-world) and image ``size``
        (width, height); +inf where the robot is not in view."""
        pose = self.robot_model.data.qpos.tobytes()
        if self._cache_pose != pose:  # the robot moved: earlier renders are stale
            self._cache, self._cache_pose = {}, pose
        key = (np.asarray(K, dtype=float).tobytes(), np.asarray(T_world_camera, dtype=float).tobytes(), tuple(size))
        if key not in self._cache:  # the same view of the same pose is rendered once
            self._cache[key] = self._render_depth(K, T_world_camera, size)
        return self._cache[key].copy()

    def _render_depth(self, K: np.ndarray, T_world_camera: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        if not self._in_view(K, T_world_camera, size):
            return np.full((size[1], size[0]), np.inf)
        r = self._renderer(size)
        r.update_scene(self.robot_model.data, camera=-1, scene_option=self._vopt)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_SKYBOX):
            r.scene.flags[flag] = False
        robot_depth_camera(r.scene, K, T_world_camera, size, self._near, self._far)
        depth = r.render().astype(np.float64)
        depth[(depth <= self._near * 1.01) | (depth >= self._far * 0.99)] = np.inf
        return depth

    def frame_mask(self, frame: CameraFrame) -> np.ndarray:
        """(H, W) bool, True where ``frame`` shows the robot as the model is posed now (see :meth:`masks`)."""
        robot = self.robot_depth(frame.K, frame.T_world_camera, frame.size)
        k = 2 * self.dilate_px + 1
        lo = ndimage.minimum_filter(robot, size=k, mode="nearest")
        hi = ndimage.maximum_filter(np.where(np.isfinite(robot), robot, -np.inf), size=k, mode="nearest")
        d = frame.depth
        with np.errstate(invalid="ignore"):
            return (d >= lo - self.depth_tol) & (d <= hi + self.depth_tol)  # NaN depth compares False

    def masks(self, obs: Observation) -> dict[str, np.ndarray]:
        """Robot masks of every frame of ``obs``: camera name -> (H, W) bool, True = the robot.

        Poses the robot model at ``obs.joint_positions`` (7,) radians and ``obs.finger_width`` metres (the fingers
        stay where they are when it is None)."""
        self.robot_model.set_state(obs.joint_positions, obs.finger_width)
        return {name: self.frame_mask(frame) for name, frame in obs.cameras.items()}

    def close(self) -> None:
        """Release the renderers' GL contexts (the filter renders again on demand)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
        _RENDERERS.discard(self)

    def __enter__(self) -> RobotSelfFilter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def filter_cloud(frames: Mapping[str, CameraFrame], masks: Mapping[str, np.ndarray], *, stride: int = 1,
                 voxel: float = 0.004) -> PointCloud:
    """The fused world-frame cloud of ``frames`` (camera name -> frame) without the pixels ``masks`` marks as the
    robot (camera name -> (H, W) bool, True = robot; a frame without a mask keeps all its pixels).

    ``stride`` (pixels) and ``voxel`` (metres) are :func:`hiwe.geometry.cloud.fuse_frames`'; no segmentation is
    read. Returns the cloud with ``camera_index`` in the order of ``frames``."""
    keep = {name: ~np.asarray(m, dtype=bool) for name, m in masks.items()}
    return fuse_frames(frames.values(), stride=stride, voxel=voxel, exclude_robot=False, keep=keep)
