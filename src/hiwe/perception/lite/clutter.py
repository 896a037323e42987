"""Clutter for the pointing data's appearance randomisation (:mod:`hiwe.perception.lite.appearance`): distractor
objects put on free spots of the table top for one render. A world built with ``WorldConfig(clutter=n)`` holds
``n`` non-colliding bodies of each shape of :data:`hiwe.sim.world.CLUTTER_SHAPES` parked out of sight; these are
moved, sized, coloured and turned here. Frames: world (robot base) frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from hiwe.errors import ConfigError
from hiwe.geometry.camera import project
from hiwe.geometry.rotations import mat_to_quat, rot_about

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class ClutterDraw:
    """One clutter object put on the table: entity name, shape, world position (m), yaw (rad), geom size, its
    footprint's radius about ``pos`` (m), RGB."""

    entity: str
    shape: str
    pos: tuple[float, float, float]
    yaw: float
    size: tuple[float, float, float]
    radius: float
    rgb: RGB


#: Where clutter may stand on the table top (world x, y ranges, m), of which only spots that every jittered camera
#: sees (inside the image by :data:`CLUTTER_VIEW_MARGIN` of its size) are used; the clearance kept to every other
#: geom's bounding circle (m), for geoms reaching below :data:`CLUTTER_OBSTACLE_TOP` (m above the table).
CLUTTER_REGION = ((-0.05, 0.75), (-0.5, 0.5))
CLUTTER_VIEW_MARGIN = 0.06
CLUTTER_CLEARANCE = 0.02
CLUTTER_OBSTACLE_TOP = 0.15
#: A clutter object's RGB (in [0, 1]) lies at least this far from every task object's (twice the pointing data's
#: colour tolerance), so that it never shares a colour name with one by a hair ("the lime one" stays unambiguous).
CLUTTER_COLOR_GAP = 0.5


def _in_view(world, cameras: tuple[str, ...], p: np.ndarray) -> bool:
    """Whether world point ``p`` projects inside every camera's image (margin :data:`CLUTTER_VIEW_MARGIN`)."""
    for cam in cameras:
        K = world.intrinsics(cam)
        uv, z = project(p[None], K, world.extrinsics(cam))
        if z[0] <= 0:
            return False
        (u, v), w, h = uv[0], 2 * K[0, 2], 2 * K[1, 2]
        if not (CLUTTER_VIEW_MARGIN * w <= u <= (1 - CLUTTER_VIEW_MARGIN) * w
                and CLUTTER_VIEW_MARGIN * h <= v <= (1 - CLUTTER_VIEW_MARGIN) * h):
            return False
    return True


def _clutter_slots(world) -> dict[str, list[tuple[str, int, int]]]:
    """Shape -> [(entity, body id, geom id)] of the world's clutter bodies."""
    from hiwe.sim.world import CLUTTER_PREFIX

    m = world.model
    out: dict[str, list[tuple[str, int, int]]] = {}
    names = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_CAPSULE: "capsule",
             mujoco.mjtGeom.mjGEOM_ELLIPSOID: "ellipsoid"}
    for ent, eid in world.entity_ids.items():
        if not ent.startswith(CLUTTER_PREFIX + " "):
            continue
        g = int(np.flatnonzero(world.geom_entity == eid)[0])
        out.setdefault(names[mujoco.mjtGeom(m.geom_type[g])], []).append((ent, int(m.geom_bodyid[g]), g))
    return out


def _clutter_size(rng: np.random.Generator, shape: str, half: float) -> tuple[np.ndarray, float, float]:
    """(geom size, footprint radius, height above the table of the body's centre) for a shape of largest half
    extent ``half``. Only rounded shapes (spheres, lying capsules, plump ellipsoids), which no task object has: a
    referring expression "the block", "the target" or "the button" stays unambiguous beside them."""
    a = float(rng.uniform(0.5, 1.0))
    if shape == "sphere":
        return np.array([half * a, 0.0, 0.0]), half * a, half * a
    if shape == "capsule":  # lying along the body's x axis (rotated below), radius and half length
        size = np.array([half * 0.5 * a, half, 0.0])
        return size, float(size[0] + size[1]), float(size[0])
    size = np.array([half, half * a, half * float(rng.uniform(0.55, 0.9))])  # ellipsoid
    return size, float(max(size[0], size[1])), float(size[2])


