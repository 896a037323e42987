"""The perceived collision world: a voxel occupancy grid of the robot-free fused cloud and its distance field.

:class:`OccupancyGrid` voxelises a world-frame point cloud (world frame = robot base frame, metres, z up). Space
that no camera sees behind a surface is treated as a tabletop scene makes it: every occupied column is filled
down to the support plane (an object is solid below its visible top), so a cup's hidden back or a block's far side
is occupied too. Points on or below the plane (the table itself, within ``min_height``) are not voxelised: the
plane is checked analytically by :class:`hiwe.world.checker.PerceivedChecker`.

A Euclidean distance field (``scipy.ndimage.distance_transform_edt``) makes "how far is point p from occupied
space" a lookup (:class:`DistanceField`, trilinear in the grid, exact bound outside it). Objects given as labelled
point subsets (name -> points) own their voxels (and the column below them), so a field can leave one object out
(the object being grasped or pushed) and a grasped object can be lifted out of the scene and carried
(:meth:`OccupancyGrid.object_points`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy import ndimage

#: Largest grid the constructor builds (voxels); a bigger one means stray far points or a tiny voxel.
MAX_VOXELS = 8_000_000
#: Distance reported everywhere when nothing is occupied, metres.
FAR = 1e3


class SupportPlane(Protocol):
    """The support surface (``hiwe.world.plane.Plane`` satisfies it): signed height of points above it."""

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) signed distance of (N, 3) world points above the plane, metres (positive on the free side)."""
        ...


@dataclass(frozen=True)
class HorizontalPlane:
    """The plane z = ``z`` (world frame, metres): a stand-in when no plane has been estimated."""

    z: float = 0.0

    def height(self, points: np.ndarray) -> np.ndarray:
        """(N,) height of (N, 3) world points above z = ``z``, metres."""
        return np.asarray(points, dtype=float)[..., 2] - self.z


def plane_coefficients(plane: SupportPlane) -> tuple[np.ndarray, float]:
    """``(a, b)`` with ``plane.height(p) == p @ a + b`` for every (N, 3) ``p`` (a plane's height is affine):
    read once from the plane so that hot loops need not call it. ``a`` (3,), ``b`` metres."""
    probe = np.vstack([np.zeros(3), np.eye(3)])
    h = np.asarray(plane.height(probe), dtype=float)
    return h[1:] - h[0], float(h[0])


class DistanceField:
    """Distance from points to the nearest occupied voxel centre, metres.

    Args:
        values: (nx, ny, nz) distance of each voxel centre to the nearest occupied voxel centre, metres (0 at
            occupied voxels).
        origin: (3,) world position of voxel (0, 0, 0)'s centre, metres.
        voxel: voxel edge, metres.
    """

    def __init__(self, values: np.ndarray, origin: np.ndarray, voxel: float) -> None:
        self.values = np.ascontiguousarray(values, dtype=float)
        self.origin = np.asarray(origin, dtype=float)
        self.voxel = float(voxel)
        self._hi = np.array(self.values.shape, dtype=float) - 1.0

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """(N,) distance of (N, 3) world points to occupied space, metres: trilinear in the voxel-centre field
        inside the grid; outside it ``sqrt(d(c)^2 + |p - c|^2)`` with ``c`` the nearest grid point (a lower bound on
        the distance to any occupied voxel centre, which all lie inside)."""
        g = (np.asarray(points, dtype=float).reshape(-1, 3) - self.origin) / self.voxel
        c = np.clip(g, 0.0, self._hi)
        d = ndimage.map_coordinates(self.values, c.T, order=1, mode="nearest", prefilter=False)
        out = (g - c) * self.voxel
        return np.sqrt(d * d + np.einsum("ij,ij->i", out, out))


