"""Online extrinsic refinement against the robot's own body: each camera's pose corrected so that the robot it sees
lies on the robot its model says is there.

The robot knows where its links are (forward kinematics of its measured joint state). A camera whose believed pose
``T_world_camera`` is off by a small rigid error ``E`` (world frame) sees the robot's surface where ``E`` moves it.
:func:`refine_extrinsics` renders the robot's model from the believed pose (its visible surface, world frame),
back-projects the observed depth around that silhouette with the same pose, and estimates ``E`` by trimmed ICP
(point to point, Kabsch): the corrected pose is ``inv(E) @ T_world_camera``. A frame that already agrees with the
model (median residual under ``tolerance``) or that shows too little of the robot is left as it is, and so is a
correction that does not lower the residual or is implausibly large. Reads only the frame's depth, ``K``,
``T_world_camera`` and the robot model posed at the measured joint state: no segmentation, no object pose.

World frame = robot base frame, metres; depth (H, W) metres along the camera's z axis, NaN where missing.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from hiwe.geometry.camera import deproject, transform_points
from hiwe.types import CameraFrame, Observation

#: pairs farther apart than this do not count in a residual, metres
RESIDUAL_GATE = 0.01


@dataclass(frozen=True)
class Refinement:
    """What :func:`refine_frame` did to one camera.

    Attributes:
        applied: the pose was corrected.
        residual_before_m: median distance of the observed robot points to the model's surface, before, metres.
        residual_after_m: the same after the correction (== before when not applied).
        shift_m: how far the correction moves the camera centre, metres; ``turn_deg`` its rotation, degrees.
        points: observed robot points used.
        reason: why it was not applied ("" when it was).
    """

    applied: bool
    residual_before_m: float
    residual_after_m: float
    shift_m: float = 0.0
    turn_deg: float = 0.0
    points: int = 0
    reason: str = ""


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(4, 4) rigid transform T minimising sum |T src_i - dst_i|^2 over (N, 3) pairs."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    U, _, Vt = np.linalg.svd((src - cs).T @ (dst - cd))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, cd - R @ cs
    return T


def trimmed_icp(src: np.ndarray, dst: np.ndarray, normals: np.ndarray, *, start: float = 0.03, end: float = 0.006,
                iterations: int = 12, well_posed: float = 0.02, tree: cKDTree | None = None) -> np.ndarray:
    """(4, 4) rigid transform taking (N, 3) ``src`` onto the surface sampled by (M, 3) ``dst`` with unit ``normals``
    (M, 3): point-to-plane ICP (small-angle linearisation, one 6 x 6 solve per iteration) on nearest-neighbour pairs
    closer than a gate shrinking from ``start`` to ``end`` metres. Directions of the 6 x 6 system whose eigenvalue is
    under ``well_posed`` times the largest are left uncorrected (the surfaces do not constrain them). ``tree``: a
    KD-tree of ``dst`` already built."""
    tree = tree if tree is not None else cKDTree(dst)
    T = np.eye(4)
    for gate in np.geomspace(start, end, iterations):
        moved = transform_points(T, src)
        d, j = tree.query(moved, distance_upper_bound=gate)
        ok = np.isfinite(d)
        if ok.sum() < 30:
            break
        p, q, n = moved[ok], dst[j[ok]], normals[j[ok]]
        c = p.mean(axis=0)  # rotate about the points' centroid (decouples rotation from translation)
        scale = float(np.sqrt(np.mean(np.sum((p - c) ** 2, axis=1)))) or 1.0
        A = np.c_[np.cross(p - c, n) / scale, n]  # (K, 6): d/d(omega * scale, t) of (R p + t - q) . n at identity
        b = -np.einsum("ij,ij->i", p - q, n)
        # Only the motions the surfaces pin down: a plane seen alone fixes height and tilt, not sliding along it.
        lam, V = np.linalg.eigh(A.T @ A)
        keep = lam > well_posed * lam[-1]
        x = V[:, keep] @ ((V[:, keep].T @ (A.T @ b)) / lam[keep])
        w, t = x[:3] / scale, x[3:]
        angle = float(np.linalg.norm(w))
        R = np.eye(3) if angle < 1e-12 else _rodrigues(w / angle, angle)
        step = np.eye(4)
        step[:3, :3], step[:3, 3] = R, c + t - R @ c
        T = step @ T
    return T


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _surface(depth: np.ndarray, K: np.ndarray, T: np.ndarray, jump: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) and unit normals (N, 3) of a rendered depth image's pixels whose four neighbours lie on
    the same surface (depth within ``jump`` metres)."""
    h, w = depth.shape
    v, u = np.mgrid[0:h, 0:w]
    P = deproject(np.c_[u.ravel(), v.ravel()], np.where(np.isfinite(depth), depth, np.nan).ravel(), K, T)
    P = P.reshape(h, w, 3)
    du, dv = P[1:-1, 2:] - P[1:-1, :-2], P[2:, 1:-1] - P[:-2, 1:-1]
    n = np.cross(du, dv)
    z = depth[1:-1, 1:-1]
    ok = np.isfinite(depth[1:-1, 2:]) & np.isfinite(depth[1:-1, :-2]) & np.isfinite(depth[2:, 1:-1]) & \
        np.isfinite(depth[:-2, 1:-1]) & np.isfinite(z)
    with np.errstate(invalid="ignore"):
        ok &= (np.abs(depth[1:-1, 2:] - depth[1:-1, :-2]) < jump) & (np.abs(depth[2:, 1:-1] - depth[:-2, 1:-1]) < jump)
    norm = np.linalg.norm(n, axis=2)
    ok &= norm > 0
    pts, nrm = P[1:-1, 1:-1][ok], n[ok] / norm[ok][:, None]
    return pts, nrm


