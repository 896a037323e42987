"""Objects and obstacles from the fused depth cloud: seeded region growing above the support plane.

Sensor-only: the inputs are a fused world-frame :class:`~hiwe.geometry.cloud.PointCloud` with the robot's points
already removed (by the robot's own model), the support plane estimated from the same cloud, and, for each pointed
object, its lifted 3D points (the pointer's pixels deprojected with the depth under them). No segmentation image,
object pose or contact is read.

The cloud splits by height above the plane into the *above-table* set (height > ``min_height``) and the *surface*
set (|height| <= ``min_height``; what lies below is ignored). Each object grows from the cloud points next to its
seeds over a radius graph whose edges join neighbours of similar colour, within ``max_growth`` of the object's
nearest seed, so that touching objects of different colours separate and a cluster does not run into a tower it
rests on. An object whose seeds lie on the surface (a flat patch) grows over the surface set by colour instead. A
point claimed by two objects goes to the object with the nearer seed. What remains above the table is obstacles,
clustered by connectivity and voxel-downsampled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.spatial.distance import cdist

from hiwe.geometry.cloud import PointCloud, voxel_downsample


class SupportPlane(Protocol):
    """The support surface (e.g. :class:`hiwe.world.plane.Plane`): anything giving signed heights above it."""

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance, metres, of the (N, 3) world-frame points above the plane (negative below)."""
        ...


@dataclass(frozen=True)
class SegmentParams:
    """Options of :func:`segment_scene` (lengths in metres, colour distances in RGB units, 0..255)."""

    min_height: float = 0.005
    """a point higher than this above the plane is above-table; within it of the plane, on the surface, m"""
    radius: float = 0.0085
    """neighbour radius of the object growth graph (about two voxels of the fused cloud), m"""
    color_tol: float = 45.0
    """largest colour distance (color_features) between two neighbours of one object"""
    max_growth: float = 0.04
    """an object's points lie within this distance, plus growth_per_spread times the seeds' spread (their largest
    pairwise distance), of its nearest seed, m"""
    growth_per_spread: float = 0.6
    """growth bound per metre of seed spread (seeds spread over the visible object: its hidden sides lie nearer
    than half their spread)"""
    max_growth_cap: float = 0.3
    """upper limit of the growth bound, m"""
    region_tol: float = 70.0
    """largest colour distance of an object point from the nearest of its anchors' colours (stops chains of blended
    colours at edges)"""
    anchor_radius: float = 0.01
    """growth starts from the cloud points within this distance of a seed, m"""
    obstacle_radius: float = 0.012
    """neighbour radius joining obstacle points into one cluster, m"""
    obstacle_voxel: float = 0.01
    """voxel edge of the downsampled obstacle points, m"""
    min_obstacle_points: int = 3
    """obstacle clusters with fewer (fused) points are dropped as speckle"""


@dataclass(frozen=True)
class SegmentedScene:
    """The cloud split into the pointed objects, labelled obstacles and the support plane (world frame, metres).

    Attributes:
        objects: object name -> its cloud (a subset of the input cloud; an object none of whose seeds touches the
            cloud keeps its seed points, coloured like the nearest cloud point).
        obstacles: (M, 3) voxel-downsampled points above the table that belong to no object.
        obstacle_labels: (M,) int cluster of each obstacle point, 0 = the largest cluster (``obstacle_0``), ...
        plane: the support plane the heights were measured from.
    """

    objects: dict[str, PointCloud]
    obstacles: PointCloud
    obstacle_labels: np.ndarray
    plane: SupportPlane

    def __post_init__(self) -> None:
        if self.obstacle_labels.shape != (len(self.obstacles),):
            raise ValueError(f"obstacle_labels must be ({len(self.obstacles)},), got {self.obstacle_labels.shape}")
        self.obstacle_labels.setflags(write=False)

    @property
    def obstacle_clusters(self) -> dict[str, PointCloud]:
        """``obstacle_<label>`` -> that cluster's points, largest cluster first."""
        n = int(self.obstacle_labels.max()) + 1 if len(self.obstacle_labels) else 0
        clusters = {f"obstacle_{k}": self.obstacles.select(self.obstacle_labels == k) for k in range(n)}
        return {name: c for name, c in clusters.items() if len(c)}  # labels whose points were all reassigned go