class OccupancyGrid:
    """Voxel occupancy of a robot-free world-frame cloud above a support plane, with distance fields.

    Args:
        points: (N, 3) robot-free fused cloud, world frame, metres (NaN rows are dropped). It may or may not
            contain the objects' points.
        plane: the support plane (default: z = 0, :class:`HorizontalPlane`).
        objects: object name -> (M, 3) world points of that object (e.g. its segmented cloud). An object's voxels,
            and the column fill below them, carry its label, so fields can leave it out.
        voxel: voxel edge, metres.
        pad: free margin around the occupied voxels' bounding box, metres (beyond it every distance is exact from
            the box, so it only needs to exceed the largest clearance asked for).
        min_height: points less than this above the plane are the plane's (table points, depth noise), metres.
        fill_below: fill every occupied column down to the plane (unknown space under a visible top is solid).
        min_points: fewest points of ``points`` a voxel needs to be occupied (objects' voxels always are): above 1,
            isolated depth-noise points (a noisy camera's table points a centimetre up) leave space free.

    Attributes:
        origin: (3,) world position of voxel (0, 0, 0)'s centre; ``shape`` (nx, ny, nz); ``voxel`` metres.
        occupied: (nx, ny, nz) bool; ``labels``: (nx, ny, nz) int16, 0 unlabelled, i + 1 for ``names[i]``.
        names: object names in label order.
        plane: the support plane.

    Raises:
        ValueError: a bad voxel / pad, or a grid over :data:`MAX_VOXELS` (stray far points).
    """

    def __init__(
        self,
        points: np.ndarray,
        plane: SupportPlane | None = None,
        *,
        objects: Mapping[str, np.ndarray] | None = None,
        voxel: float = 0.01,
        pad: float = 0.2,
        min_height: float = 0.01,
        fill_below: bool = True,
        min_points: int = 1,
    ) -> None:
        if not voxel > 0 or pad < 0:
            raise ValueError(f"voxel must be > 0 and pad >= 0, got {voxel} and {pad}")
        self.voxel = float(voxel)
        self.plane: SupportPlane = plane if plane is not None else HorizontalPlane()
        objects = dict(objects or {})
        self.names: tuple[str, ...] = tuple(objects)
        sets = [np.asarray(points, dtype=float).reshape(-1, 3)] + [
            np.asarray(p, dtype=float).reshape(-1, 3) for p in objects.values()]
        kept = [s[np.all(np.isfinite(s), axis=1)] for s in sets]
        kept = [s[np.asarray(self.plane.height(s)) >= min_height] if len(s) else s for s in kept]
        self._object_points = {n: s for n, s in zip(self.names, kept[1:])}
        allp = np.concatenate(kept, axis=0)
        if len(allp):
            lo, hi = allp.min(axis=0) - pad, allp.max(axis=0) + pad
        else:
            lo, hi = -np.full(3, pad), np.full(3, pad)
        shape = np.maximum(np.ceil((hi - lo) / self.voxel).astype(int) + 1, 2)
        if int(np.prod(shape)) > MAX_VOXELS:
            raise ValueError(f"occupancy grid of {shape.tolist()} voxels ({np.prod(shape):,}) exceeds {MAX_VOXELS:,}: "
                             f"points span {np.round(lo, 2).tolist()} .. {np.round(hi, 2).tolist()} m; crop the cloud")
        self.origin = lo
        self.shape = tuple(int(s) for s in shape)
        labels = np.full(self.shape, -1, dtype=np.int16)  # -1 free, 0 unlabelled, i + 1 object i
        for lab, s in enumerate(kept):
            if len(s):
                ijk = self.index(s)
                if lab == 0 and min_points > 1:  # the cloud's voxels need min_points points (isolated noise does not)
                    cells, counts = np.unique(ijk, axis=0, return_counts=True)
                    ijk = cells[counts >= min_points]
                labels[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = lab  # objects come after the cloud: their label wins
        if fill_below:
            labels = self._fill_columns(labels)
        self.occupied = labels >= 0
        self.labels = np.where(self.occupied, labels, 0).astype(np.int16)
        self._fields: dict[frozenset[str], DistanceField] = {}

    def _fill_columns(self, labels: np.ndarray) -> np.ndarray:
        """Each free voxel under an occupied one (same x, y), and not below the plane, takes the label of the
        nearest occupied voxel above it."""
        nz = self.shape[2]
        rev = labels[:, :, ::-1]
        idx = np.where(rev >= 0, np.arange(nz), -1)
        above = np.maximum.accumulate(idx, axis=2)  # reversed index of the nearest occupied voxel at or above
        filled = np.take_along_axis(rev, np.maximum(above, 0), axis=2)
        filled = np.where(above >= 0, filled, -1)[:, :, ::-1]
        centres = self.centres()
        not_below = self.plane.height(centres.reshape(-1, 3)).reshape(self.shape) >= -self.voxel / 2
        return np.where((labels >= 0) | not_below, filled, -1).astype(np.int16)

    # --- geometry ------------------------------------------------------------------------------------------
    def index(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) int voxel indices of (N, 3) world points, clipped into the grid."""
        ijk = np.rint((np.asarray(points, dtype=float) - self.origin) / self.voxel).astype(np.intp)
        return np.clip(ijk, 0, np.array(self.shape) - 1)

    def centres(self) -> np.ndarray:
        """(nx, ny, nz, 3) world positions of every voxel centre, metres."""
        axes = [self.origin[i] + self.voxel * np.arange(self.shape[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def occupied_centres(self, ignore: Iterable[str] = ()) -> np.ndarray:
        """(K, 3) world centres of the occupied voxels, leaving out the objects in ``ignore``."""
        return self.origin + self.voxel * np.argwhere(self._mask(ignore))

    def _label_ids(self, names: Iterable[str]) -> list[int]:
        ids = []
        for n in names:
            if n not in self.names:
                raise KeyError(f"unknown object {n!r}; the grid's objects: {list(self.names)}")
            ids.append(self.names.index(n) + 1)
        return ids

    def _mask(self, ignore: Iterable[str]) -> np.ndarray:
        ids = self._label_ids(ignore)
        return self.occupied & ~np.isin(self.labels, ids) if ids else self.occupied

    def object_points(self, name: str) -> np.ndarray:
        """(M, 3) the world points given for object ``name`` (those above ``min_height``), metres."""
        self._label_ids([name])
        return self._object_points[name].copy()

    @property
    def n_occupied(self) -> int:
        """Number of occupied voxels (fill included)."""
        return int(self.occupied.sum())

    # --- queries -------------------------------------------------------------------------------------------
    def field(self, ignore: Iterable[str] = ()) -> DistanceField:
        """The distance field of the occupied voxels less the objects in ``ignore`` (computed once per set).

        Raises:
            KeyError: an unknown object name.
        """
        key = frozenset(ignore)
        if key not in self._fields:
            mask = self._mask(key)
            if mask.any():
                values = ndimage.distance_transform_edt(~mask, sampling=self.voxel)
            else:
                values = np.full(self.shape, FAR)
            self._fields[key] = DistanceField(values, self.origin, self.voxel)
        return self._fields[key]

    def distance(self, points: np.ndarray, ignore: Iterable[str] = ()) -> np.ndarray:
        """(N,) distance of (N, 3) world points to the nearest occupied voxel centre (less ``ignore``), metres."""
        return self.field(ignore)(np.asarray(points, dtype=float).reshape(-1, 3))

    def is_occupied(self, points: np.ndarray, ignore: Iterable[str] = ()) -> np.ndarray:
        """(N,) True where the voxel containing each (N, 3) world point is occupied (points outside: False)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        g = np.rint((p - self.origin) / self.voxel).astype(np.intp)
        inside = np.all((g >= 0) & (g < np.array(self.shape)), axis=1)
        out = np.zeros(len(p), dtype=bool)
        gi = g[inside]
        out[inside] = self._mask(ignore)[gi[:, 0], gi[:, 1], gi[:, 2]]
        return out