def _residual(points: np.ndarray, tree: cKDTree, normals: np.ndarray, gate: float) -> float:
    """Median point-to-plane distance of (N, 3) points to their nearest model points within ``gate`` metres."""
    d, j = tree.query(points, distance_upper_bound=gate)
    ok = np.isfinite(d)
    if not ok.any():
        return float("inf")
    return float(np.median(np.abs(np.einsum("ij,ij->i", points[ok] - tree.data[j[ok]], normals[j[ok]]))))


def refine_frame(frame: CameraFrame, robot_depth: np.ndarray, *, tolerance: float = 0.0005, search_px: int = 8,
                 depth_window: float = 0.05, min_points: int = 300, max_shift: float = 0.03, max_turn_deg: float = 3.0,
                 max_points: int = 1500, rng: np.random.Generator | None = None) -> tuple[CameraFrame, Refinement]:
    """One frame's pose refined against the robot's rendered depth from its believed pose.

    Args:
        frame: the camera frame (its ``T_world_camera`` is the believed pose).
        robot_depth: (H, W) depth of the robot model rendered from the believed pose, +inf where it is absent
            (:meth:`hiwe.world.self_filter.RobotSelfFilter.robot_depth`).
        tolerance: a median residual below this (metres) means the pose already agrees: nothing is done.
        search_px: how far (pixels) around the robot's silhouette observed pixels are taken.
        depth_window: observed pixels within this (metres) of the robot's rendered depth range nearby are taken.
        min_points: fewest observed robot points to refine from.
        max_shift, max_turn_deg: largest correction accepted (metres, degrees).
        max_points: points subsampled for the fit.
        rng: subsampling generator (default: seeded 0).

    Returns:
        (the frame, with the corrected pose when applied; what was done).
    """
    rng = rng or np.random.default_rng(0)
    robot = np.asarray(robot_depth, dtype=float)
    present = np.isfinite(robot)
    if present.sum() < min_points:
        return frame, Refinement(False, np.nan, np.nan, reason="the robot is barely in view")
    d = frame.depth
    with np.errstate(invalid="ignore"):
        gap = np.abs(d - robot)[present & np.isfinite(d)]
    gap = gap[gap < depth_window]
    if len(gap) >= min_points and float(np.median(gap)) < tolerance:  # depth already matches the model: done
        return frame, Refinement(False, float(np.median(gap)), float(np.median(gap)), points=len(gap),
                                 reason="already agrees")
    K, T = frame.K, np.asarray(frame.T_world_camera, dtype=float)
    model, normals = _surface(robot, K, T)  # the model's visible surface, world frame (exact), and its normals
    k = 2 * search_px + 1
    lo = ndimage.minimum_filter(np.where(present, robot, np.inf), size=k, mode="nearest")
    hi = ndimage.maximum_filter(np.where(present, robot, -np.inf), size=k, mode="nearest")
    with np.errstate(invalid="ignore"):
        near = np.isfinite(d) & (d >= lo - depth_window) & (d <= hi + depth_window)
    v, u = np.nonzero(near)
    if len(v) < min_points:
        return frame, Refinement(False, np.nan, np.nan, points=int(len(v)), reason="too few robot points seen")
    observed = deproject(np.c_[u, v], d[v, u], K, T)
    if len(observed) > max_points:
        observed = observed[rng.choice(len(observed), max_points, replace=False)]
    return _register(frame, observed, model, normals, tolerance, max_shift, max_turn_deg)