def color_features(colors: np.ndarray) -> np.ndarray:
    """(N, 4) float features of (N, 3) uint8 RGB in which distance compares colours across shading.

    The first three are the chromatic part (RGB minus its grey level) scaled to a fixed brightness (grey levels
    under 64 are not amplified further, their hue is noise), so a face in shadow keeps its hue; the fourth is the
    grey level at half weight. Units are those of RGB (0..255).
    """
    c = colors.astype(float)
    grey = c.mean(axis=1, keepdims=True)
    chroma = (c - grey) * (128.0 / np.maximum(grey, 64.0))
    return np.concatenate([chroma, 0.5 * grey], axis=1)


def graph_components(n: int, edges: np.ndarray) -> np.ndarray:
    """(n,) connected-component label of each node of the undirected graph with (E, 2) ``edges``."""
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _diameter(points: np.ndarray) -> float:
    """Largest distance between two of the (K, 3) ``points`` (exact: over their convex hull's vertices when there
    are many, so that a re-observation seeded with thousands of points costs no K x K matrix)."""
    if len(points) > 64:
        try:
            points = points[ConvexHull(points).vertices]
        except QhullError:  # flat or degenerate: every point is a candidate, taken in chunks
            best = 0.0
            for i in range(0, len(points), 256):
                best = max(best, float(cdist(points[i:i + 256], points).max()))
            return best
    return float(np.max(np.linalg.norm(points[:, None] - points[None], axis=2)))


def _seed_distance(points: np.ndarray, seeds: np.ndarray, p: SegmentParams) -> np.ndarray:
    """(N,) distance of each point to the nearest of the (K, 3) ``seeds``, inf beyond the object's growth bound."""
    if len(seeds) == 0:
        return np.full(len(points), np.inf)
    spread = _diameter(seeds)
    bound = min(p.max_growth + p.growth_per_spread * spread, p.max_growth_cap)
    return cKDTree(seeds).query(points, distance_upper_bound=bound)[0]


def _grow(tree: cKDTree, feats: np.ndarray, seeds: np.ndarray, inside: np.ndarray, edges: np.ndarray,
          p: SegmentParams) -> np.ndarray:
    """(N,) membership of one object grown from its (K, 3) ``seeds`` over the points of ``tree`` that are
    ``inside`` its bound, along the colour-compatible ones of the (E, 2) neighbour ``edges``."""
    d, nearest = tree.query(seeds, distance_upper_bound=p.anchor_radius)
    anchors = np.unique(nearest[np.isfinite(d)])
    if len(anchors) == 0:
        return np.zeros(len(feats), dtype=bool)
    inside = inside & (cKDTree(feats[anchors]).query(feats, distance_upper_bound=p.region_tol)[0] <= p.region_tol)
    anchors = anchors[inside[anchors]]
    ok = inside[edges[:, 0]] & inside[edges[:, 1]]
    ok &= np.linalg.norm(feats[edges[:, 0]] - feats[edges[:, 1]], axis=1) <= p.color_tol
    labels = graph_components(len(feats), edges[ok])
    return np.isin(labels, labels[anchors]) & inside


def _grow_objects(cloud: PointCloud, seeds: dict[str, np.ndarray], p: SegmentParams) -> dict[str, np.ndarray]:
    """Object name -> (n,) bool membership over ``cloud``, claims resolved by the nearest seed."""
    names = list(seeds)
    claim = np.full((len(names), len(cloud)), np.inf)  # distance to the object's nearest seed where it claims
    dists = np.stack([_seed_distance(cloud.points, seeds[n], p) for n in names]) if names else claim
    reach = np.flatnonzero(np.isfinite(dists).any(axis=0))  # the graph is built only where some object may grow
    if len(reach):
        pts = cloud.points[reach]
        tree = cKDTree(pts)
        edges = tree.query_pairs(p.radius, output_type="ndarray")
        feats = color_features(cloud.colors[reach])
        for i, n in enumerate(names):
            member = _grow(tree, feats, seeds[n], np.isfinite(dists[i, reach]), edges, p)
            claim[i, reach[member]] = dists[i, reach[member]]
    owner = np.argmin(claim, axis=0) if names else np.zeros(len(cloud), dtype=int)
    claimed = np.isfinite(claim.min(axis=0)) if names else np.zeros(len(cloud), dtype=bool)
    return {n: claimed & (owner == i) for i, n in enumerate(names)}


