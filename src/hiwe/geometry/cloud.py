"""Point-cloud operations: multi-camera fusion, voxel downsampling, normals, crops.

A :class:`PointCloud` is a frozen bundle of per-point arrays in the world frame (robot base, metres, z up; see
:mod:`hiwe.types`). Every operation here returns a new cloud and never modifies its input.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from hiwe.geometry.camera import frame_to_points
from hiwe.types import CameraFrame

#: Entity name of the robot in segmentation images (see :class:`hiwe.sim.world.World`).
ROBOT_ENTITY = "robot"


@dataclass(frozen=True)
class PointCloud:
    """Points in the world frame with their colours and, optionally, normals and camera of origin.

    Attributes:
        points: (N, 3) float64 world-frame points, metres.
        colors: (N, 3) uint8 RGB.
        normals: (N, 3) float64 unit surface normals (oriented towards the observing camera), or None.
        camera_index: (N,) int16 index into ``camera_positions`` of the camera each point was seen from, or None.
        camera_positions: (C, 3) float64 world-frame optical centres of the cameras, metres, or None.
        pixel: (N, 2) int (u, v) pixel each point was deprojected from in camera ``camera_index`` (a voxel keeps its
            first point's), or None; provenance, e.g. to look a point up in its image.

    The arrays are made read-only.
    """

    points: np.ndarray
    colors: np.ndarray
    normals: np.ndarray | None = None
    camera_index: np.ndarray | None = None
    camera_positions: np.ndarray | None = None
    pixel: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got {self.points.shape}")
        if self.colors.shape != (n, 3) or self.colors.dtype != np.uint8:
            raise ValueError(f"colors must be ({n}, 3) uint8, got {self.colors.shape} {self.colors.dtype}")
        if self.normals is not None and self.normals.shape != (n, 3):
            raise ValueError(f"normals must be ({n}, 3), got {self.normals.shape}")
        if (self.camera_index is None) != (self.camera_positions is None):
            raise ValueError("camera_index and camera_positions go together")
        if self.camera_index is not None and self.camera_index.shape != (n,):
            raise ValueError(f"camera_index must be ({n},), got {self.camera_index.shape}")
        if self.pixel is not None and (self.pixel.shape != (n, 2) or self.camera_index is None):
            raise ValueError(f"pixel must be ({n}, 2) and goes with camera_index, got {self.pixel.shape}")
        for a in (self.points, self.colors, self.normals, self.camera_index, self.camera_positions, self.pixel):
            if a is not None:
                a.setflags(write=False)

    def __len__(self) -> int:
        return len(self.points)

    @classmethod
    def empty(cls) -> PointCloud:
        """A cloud with no points."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8))

    def select(self, index: np.ndarray) -> PointCloud:
        """The sub-cloud at ``index`` (a boolean (N,) mask or integer indices), all attributes kept."""
        return PointCloud(
            points=self.points[index],
            colors=self.colors[index],
            normals=None if self.normals is None else self.normals[index],
            camera_index=None if self.camera_index is None else self.camera_index[index],
            camera_positions=self.camera_positions,
            pixel=None if self.pixel is None else self.pixel[index],
        )

    def with_normals(self, normals: np.ndarray) -> PointCloud:
        """The same cloud with (N, 3) ``normals``."""
        return replace(self, normals=np.asarray(normals, dtype=float))

    def center(self) -> np.ndarray:
        """(3,) centre of the points' axis-aligned bounding box, metres (ValueError when empty)."""
        if len(self) == 0:
            raise ValueError("an empty cloud has no centre")
        return (self.points.min(axis=0) + self.points.max(axis=0)) / 2.0


def voxel_downsample(cloud: PointCloud, voxel: float) -> PointCloud:
    """One point per occupied ``voxel``-sized cube (metres): the mean position and colour of its points.

    Normals (when present) are averaged and renormalised; a voxel keeps the camera of its first point.
    """
    if voxel <= 0 or len(cloud) == 0:
        return cloud
    cells = np.floor(cloud.points / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    dims = cells.max(axis=0) + 1
    key = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    m = len(counts)

    def mean(values: np.ndarray) -> np.ndarray:
        out = np.empty((m, values.shape[1]))
        for c in range(values.shape[1]):
            out[:, c] = np.bincount(inverse, weights=values[:, c], minlength=m)
        return out / counts[:, None]

    normals = None
    if cloud.normals is not None:
        s = mean(cloud.normals)
        normals = s / np.maximum(np.linalg.norm(s, axis=1, keepdims=True), 1e-12)
    return PointCloud(
        points=mean(cloud.points),
        colors=np.clip(np.rint(mean(cloud.colors.astype(float))), 0, 255).astype(np.uint8),
        normals=normals,
        camera_index=None if cloud.camera_index is None else cloud.camera_index[first],
        camera_positions=cloud.camera_positions,
        pixel=None if cloud.pixel is None else cloud.pixel[first],
    )


def fuse_frames(
    frames: Iterable[CameraFrame],
    *,
    stride: int = 1,
    voxel: float = 0.004,
    exclude_robot: bool = True,
    exclude: Iterable[str] = (),
    keep: Mapping[str, np.ndarray] | None = None,
) -> PointCloud:
    """Fuse RGB-D frames into one world-frame cloud.

    Every valid-depth pixel (every ``stride``-th in u and v) is deprojected with the frame's intrinsics and
    extrinsics; the pixels segmented as the robot (entity ``"robot"``) are dropped when ``exclude_robot`` and the
    frame has a segmentation (an unsegmented frame keeps them); then the union is voxel-downsampled.

    Args:
        frames: camera frames (any number, any sizes).
        stride: pixel stride, >= 1.
        voxel: voxel edge for downsampling, metres (0 = keep every point).
        exclude_robot: drop robot pixels using the segmentation.
        exclude: further entity names to drop (e.g. an object already in the hand).
        keep: camera name -> (H, W) bool mask of the pixels to keep (e.g. not the robot's, from
            :class:`hiwe.world.self_filter.RobotSelfFilter`); a frame without an entry keeps every pixel.

    Returns:
        The fused cloud, with ``camera_index`` / ``camera_positions`` set (one position per frame, in order) and
        ``pixel`` (each point's (u, v) in its frame).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    drop = set(exclude) | ({ROBOT_ENTITY} if exclude_robot else set())
    pts, cols, cam_idx, cam_pos, pix = [], [], [], [], []
    for i, frame in enumerate(frames):
        p, c, uv = frame_to_points(frame, stride=stride)
        if keep is not None and frame.name in keep:
            kept = np.asarray(keep[frame.name], dtype=bool)[uv[:, 1], uv[:, 0]]
            p, c, uv = p[kept], c[kept], uv[kept]
        if drop and frame.segmentation is not None:
            ids = [k for k, name in frame.id_to_name.items() if name in drop]
            if ids:
                kept = ~np.isin(frame.segmentation[uv[:, 1], uv[:, 0]], ids)
                p, c, uv = p[kept], c[kept], uv[kept]
        pts.append(p)
        pix.append(uv)
        cols.append(c)
        cam_idx.append(np.full(len(p), i, dtype=np.int16))
        cam_pos.append(np.asarray(frame.T_world_camera, dtype=float)[:3, 3])
    if not pts:
        return PointCloud.empty()
    cloud = PointCloud(
        points=np.concatenate(pts),
        colors=np.concatenate(cols).astype(np.uint8),
        camera_index=np.concatenate(cam_idx),
        camera_positions=np.array(cam_pos, dtype=float).reshape(-1, 3),
        pixel=np.concatenate(pix).astype(np.int32),
    )
    return voxel_downsample(cloud, voxel)


def estimate_normals(cloud: PointCloud, k: int = 16) -> PointCloud:
    """Unit normals by PCA of each point's ``k`` nearest neighbours (the least-variance direction).

    Orientation: towards the camera each point was seen from when the cloud records it, else outward from the
    cloud's centroid. A cloud with fewer than 3 points gets normals along +z.

    Returns:
        The same cloud with ``normals`` (N, 3) set.
    """
    n = len(cloud)
    if n < 3:
        return cloud.with_normals(np.tile([0.0, 0.0, 1.0], (n, 1)))
    p = cloud.points
    k = int(min(max(k, 3), n))
    _, idx = cKDTree(p).query(p, k=k)
    nb = p[idx]  # (N, k, 3)
    nb = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    normals = vecs[:, :, 0]
    if cloud.camera_index is not None:
        view = cloud.camera_positions[cloud.camera_index] - p
    else:
        view = p - p.mean(axis=0)
    flip = np.einsum("ij,ij->i", normals, view) < 0
    normals[flip] *= -1.0
    return cloud.with_normals(normals)


def box_mask(points: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """(N,) bool: which of the (N, 3) points lie in the axis-aligned box [low, high] (borders included)."""
    low = np.asarray(low, dtype=float)
    high = np.asarray(high, dtype=float)
    return np.all((points >= low) & (points <= high), axis=1)


def crop_box(cloud: PointCloud, low: np.ndarray, high: np.ndarray) -> PointCloud:
    """The points inside the world-frame axis-aligned box [low, high] ((3,) each, metres)."""
    return cloud.select(box_mask(cloud.points, low, high))


def crop_around(cloud: PointCloud, points: np.ndarray, margin: float) -> PointCloud:
    """The points within ``margin`` (metres, per axis) of the bounding box of the (M, 3) reference ``points``.

    The region is the reference points' axis-aligned bounding box grown by ``margin`` on every side, so a
    handful of points on an object's visible surface selects the object's neighbourhood.
    """
    ref = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(ref) == 0:
        return cloud.select(np.zeros(len(cloud), dtype=bool))
    return crop_box(cloud, ref.min(axis=0) - margin, ref.max(axis=0) + margin)