def refine_to_scene(frame: CameraFrame, scene: np.ndarray, normals: np.ndarray, *, tolerance: float = 0.0005,
                    max_shift: float = 0.03, max_turn_deg: float = 3.0, max_points: int = 1500,
                    rng: np.random.Generator | None = None) -> tuple[CameraFrame, Refinement]:
    """A frame that sees too little of the robot (the wrist camera), refined against the surface the other,
    robot-refined cameras see: (N, 3) world ``scene`` points with unit ``normals``. Same tests as
    :func:`refine_frame`."""
    rng = rng or np.random.default_rng(0)
    T = np.asarray(frame.T_world_camera, dtype=float)
    observed, _ = _surface(np.asarray(frame.depth, dtype=float), frame.K, T)
    if len(observed) < 300 or len(scene) < 300:
        return frame, Refinement(False, np.nan, np.nan, points=int(len(observed)), reason="too little overlap")
    if len(observed) > max_points:
        observed = observed[rng.choice(len(observed), max_points, replace=False)]
    return _register(frame, observed, scene, normals, tolerance, max_shift, max_turn_deg)


def _register(frame: CameraFrame, observed: np.ndarray, surface: np.ndarray, normals: np.ndarray, tolerance: float,
              max_shift: float, max_turn_deg: float) -> tuple[CameraFrame, Refinement]:
    """The frame's observed (N, 3) world points fitted to a (M, 3) ``surface`` with ``normals``: left alone when
    their median residual is under ``tolerance``, else ICP and :func:`_accept`."""
    tree = cKDTree(surface)
    before = _residual(observed, tree, normals, RESIDUAL_GATE)
    if before < tolerance:
        return frame, Refinement(False, before, before, points=len(observed), reason="already agrees")
    E = trimmed_icp(observed, surface, normals, tree=tree)
    after = _residual(transform_points(E, observed), tree, normals, RESIDUAL_GATE)
    return _accept(frame, E, before, after, len(observed), max_shift, max_turn_deg)


def _accept(frame: CameraFrame, E: np.ndarray, before: float, after: float, n: int, max_shift: float,
            max_turn_deg: float) -> tuple[CameraFrame, Refinement]:
    """The frame with ``E`` applied to its pose when that lowers the residual and stays plausible."""
    T = np.asarray(frame.T_world_camera, dtype=float)
    T_new = E @ T
    shift = float(np.linalg.norm(T_new[:3, 3] - T[:3, 3]))
    turn = float(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1.0, 1.0))))
    info = dict(residual_before_m=before, residual_after_m=after, shift_m=shift, turn_deg=turn, points=n)
    if not after < 0.8 * before:
        return frame, Refinement(False, **(info | {"residual_after_m": before}), reason="no better")
    if shift > max_shift or turn > max_turn_deg:
        return frame, Refinement(False, **(info | {"residual_after_m": before}), reason="correction too large")
    return replace(frame, T_world_camera=T_new), Refinement(True, **info)


def refine_extrinsics(obs: Observation, self_filter, **options) -> tuple[Observation, dict[str, Refinement]]:
    """Every frame of ``obs`` through :func:`refine_frame`, the robot model posed at ``obs``'s measured joint state
    and finger width (``self_filter``: a :class:`~hiwe.world.self_filter.RobotSelfFilter`, its model and renderer);
    then each frame that sees too little of the robot through :func:`refine_to_scene` against the frames that
    agree with the robot (refined or already right).

    Returns:
        (``obs`` with the corrected poses, camera -> :class:`Refinement`).
    """
    self_filter.robot_model.set_state(obs.joint_positions, obs.finger_width)
    frames, report = {}, {}
    for name, f in obs.cameras.items():
        depth = self_filter.robot_depth(f.K, f.T_world_camera, f.size)
        frames[name], report[name] = refine_frame(f, depth, **options)
    anchored = [n for n, r in report.items() if r.applied or r.reason == "already agrees"]
    loose = [n for n, r in report.items() if n not in anchored and r.reason in ("the robot is barely in view",
                                                                                  "too few robot points seen")]
    if anchored and loose:
        surfaces = [_surface(np.asarray(frames[n].depth, dtype=float), frames[n].K, frames[n].T_world_camera)
                    for n in anchored]
        scene, normals = np.concatenate([p for p, _ in surfaces]), np.concatenate([q for _, q in surfaces])
        if len(scene) > 8000:
            pick = np.random.default_rng(0).choice(len(scene), 8000, replace=False)
            scene, normals = scene[pick], normals[pick]
        for n in loose:
            frames[n], report[n] = refine_to_scene(frames[n], scene, normals)
    return replace(obs, cameras=frames), report
