"""Spheres covering the robot's collision geoms, fitted once from its own model (no scene involved).

Each collision geom of :class:`~hiwe.world.robot_model.RobotModel` (a mesh, a box or another primitive) is sampled
on its surface; the samples are cut into slabs along the geom's principal axis (slab length a fraction of the
geom's thickness) and, for flat geoms, into cells across its middle axis; each cell gets the sphere centred in it
that reaches its farthest sample. Every surface sample is therefore inside some sphere. The same fit keeps each
geom's convex-hull vertices, with which the robot is checked exactly against a plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.spatial import ConvexHull, Delaunay, cKDTree

from hiwe.world.robot_model import RobotModel


@dataclass(frozen=True)
class RobotSpheres:
    """Spheres, surface points and hull vertices of the robot's movable collision geoms, in each geom's frame.

    Attributes:
        geom: (S,) geom id of each sphere; ``centres`` (S, 3) in the geom frame, metres; ``radii`` (S,) metres.
        gripper: (S,) True for spheres on the hand or the fingers (which may touch an object being grasped).
        points: (P, 3) surface points (about ``surface_step`` apart) in their geom's frame, grouped by sphere:
            sphere ``i`` contains ``points[starts[i]:starts[i + 1]]``; ``point_geom`` (P,) their geom ids.
        surface_step: spacing of ``points``, metres (every surface point lies within ``surface_step * sqrt(3) / 2``
            of one of them).
        vert_geom: (V,) geom id of each hull vertex; ``verts`` (V, 3) in the geom frame, metres.
    """

    geom: np.ndarray
    centres: np.ndarray
    radii: np.ndarray
    gripper: np.ndarray
    points: np.ndarray
    point_geom: np.ndarray
    starts: np.ndarray
    surface_step: float
    vert_geom: np.ndarray
    verts: np.ndarray

    def centres_world(self, data: mujoco.MjData) -> np.ndarray:
        """(S, 3) sphere centres in the world frame after ``mj_kinematics`` on ``data`` (of the robot model the
        spheres were fitted to), metres."""
        return _to_world(data, self.geom, self.centres)

    def verts_world(self, data: mujoco.MjData) -> np.ndarray:
        """(V, 3) hull vertices in the world frame (as :meth:`centres_world`), metres."""
        return _to_world(data, self.vert_geom, self.verts)

    def vert_heights(self, data: mujoco.MjData, a: np.ndarray, b: float) -> np.ndarray:
        """(V,) ``verts_world(data) @ a + b`` (heights above the plane ``p @ a + b``), computed per geom."""
        g = self.hull_geoms
        u = np.einsum("gji,j->gi", data.geom_xmat[g].reshape(-1, 3, 3), a)  # a in each geom's frame
        h0 = data.geom_xpos[g] @ a + b
        return h0[self.vert_slot] + np.einsum("ij,ij->i", self.verts, u[self.vert_slot])

    @cached_property
    def hull_geoms(self) -> np.ndarray:
        """The geoms with hull vertices, in order; ``vert_slot`` (V,) each vertex's position in it."""
        return np.unique(self.vert_geom)

    @cached_property
    def vert_starts(self) -> np.ndarray:
        """(G,) index of each hull geom's first vertex (vertices are stored geom by geom)."""
        return np.searchsorted(self.vert_slot, np.arange(len(self.hull_geoms)))

    @cached_property
    def hull_radius(self) -> np.ndarray:
        """(G,) largest distance of a hull geom's vertices from its frame origin, metres."""
        return np.maximum.reduceat(np.linalg.norm(self.verts, axis=1), self.vert_starts)

    @cached_property
    def vert_slot(self) -> np.ndarray:
        """(V,) index of each vertex's geom in :attr:`hull_geoms`."""
        return np.searchsorted(self.hull_geoms, self.vert_geom)

    def sphere_points(self, data: mujoco.MjData, spheres: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame surface points inside the spheres ``spheres`` (indices), and their indices in ``points``."""
        idx = np.concatenate([np.arange(self.starts[i], self.starts[i + 1]) for i in spheres])
        return _to_world(data, self.point_geom[idx], self.points[idx]), idx

    @cached_property
    def point_sphere(self) -> np.ndarray:
        """(P,) the sphere each surface point belongs to."""
        return np.repeat(np.arange(len(self.radii)), np.diff(self.starts))


def _to_world(data: mujoco.MjData, geom: np.ndarray, local: np.ndarray) -> np.ndarray:
    R = data.geom_xmat[geom].reshape(-1, 3, 3)
    return data.geom_xpos[geom] + np.einsum("nij,nj->ni", R, local)


def _mesh_surface(m: mujoco.MjModel, g: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(n + V, 3) area-weighted surface samples (vertices included) and (V, 3) vertices of mesh geom ``g``."""
    mid = int(m.geom_dataid[g])
    v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
    f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
    verts = np.asarray(m.mesh_vert[v0:v0 + nv], dtype=float)
    tri = verts[np.asarray(m.mesh_face[f0:f0 + nf])]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(nf, size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    pts = ((1 - s)[:, None] * tri[pick, 0] + (s * (1 - r2))[:, None] * tri[pick, 1]
           + (s * r2)[:, None] * tri[pick, 2])
    return np.vstack([verts, pts]), verts


def _box_surface(half: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples and the 8 corners of the box with half extents ``half`` (3,)."""
    corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float) * half
    pts = rng.uniform(-1, 1, size=(n, 3))
    axis = rng.integers(3, size=n)
    pts[np.arange(n), axis] = np.sign(pts[np.arange(n), axis])
    return np.vstack([corners, pts * half]), corners


def _surface(m: mujoco.MjModel, g: int, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples and hull vertices of geom ``g`` in its frame; primitives other than meshes and boxes are
    bounded by their bounding box (conservative)."""
    t, size = int(m.geom_type[g]), np.asarray(m.geom_size[g], dtype=float)
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        pts, verts = _mesh_surface(m, g, n, rng)
        return pts, verts[ConvexHull(verts).vertices]
    if t == mujoco.mjtGeom.mjGEOM_BOX or t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        half = size
    elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
        half = np.full(3, size[0])
    elif t in (mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_CYLINDER):
        half = np.array([size[0], size[0], size[1] + (size[0] if t == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0)])
    else:
        raise ValueError(f"robot geom {m.geom(g).name!r} of type {t} cannot be covered by spheres")
    return _box_surface(half, n, rng)


def _cover(pts: np.ndarray, hull: np.ndarray, k: int, step: float, seed: int) -> tuple[np.ndarray, np.ndarray,
                                                                                          np.ndarray]:
    """Spheres covering a geom: k-means of its solid (a ``step`` grid inside the hull plus the surface samples
    ``pts`` (P, 3)) into ``k`` clusters; each sphere reaches the farthest point of its cluster.

    Returns (K, 3) centres, (K,) radii and, for each row of ``pts``, the sphere that contains it."""
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    grid = np.stack(np.meshgrid(*[np.arange(a, b, step) for a, b in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
    inside = grid[Delaunay(hull).find_simplex(grid) >= 0]
    solid = np.vstack([inside, pts])
    centres, _ = kmeans2(solid, min(k, len(solid)), seed=np.random.default_rng(seed), minit="++")
    tree = cKDTree(centres)
    lab = tree.query(solid)[1]
    keep = np.flatnonzero(np.bincount(lab, minlength=len(centres)) > 0)
    centres = centres[keep]
    lab = cKDTree(centres).query(solid)[1]
    radii = np.zeros(len(centres))
    np.maximum.at(radii, lab, np.linalg.norm(solid - centres[lab], axis=1))
    return centres, radii, lab[len(inside):]


def _big(m: mujoco.MjModel, g: int) -> bool:
    return float(np.max(m.geom_size[g])) > 0.05


def fit_robot_spheres(robot: RobotModel, *, spheres_per_link: int = 12, surface_step: float = 0.008,
                      samples: int = 6000, seed: int = 0) -> RobotSpheres:
    """Cover the robot's movable collision geoms (those not welded to the world: the base link is left out) by
    spheres; deterministic for a given ``seed`` (about 0.5 s for the Panda).

    Args:
        robot: the robot's own model.
        spheres_per_link: spheres per geom larger than 5 cm (a quarter of it, at least 2, for smaller geoms).
        surface_step: spacing of the kept surface points, metres.
        samples: surface samples per geom.
        seed: sampling seed.
    """
    m = robot.model
    rng = np.random.default_rng(seed)
    hand_side = {robot.hand_body} | {m.body(b).id for b in robot.robot.left_finger + robot.robot.right_finger}
    geoms, centres, radii, grip, vgeom, verts = [], [], [], [], [], []
    pts_all, pgeom, powner = [], [], []
    for g in robot.collision_geoms:
        g = int(g)
        if m.body_weldid[m.geom_bodyid[g]] == 0:
            continue
        pts, hull = _surface(m, g, samples, rng)
        k = spheres_per_link if _big(m, g) else max(2, spheres_per_link // 4)
        c, r, lab = _cover(pts, hull, k, min(surface_step, float(np.min(np.ptp(hull, axis=0))) / 3), seed)
        _, first = np.unique(np.floor(pts / surface_step).astype(np.int64), axis=0, return_index=True)
        pts_all.append(pts[first])
        powner.append(lab[first] + len(geoms))
        pgeom += [g] * len(first)
        geoms += [g] * len(r)
        centres.append(c)
        radii.append(r)
        grip += [int(m.geom_bodyid[g]) in hand_side] * len(r)
        vgeom += [g] * len(hull)
        verts.append(hull)
    owner = np.concatenate(powner)
    order = np.argsort(owner, kind="stable")
    starts = np.searchsorted(owner[order], np.arange(len(geoms) + 1))
    return RobotSpheres(geom=np.asarray(geoms), centres=np.vstack(centres), radii=np.concatenate(radii),
                        gripper=np.asarray(grip, dtype=bool), points=np.vstack(pts_all)[order],
                        point_geom=np.asarray(pgeom)[order], starts=starts, surface_step=float(surface_step),
                        vert_geom=np.asarray(vgeom), verts=np.vstack(verts))
