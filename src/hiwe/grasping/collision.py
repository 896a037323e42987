"""HGM's collision check: the Panda hand as a few boxes in the gripper frame, tested against the scene cloud.

Gripper frame (see :mod:`hiwe.types`): x = finger-closing axis, z = approach, origin = TCP (midway between the
fingertip pads). The box dimensions are read off robosuite's Panda gripper collision meshes (``panda_gripper.xml``,
hand frame 0.0934 m behind the TCP), rounded outward:

- two fingers, at +-x: from the contact (``width / 2`` plus a tolerance) out to the fully open finger's outer face,
  so a box covers both the finger and the volume it sweeps while closing; 21 mm wide along y; the tip part
  (z in [-0.030, 0.0135], 14.5 mm thick when open) and the thicker root (z in [-0.042, -0.030], 27 mm);
- the hand: 0.201 m along x, 39 mm along y for z in [-0.080, -0.027], 64 mm for z in [-0.125, -0.080];
- the wrist (link 7 and flange): 0.18 m x 90 mm for z in [-0.165, -0.125].

A candidate collides when any scene point lies in any box. Points between the fingers (|x| < width / 2) are the
grasped object and never count.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass(frozen=True)
class GripperModel:
    """Box model of the Panda hand (all lengths in metres, gripper frame).

    Attributes:
        open_width: finger opening while approaching (the Panda opens to 0.08).
        contact_tolerance: how far beyond a contact the finger's swept volume starts (surface noise, voxel size).
        margin: inflation of every box except the fingers' inner faces.
        hand_boxes: fixed boxes (hand, wrist) as ((x_lo, y_lo, z_lo), (x_hi, y_hi, z_hi)).
    """

    open_width: float = 0.08
    contact_tolerance: float = 0.004
    margin: float = 0.002
    finger_half_width: float = 0.0105
    finger_tip: float = 0.0135
    finger_tip_thickness: float = 0.0145
    finger_root_z: float = -0.030
    finger_root_thickness: float = 0.027
    finger_base_z: float = -0.042
    hand_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (
        ((-0.1005, -0.0195, -0.080), (0.1005, 0.0195, -0.027)),
        ((-0.104, -0.032, -0.125), (0.104, 0.032, -0.080)),
        ((-0.090, -0.045, -0.165), (0.090, 0.045, -0.125)),
    )

    @property
    def n_boxes(self) -> int:
        """Boxes per pose (four finger parts plus the hand boxes)."""
        return 4 + len(self.hand_boxes)

    def boxes(self, widths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Box corners for grasps of the given (P,) widths.

        Returns:
            low, high: (P, B, 3) corners in the gripper frame, metres.
        """
        w = np.asarray(widths, dtype=float).reshape(-1)
        p = len(w)
        m = self.margin
        inner = w / 2.0 + self.contact_tolerance
        half_open = self.open_width / 2.0
        low = np.empty((p, self.n_boxes, 3))
        high = np.empty((p, self.n_boxes, 3))
        fy = self.finger_half_width + m
        parts = (
            (self.finger_root_z, self.finger_tip + m, self.finger_tip_thickness),
            (self.finger_base_z - m, self.finger_root_z, self.finger_root_thickness),
        )
        b = 0
        for z_lo, z_hi, thick in parts:
            outer = np.maximum(half_open, inner) + thick + m
            for sign in (1.0, -1.0):
                xs = np.stack([sign * inner, sign * outer], axis=1)
                low[:, b, 0], high[:, b, 0] = xs.min(axis=1), xs.max(axis=1)
                low[:, b, 1:] = (-fy, z_lo)
                high[:, b, 1:] = (fy, z_hi)
                b += 1
        for lo, hi in self.hand_boxes:
            low[:, b] = np.asarray(lo) - m
            high[:, b] = np.asarray(hi) + m
            b += 1
        return low, high

    def reach(self) -> float:
        """Radius about the TCP enclosing every box at full opening, metres."""
        low, high = self.boxes(np.zeros(1))
        corners = np.maximum(np.abs(low[0]), np.abs(high[0]))
        return float(np.linalg.norm(corners, axis=1).max())


