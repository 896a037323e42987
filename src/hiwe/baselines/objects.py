"""PRIVILEGED object states read from the simulator, the perception API of the Code-as-Policies baseline.

The CaP paper's simulated protocol gives the program object positions from the simulator; this module is that, and
nothing the HiWE pipeline reads: each task entity's axis-aligned bounding box (from every geom of the entity, with
MuJoCo's per-geom box ``geom_aabb`` turned into the world frame) and the yaw of its first body. The world frame is
the robot base frame: metres, x forward, y left, z up, the table top at z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Entities that are not task objects.
NOT_OBJECTS = ("table", "robot")


@dataclass(frozen=True)
class ObjectState:
    """One task entity as the simulator knows it (PRIVILEGED).

    Attributes:
        name: the entity name ("red block").
        lo: (3,) bounding-box minimum corner, world frame, metres.
        hi: (3,) bounding-box maximum corner.
        yaw_deg: rotation of the entity's first body about z, degrees.
        corners: (8 * n_geoms, 3) the corners of each geom's own bounding box, world frame, metres (the tight hull
            of a turned box, where ``lo``/``hi`` are axis-aligned and wider).
    """

    name: str
    lo: np.ndarray
    hi: np.ndarray
    yaw_deg: float
    corners: np.ndarray

    @property
    def center(self) -> np.ndarray:
        """(3,) bounding-box centre, world frame, metres."""
        return (self.lo + self.hi) / 2

    @property
    def size(self) -> np.ndarray:
        """(3,) bounding-box edge lengths, metres."""
        return self.hi - self.lo

    def reach(self, direction) -> float:
        """Metres from the centre to the object's farthest corner along the horizontal ``direction`` (x, y; any
        length): how far behind its centre a push along ``-direction`` must start."""
        u = np.asarray(direction, dtype=float)[:2]
        u = u / max(float(np.linalg.norm(u)), 1e-12)
        return float(np.max((self.corners[:, :2] - self.center[:2]) @ u))


def points_state(name: str, points: np.ndarray, *, on_table: bool = False) -> ObjectState:
    """The box of an object's points (N, 3), world frame, metres, as an :class:`ObjectState` whose corners are the
    points themselves; ``on_table``: its bottom is put at the table (z = 0), which a camera rarely sees. Its yaw is
    unknown (0)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    if on_table:
        lo[2] = 0.0
    return ObjectState(name, lo, hi, 0.0, pts)


def object_states(world) -> dict[str, ObjectState]:
    """Every task entity of ``world`` (a :class:`hiwe.sim.world.World`) in its current state, by name.

    PRIVILEGED: reads the simulator's geoms. Entities without geoms are left out.
    """
    m, d = world.model, world.data
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    out: dict[str, ObjectState] = {}
    for name, eid in world.entity_ids.items():
        if name in NOT_OBJECTS:
            continue
        geoms = np.flatnonzero(world.geom_entity == eid)
        if len(geoms) == 0:
            continue
        corners = []
        for g in geoms:
            c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
            local = c + signs * h  # (8, 3) in the geom frame
            corners.append(local @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
        pts = np.concatenate(corners)
        R = d.xmat[int(m.geom_bodyid[geoms[0]])].reshape(3, 3)
        yaw = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
        out[name] = ObjectState(name, pts.min(axis=0), pts.max(axis=0), yaw, pts)
    return out