def _clutter_rgb(rng: np.random.Generator, taken: np.ndarray) -> RGB:
    """A colour :data:`CLUTTER_COLOR_GAP` from every row of ``taken`` (K, 3) (the farthest of 50 draws if none)."""
    best, best_gap = None, -1.0
    for _ in range(50):
        c = rng.uniform(0.05, 0.95, size=3)
        gap = float(np.linalg.norm(taken - c, axis=1).min()) if len(taken) else np.inf
        if gap > best_gap:
            best, best_gap = c, gap
        if gap >= CLUTTER_COLOR_GAP:
            break
    return (float(best[0]), float(best[1]), float(best[2]))


def place_clutter(world, count: tuple[int, int], shapes: tuple[str, ...], half_m: tuple[float, float],
                  rng: np.random.Generator, cameras: tuple[str, ...], label: str = "appearance"
                  ) -> tuple[tuple[ClutterDraw, ...], int]:
    """Put U{``count``} clutter objects of ``shapes``, largest half extent U(``half_m``) metres, on free spots of the
    table top in view of ``cameras`` (see :data:`CLUTTER_REGION`), editing ``world``'s model in place (the caller
    restores it). Returns the objects placed and how many found no free spot.

    Raises:
        ConfigError: ``count`` asks for more than the world was built with (``label`` names the asker).
    """
    from hiwe.sim.world import CLUTTER_PREFIX

    m, d = world.model, world.data
    slots = _clutter_slots(world)
    n = int(rng.integers(count[0], count[1] + 1))
    per_shape = min((len(slots.get(s, ())) for s in shapes), default=0)
    if n > per_shape * len(shapes) or (n > 0 and per_shape == 0):
        raise ConfigError(f"appearance {label}: up to {count[1]} clutter objects need a world built with "
                          f"WorldConfig(clutter=...) >= {count[1]} per shape; this one has {per_shape}")
    clutter_ids = {world.entity_ids[e] for e in world.entity_ids if e.startswith(CLUTTER_PREFIX + " ")}
    keep = [g for g in range(m.ngeom) if world.geom_entity[g] not in clutter_ids | {0, -1}
            and d.geom_xpos[g, 2] + m.geom_rbound[g] > -0.01
            and d.geom_xpos[g, 2] - m.geom_rbound[g] < CLUTTER_OBSTACLE_TOP]
    obstacles = [(d.geom_xpos[g, :2].copy(), float(m.geom_rbound[g])) for g in keep]
    task = [g for g in range(m.ngeom) if world.geom_entity[g] not in clutter_ids | {0, 1, -1}]
    taken = np.asarray(m.geom_rgba[task, :3], dtype=float).reshape(-1, 3)
    (x0, x1), (y0, y1) = CLUTTER_REGION
    used = {s: 0 for s in shapes}
    placed: list[ClutterDraw] = []
    skipped = 0
    for _ in range(n):
        shape = shapes[int(rng.integers(len(shapes)))]
        if used[shape] >= len(slots[shape]):
            shape = min(used, key=lambda s: used[s] - len(slots[s]))
        ent, body, geom = slots[shape][used[shape]]
        size, radius, z = _clutter_size(rng, shape, float(rng.uniform(*half_m)))
        yaw = float(rng.uniform(0, 2 * np.pi))
        rgb = _clutter_rgb(rng, taken)
        for _try in range(40):
            xy = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            free = all(np.linalg.norm(xy - c) > r + radius + CLUTTER_CLEARANCE for c, r in obstacles)
            if free and _in_view(world, cameras, np.array([xy[0], xy[1], z])):
                break
        else:
            skipped += 1
            continue
        used[shape] += 1
        R = rot_about(np.array([0.0, 0.0, 1.0]), yaw)
        if shape == "capsule":  # lie down: the capsule's axis (body z) turned onto the table
            R = R @ rot_about(np.array([0.0, 1.0, 0.0]), np.pi / 2)
        q = mat_to_quat(R)
        m.body_pos[body] = [xy[0], xy[1], z]
        m.body_quat[body] = q
        m.geom_size[geom] = size
        m.geom_rgba[geom, :3] = rgb
        obstacles.append((xy, radius))
        placed.append(ClutterDraw(entity=ent, shape=shape, pos=(float(xy[0]), float(xy[1]), z), yaw=yaw,
                                  size=(float(size[0]), float(size[1]), float(size[2])), radius=radius,
                                  rgb=rgb))
    return tuple(placed), skipped


__all__ = ["CLUTTER_CLEARANCE", "CLUTTER_COLOR_GAP", "CLUTTER_OBSTACLE_TOP", "CLUTTER_REGION", "CLUTTER_VIEW_MARGIN",
           "ClutterDraw", "place_clutter"]