def split_boxes(low: np.ndarray, high: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Split (P, B, 3) boxes into grids of sub-boxes whose edges are <= ``max_edge`` (for every pose).

    The grid of box b is the same for every pose (sized by its largest extent over the poses), so the result is
    (P, B', 3) with B' >= B.
    """
    extent = (high - low).max(axis=0)  # (B, 3)
    counts = np.maximum(np.ceil(extent / max_edge - 1e-9).astype(int), 1)
    out_lo, out_hi = [], []
    for b, n in enumerate(counts):
        grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), axis=-1).reshape(-1, 3)
        f_lo, f_hi = grid / n, (grid + 1) / n  # (G, 3) fractions
        size = (high[:, b] - low[:, b])[:, None, :]
        out_lo.append(low[:, b][:, None, :] + f_lo[None] * size)
        out_hi.append(low[:, b][:, None, :] + f_hi[None] * size)
    return np.concatenate(out_lo, axis=1), np.concatenate(out_hi, axis=1)


def _hits(
    tree: cKDTree, pts: np.ndarray, poses: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """(P,) bool: some point of ``pts`` (indexed by ``tree``) lies in some (P, B, 3) box of each pose."""
    n_b = low.shape[1]
    R, t = poses[:, :3, :3], poses[:, :3, 3]
    radius = np.linalg.norm(high - low, axis=2).ravel() / 2.0
    c_world = np.einsum("pij,pbj->pbi", R, (low + high) / 2.0) + t[:, None, :]
    found = tree.query_ball_point(c_world.reshape(-1, 3), radius, return_sorted=False, workers=-1)
    counts = np.fromiter(map(len, found), dtype=np.int64, count=len(found))
    hits = np.zeros(len(poses), dtype=bool)
    if counts.sum() == 0:
        return hits
    idx = np.fromiter(itertools.chain.from_iterable(found), dtype=np.int64, count=int(counts.sum()))
    sphere = np.repeat(np.arange(len(found)), counts)
    pose, box = sphere // n_b, sphere % n_b
    local = np.einsum("kj,kji->ki", pts[idx] - t[pose], R[pose])  # R^T (p - t)
    inside = np.all((local >= low[pose, box]) & (local <= high[pose, box]), axis=1)
    hits[np.unique(pose[inside])] = True
    return hits


def collision_free(
    poses: np.ndarray,
    widths: np.ndarray,
    scene_points: np.ndarray,
    model: GripperModel | None = None,
    *,
    max_edge: float = 0.06,
) -> np.ndarray:
    """Which grasps keep every scene point out of the gripper's boxes.

    Each box (split into pieces with edges <= ``max_edge``) is culled with a k-d tree ball query around its
    bounding sphere, then the points found are tested exactly in the gripper frame. The fingers are tested first
    and the hand only for the poses whose fingers are free.

    Args:
        poses: (P, 4, 4) world-frame TCP poses (columns closing, z x closing, approach).
        widths: (P,) contact-to-contact widths, metres.
        scene_points: (N, 3) world-frame points of the whole scene (table, neighbours, the object), metres.
        model: the gripper model (default :class:`GripperModel`).
        max_edge: longest edge of a culling piece, metres.

    Returns:
        (P,) bool, True where the grasp is collision-free.
    """
    model = model or GripperModel()
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    widths = np.asarray(widths, dtype=float).reshape(-1)
    pts = np.asarray(scene_points, dtype=float).reshape(-1, 3)
    n_poses = len(poses)
    free = np.ones(n_poses, dtype=bool)
    if n_poses == 0 or len(pts) == 0:
        return free
    t = poses[:, :3, 3]
    reach = model.reach()
    pts = pts[np.all((pts >= t.min(axis=0) - reach) & (pts <= t.max(axis=0) + reach), axis=1)]
    if len(pts) == 0:
        return free
    tree = cKDTree(pts)
    low, high = model.boxes(widths)  # (P, B, 3): the four finger boxes first
    for group in (slice(0, 4), slice(4, None)):
        todo = np.flatnonzero(free)
        if len(todo) == 0:
            break
        g_lo, g_hi = split_boxes(low[todo, group], high[todo, group], max_edge)
        free[todo[_hits(tree, pts, poses[todo], g_lo, g_hi)]] = False
    return free
