"""The keyframe policy's input: the cameras' RGB-D fused into one coloured cloud in the world frame, rendered into
three orthographic virtual views of a workspace cube (RVT's design, written here from its paper).

The cube (:data:`SCENE_CENTER`, :data:`SCENE_HALF`: robot base frame, metres) is seen from above (view 0: image u
along world +y, v along world +x, looking down -z), from the front (view 1: u along +y, v along -z, looking
along +x) and from the side (view 2: u along +x, v along -z, looking along +y). Each view is ``R`` x ``R`` pixels;
per pixel the nearest point's colour (3, in [0, 1]), its depth from the view's near face (1, in [0, 1]; 1 where
empty) and occupancy (1); plus two channels of the pixel's own (u, v) in [-1, 1]. A 3D point projects into each
view by :func:`project` and a 3D position is recovered from three view points by :func:`lift`.

Augmentation (:func:`augment`): one random rigid motion of the whole scene per sample, a translation within
+-``translate`` metres per axis and a rotation about the vertical through the cube's centre within
+-``yaw_deg``, applied to the cloud and the targets alike (RVT's SE(3) augmentation).

The cube must hold every position a policy predicts: a heatmap cannot point outside its image, and a target
outside the cube is learnt as the cube's edge. It spans x -0.10..0.90, y -0.50..0.50, z -0.15..0.85 m: the Panda's
home TCP (0.549, 0, 0.712) and the tasks' keyframes with the augmentation's 0.1 m to spare (format-1 policies used
a cube 0.45 m in half-size centred at z 0.25, whose top face, z 0.70, lay under the home TCP: the keyframes that
close the gripper at home were learnt 2 cm lower and further out, where IK found no solution).
"""

from __future__ import annotations

import numpy as np

from hiwe.geometry.camera import deproject
from hiwe.geometry.rotations import rot_about

#: workspace cube, robot base frame, metres
SCENE_CENTER = np.array([0.40, 0.0, 0.35])
SCENE_HALF = 0.50
#: (u axis, v axis, view axis) per view: indices into xyz and signs
_AXES = (((1, 1.0), (0, 1.0), (2, -1.0)),   # top: u = +y, v = +x, looking down
         ((1, 1.0), (2, -1.0), (0, 1.0)),   # front: u = +y, v = -z, looking along +x
         ((0, 1.0), (2, -1.0), (1, 1.0)))   # side: u = +x, v = -z, looking along +y
CHANNELS = 7


def cloud_from_frames(rgb: list[np.ndarray], depth: list[np.ndarray], K: list[np.ndarray],
                      T_world_camera: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) world points and (N, 3) uint8 colours of every valid pixel of the cameras' frames."""
    pts, cols = [], []
    for im, d, k, T in zip(rgb, depth, K, T_world_camera):
        h, w = d.shape
        vv, uu = np.mgrid[0:h, 0:w]
        ok = np.isfinite(d)
        pts.append(deproject(np.stack([uu[ok], vv[ok]], axis=1), d[ok], k, T))
        cols.append(im[ok])
    return np.concatenate(pts), np.concatenate(cols)


def _norm(points: np.ndarray) -> np.ndarray:
    """World points -> cube coordinates in [-1, 1]."""
    return (np.asarray(points, float) - SCENE_CENTER) / SCENE_HALF


