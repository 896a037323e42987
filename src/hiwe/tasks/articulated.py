"""Helpers of the articulated tasks (boxes, jar, wine bottle, lamp): joint state and placement checks.

Placement checks read the simulator (tasks place their own objects; nothing here reaches the agent).
"""

from __future__ import annotations

import mujoco
import numpy as np

from hiwe.sim.world import World


def joint_q(world: World, joint: str) -> float:
    """Position of the 1-dof joint ``joint`` (radians for a hinge, metres for a slide)."""
    return float(world.data.qpos[world.model.joint(joint).qposadr[0]])


def set_joint_q(world: World, joint: str, q: float) -> None:
    """Set the 1-dof joint ``joint`` to ``q`` at rest (call ``mj_forward`` or settle afterwards)."""
    j = world.model.joint(joint)
    world.data.qpos[j.qposadr[0]] = q
    world.data.qvel[j.dofadr[0]] = 0.0


def robot_clearance(world: World, entities: tuple[str, ...], cutoff: float = 0.1) -> float:
    """Smallest distance (metres, capped at ``cutoff``) between the robot's collision geoms and the collision
    geoms of ``entities`` in the current state (after ``mj_forward``)."""
    m, d = world.model, world.data
    mujoco.mj_forward(m, d)
    ids = [world.entity_ids[e] for e in entities]
    collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
    ent_geoms = np.flatnonzero(np.isin(world.geom_entity, ids) & collides)
    robot = [g for g in world.robot_geoms if collides[g]]
    best = cutoff
    fromto = np.zeros(6)
    for a in ent_geoms:
        for b in robot:
            best = min(best, mujoco.mj_geomDistance(m, d, int(a), int(b), cutoff, fromto))
    return float(best)


def in_front_view(world: World, points: np.ndarray, margin_px: float = 4.0, camera: str = "front") -> bool:
    """True when every (N, 3) world point projects inside ``camera``'s image, ``margin_px`` from its border."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    T = world.extrinsics(camera)
    K = world.intrinsics(camera)
    cam = (pts - T[:3, 3]) @ T[:3, :3]
    if np.any(cam[:, 2] <= 0.05):
        return False
    uv = (cam @ K.T)[:, :2] / cam[:, 2:3]
    s = world.config.image_size
    return bool(np.all(uv >= margin_px) and np.all(uv <= s - 1 - margin_px))


def box_corners(center: np.ndarray, R: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(8, 3) corners of a box (centre, rotation, half sizes), world frame."""
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    return np.asarray(center, dtype=float) + (signs * np.asarray(half, dtype=float)) @ np.asarray(R).T


def geom_corners(world: World, geom: str) -> np.ndarray:
    """(8, 3) world corners of the bounding box of geom ``geom`` (boxes exactly; cylinders' enclosing box)."""
    m, d = world.model, world.data
    g = m.geom(geom).id
    size = m.geom_size[g].copy()
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
        size = np.array([size[0], size[0], size[1]])
    elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
        size = np.array([size[0]] * 3)
    return box_corners(d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), size)