def _obstacles(cloud: PointCloud, p: SegmentParams) -> tuple[PointCloud, np.ndarray]:
    """Cluster ``cloud`` by connectivity, drop speckle, voxel-downsample each cluster; (cloud, (M,) labels)."""
    if len(cloud) == 0:
        return cloud, np.zeros(0, dtype=int)
    labels = graph_components(len(cloud), cKDTree(cloud.points).query_pairs(p.obstacle_radius, output_type="ndarray"))
    sizes = np.bincount(labels)
    order = [k for k in np.argsort(-sizes, kind="stable") if sizes[k] >= p.min_obstacle_points]
    parts = [voxel_downsample(cloud.select(labels == k), p.obstacle_voxel) for k in order]
    if not parts:
        return cloud.select(np.zeros(len(cloud), dtype=bool)), np.zeros(0, dtype=int)
    out = PointCloud(
        points=np.concatenate([c.points for c in parts]),
        colors=np.concatenate([c.colors for c in parts]),
        normals=None if cloud.normals is None else np.concatenate([c.normals for c in parts]),
        camera_index=None if cloud.camera_index is None else np.concatenate([c.camera_index for c in parts]),
        camera_positions=cloud.camera_positions,
        pixel=None if cloud.pixel is None else np.concatenate([c.pixel for c in parts]),
    )
    return out, np.concatenate([np.full(len(c), i, dtype=int) for i, c in enumerate(parts)])


def _seed_cloud(cloud: PointCloud, seeds: np.ndarray) -> PointCloud:
    """The (K, 3) seed points as a cloud, each coloured like its nearest point of ``cloud`` (grey if empty)."""
    if len(cloud) == 0:
        return PointCloud(seeds, np.full((len(seeds), 3), 128, dtype=np.uint8))
    _, idx = cKDTree(cloud.points).query(seeds)
    return PointCloud(seeds, np.array(cloud.colors[idx]))


def segment_scene(
    cloud: PointCloud, plane: SupportPlane, seeds: dict[str, np.ndarray], *, params: SegmentParams | None = None
) -> SegmentedScene:
    """Split a fused cloud into the seeded objects and the obstacles above the support plane.

    Args:
        cloud: fused world-frame cloud (metres), the robot's points already removed.
        plane: the support surface; only ``plane.height`` is used.
        seeds: object name -> (K, 3) world-frame lifted points on that object (K >= 1).
        params: segmentation options (:class:`SegmentParams`).

    Returns:
        The :class:`SegmentedScene` (object clouds are subsets of ``cloud``; obstacles are downsampled).
    """
    p = params or SegmentParams()
    seeds = {n: np.asarray(s, dtype=float).reshape(-1, 3) for n, s in seeds.items()}
    h = np.asarray(plane.height(cloud.points), dtype=float).reshape(-1)
    above = np.flatnonzero(h > p.min_height)
    surface = np.flatnonzero(np.abs(h) <= p.min_height)
    on_surface = {n for n, s in seeds.items() if len(s) and np.median(plane.height(s)) <= p.min_height}
    objects, taken = {}, np.zeros(len(cloud), dtype=bool)
    for subset, group in ((above, set(seeds) - on_surface), (surface, on_surface)):
        part = cloud.select(subset)
        for name, m in _grow_objects(part, {n: seeds[n] for n in seeds if n in group}, p).items():
            objects[name] = subset[m]
            taken[subset[m]] = True
    clouds = {
        n: cloud.select(objects[n]) if len(objects[n]) else _seed_cloud(cloud, seeds[n]) for n in seeds
    }
    rest = np.zeros(len(cloud), dtype=bool)
    rest[above] = True
    obstacles, labels = _obstacles(cloud.select(rest & ~taken), p)
    return SegmentedScene(objects=clouds, obstacles=obstacles, obstacle_labels=labels, plane=plane)