def inside(points: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(N,) whether each of the (N, 3) world points lies inside the cube, ``margin`` metres from its faces."""
    return np.all(np.abs(np.asarray(points, float) - SCENE_CENTER) < SCENE_HALF - margin, axis=-1)


def project(points: np.ndarray, res: int) -> np.ndarray:
    """(N, 3) world points -> (3, N, 2) continuous pixel coordinates (u, v) in each view (pixel centres at
    integers; inside the image for points inside the cube)."""
    p = _norm(points)
    out = np.empty((3, len(p), 2))
    for v, ((iu, su), (iv, sv), _) in enumerate(_AXES):
        out[v, :, 0] = (su * p[:, iu] + 1) / 2 * res - 0.5
        out[v, :, 1] = (sv * p[:, iv] + 1) / 2 * res - 0.5
    return out


def lift(uv: np.ndarray, res: int) -> np.ndarray:
    """(3, 2) pixel coordinates of one point in the three views -> (3,) world point: each coordinate is the mean of
    the two views that see it (x: top and side, y: top and front, z: front and side)."""
    acc, n = np.zeros(3), np.zeros(3)
    for v, ((iu, su), (iv, sv), _) in enumerate(_AXES):
        for axis, sign, pix in ((iu, su, uv[v, 0]), (iv, sv, uv[v, 1])):
            acc[axis] += sign * ((pix + 0.5) / res * 2 - 1)
            n[axis] += 1
    return acc / n * SCENE_HALF + SCENE_CENTER


def render_views(points: np.ndarray, colors: np.ndarray, res: int) -> np.ndarray:
    """(3, CHANNELS, res, res) float32 orthographic views of a coloured cloud (points outside the cube dropped)."""
    p = _norm(points)
    inside = np.all(np.abs(p) < 1.0, axis=1)
    p, c = p[inside], np.asarray(colors)[inside].astype(np.float32) / 255.0
    out = np.zeros((3, CHANNELS, res, res), np.float32)
    grid = (np.arange(res) + 0.5) / res * 2 - 1
    for v, ((iu, su), (iv, sv), (iw, sw)) in enumerate(_AXES):
        u = np.clip(((su * p[:, iu] + 1) / 2 * res).astype(int), 0, res - 1)
        w = np.clip(((sv * p[:, iv] + 1) / 2 * res).astype(int), 0, res - 1)
        depth = (1 + sw * p[:, iw]) / 2  # 0 at the face the view looks from, 1 at the far face
        cell = w * res + u
        order = np.lexsort((depth, cell))  # per cell, the nearest point first
        first = order[np.r_[True, cell[order][1:] != cell[order][:-1]]]
        img = out[v]
        ww, uu = w[first], u[first]
        img[3] = 1.0  # depth: 1 where empty
        img[0:3, ww, uu] = c[first].T
        img[3, ww, uu] = depth[first]
        img[4, ww, uu] = 1.0  # occupancy
        img[5] = grid[None, :]  # the pixel's u
        img[6] = grid[:, None]  # the pixel's v
    return out


def augment(points: np.ndarray, targets: np.ndarray, rotations: np.ndarray, rng: np.random.Generator, *,
            translate: float = 0.1, yaw_deg: float = 45.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One random rigid motion (vertical-axis rotation about the cube's centre, then a translation) applied to
    the cloud ``points`` (N, 3), the target positions ``targets`` (M, 3) and rotations ``rotations`` (M, 3, 3)."""
    R = rot_about(np.array([0.0, 0.0, 1.0]), np.deg2rad(rng.uniform(-yaw_deg, yaw_deg)))
    t = rng.uniform(-translate, translate, 3)

    def move(x: np.ndarray) -> np.ndarray:
        return (x - SCENE_CENTER) @ R.T + SCENE_CENTER + t

    return move(points), move(targets), R @ rotations


def augment_inside(points: np.ndarray, targets: np.ndarray, rotations: np.ndarray, rng: np.random.Generator, *,
                   translate: float = 0.1, yaw_deg: float = 45.0,
                   tries: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`augment`, redrawn until every moved target stays inside the cube (half a voxel of 64 from its faces);
    after ``tries`` draws that all leave it, the sample unmoved."""
    for _ in range(tries):
        p, t, r = augment(points, targets, rotations, rng, translate=translate, yaw_deg=yaw_deg)
        if np.all(inside(t, SCENE_HALF / 64)):
            return p, t, r
    return points, targets, rotations
