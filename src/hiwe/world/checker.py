"""Collision checking of arm configurations against the perceived world (sensor-only; no simulator scene).

:class:`PerceivedChecker` offers what the motion stack (:mod:`hiwe.motion.planner`, :mod:`hiwe.motion.ik`,
:mod:`hiwe.motion.plan_executor`) uses of :class:`hiwe.motion.collision.CollisionChecker` (the PRIVILEGED one):
``is_valid``, ``is_segment_valid``, ``is_path_valid``, ``collisions``, ``q_snapshot``, ``n_checks`` and
``world.joint_limits``. A configuration is invalid when:

- a joint is outside its limits;
- the robot reaches into perceived occupied space (:class:`~hiwe.world.occupancy.OccupancyGrid`): each movable
  collision geom is covered by spheres (:func:`~hiwe.world.spheres.fit_robot_spheres`); a sphere whose centre is
  closer to an occupied voxel than its radius plus the clearance is refined by its geom's surface points (about
  8 mm apart), each of which must stay ``clearance + surface_step / 2`` away; the clearance is ``margin`` plus
  half a voxel (occupied voxels count as balls of half their edge around their centres);
- a geom's convex hull dips below the support plane by more than ``-margin`` (exact, from its hull vertices);
- two non-adjacent robot links touch (``mj_collision`` on the robot-only model, whose finger-pair excludes and
  parent-child filter are those of the world);
- an attached (grasped) object, carried as points in the hand frame, reaches into occupied space or the plane.

The hand and fingers may touch the voxels of ``ignore_objects`` (a grasp approach's last centimetres, a push, a
press, a lid sweep); the arm links keep avoiding them unless ``ignore_scope="all"``. Like the MuJoCo checker,
contacts that exist at the snapshot configuration are allowed to get ``initial_slack`` deeper, not more.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from hiwe.motion.planner import densify
from hiwe.world.occupancy import OccupancyGrid, plane_coefficients
from hiwe.world.robot_model import RobotModel
from hiwe.world.spheres import RobotSpheres, fit_robot_spheres

_FITS: dict[tuple, RobotSpheres] = {}


def robot_spheres(robot: RobotModel) -> RobotSpheres:
    """The sphere fit of ``robot`` (computed once per robot description and process)."""
    key = (robot.robot, robot.model.ngeom, robot.model.nmeshvert)
    if key not in _FITS:
        _FITS[key] = fit_robot_spheres(robot)
    return _FITS[key]


@dataclass(frozen=True)
class AttachedObject:
    """A grasped object carried by the hand: ``points`` (M, 3) in the hand body's frame, metres."""

    label: str
    points: np.ndarray


def _downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point (the mean) per occupied ``voxel`` cube of (N, 3) ``points``."""
    keys, inv = np.unique(np.floor(points / voxel).astype(np.int64), axis=0, return_inverse=True)
    sums = np.zeros((len(keys), 3))
    np.add.at(sums, inv.reshape(-1), points)
    return sums / np.bincount(inv.reshape(-1))[:, None]


class PerceivedChecker:
    """Validity of arm configurations in the perceived world.

    Args:
        grid: the perceived occupancy (robot-free cloud, objects labelled) and its support plane.
        robot: the robot's own model (not modified; the checker keeps its own ``MjData``).
        q: (7,) measured joint angles at the snapshot, radians (where contacts already present are tolerated).
        finger_width: measured opening between the fingers, metres.
        margin: extra clearance from occupied space and the plane, metres (negative: tolerated penetration).
        ignore_objects: object labels of ``grid`` whose voxels the gripper may touch (grasped / pushed object).
        ignore_scope: ``"gripper"`` (hand and fingers may touch them) or ``"all"`` (the whole arm).
        attached: a grasped object carried by the hand (see :meth:`attach`); its voxels leave the grid.
        allow_initial_contacts: contacts at ``q`` may get ``initial_slack`` deeper, not more.
        initial_slack: metres.
        limit_tol: tolerance of the joint-limit test, radians.

    Attributes:
        world: the robot model (the planner reads ``world.joint_limits``, (7, 2) radians).
        q_snapshot: (7,) snapshot configuration; ``n_checks`` number of :meth:`is_valid` calls.
        attached: the carried object or None.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        robot: RobotModel,
        q: np.ndarray,
        finger_width: float,
        *,
        margin: float = 0.0,
        ignore_objects: Iterable[str] = (),
        ignore_scope: Literal["gripper", "all"] = "gripper",
        attached: AttachedObject | None = None,
        allow_initial_contacts: bool = True,
        initial_slack: float = 0.01,
        limit_tol: float = 1e-3,
    ) -> None:
        if ignore_scope not in ("gripper", "all"):
            raise ValueError(f"ignore_scope must be 'gripper' or 'all', got {ignore_scope!r}")
        self.grid, self.world, self.robot = grid, robot, robot
        self.margin = float(margin)
        self.ignore_objects = frozenset(ignore_objects)
        grid.field(self.ignore_objects)  # unknown labels raise KeyError here
        self.ignore_scope = ignore_scope
        self.allow_initial_contacts = allow_initial_contacts
        self.initial_slack = float(initial_slack)
        self.spheres = robot_spheres(robot)
        self.model = robot.model
        self.data = mujoco.MjData(robot.model)
        self.data.qpos[:] = robot.data.qpos
        w = float(finger_width) / 2.0
        self.data.qpos[robot.finger_qpos] = [w, -w]
        self._arm = robot.arm_qpos
        self._lo = robot.joint_limits[:, 0] - limit_tol
        self._hi = robot.joint_limits[:, 1] + limit_tol
        self.q_snapshot = np.asarray(q, dtype=float).reshape(7).copy()
        self._a, self._b = plane_coefficients(grid.plane)
        self.n_checks = 0
        self.attached: AttachedObject | None = None
        self._setup(attached)

    # --- attach / detach -------------------------------------------------------------------------------------
    def attach(self, label: str, points: np.ndarray | None = None) -> AttachedObject:
        """Carry object ``label`` with the hand (MoveIt's attach): its perceived points (default: the grid's
        points of ``label``; (M, 3) world frame at the snapshot) are stored in the hand frame at ``q_snapshot``,
        downsampled to the grid's voxel, and its voxels leave the grid. Returns the attachment."""
        pts = self.grid.object_points(label) if points is None else np.asarray(points, dtype=float).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError(f"object {label!r} has no points to attach")
        T = self._hand_pose(self.q_snapshot)
        local = (_downsample(pts, self.grid.voxel) - T[:3, 3]) @ T[:3, :3]
        obj = AttachedObject(label, local)
        self._setup(obj)
        return obj

    def detach(self) -> None:
        """Release the carried object (on open): the grid is checked in full again."""
        self._setup(None)

    def _hand_pose(self, q: np.ndarray) -> np.ndarray:
        self._pose(q)
        return self.robot.hand_pose(self.data)

    def attached_points(self, q: np.ndarray) -> np.ndarray:
        """(M, 3) world positions of the carried object's points at configuration ``q`` (empty when none)."""
        if self.attached is None:
            return np.zeros((0, 3))
        self._pose(q)
        return self.robot.carried_points(self.attached.points, self.data)

    def _setup(self, attached: AttachedObject | None) -> None:
        """Fields, thresholds and the allowances of the snapshot's contacts."""
        if attached is not None and attached.label not in self.grid.names:
            raise KeyError(f"attached object {attached.label!r} is not an object of the grid {list(self.grid.names)}")
        self.attached = attached
        carried = {attached.label} if attached is not None else set()
        arm_ignore = carried | (self.ignore_objects if self.ignore_scope == "all" else set())
        self._arm_field = self.grid.field(arm_ignore)
        self._grip_field = self.grid.field(carried | self.ignore_objects)
        self._clear = self.margin + self.grid.voxel / 2
        s = self.spheres
        self._point_thr = np.full(len(s.points), self._clear + s.surface_step / 2)
        self._point_grip = s.gripper[s.point_sphere]
        self._vert_thr = np.full(len(s.verts), -self.margin)
        n_att = 0 if attached is None else len(attached.points)
        self._att_thr = np.full(n_att, self._clear + self.grid.voxel / 2)
        self._att_plane_thr = np.full(n_att, -self.margin + self.grid.voxel / 2)
        self._allowed: dict[tuple[int, int], float] = {}
        if self.allow_initial_contacts:
            self._allow_initial()
        # Broad phase: a sphere is refined when one of its points could be too close. Half a voxel more covers
        # the interpolated field's departure from 1-Lipschitz.
        self._sphere_thr = np.array([
            s.radii[i] + np.max(self._point_thr[s.starts[i]:s.starts[i + 1]]) + self.grid.voxel / 2
            if s.starts[i + 1] > s.starts[i] else -np.inf for i in range(len(s.radii))])
        # A geom whose origin is higher than its hull radius plus its vertices' threshold cannot touch the plane.
        self._plane_clear = s.hull_radius + np.maximum.reduceat(self._vert_thr, s.vert_starts) - self._b

    def _allow_initial(self) -> None:
        """Contacts at the snapshot may get ``initial_slack`` deeper: lower those thresholds."""
        slack = self.initial_slack
        d = self._measure(self.q_snapshot)
        for key in ("_point_thr", "_vert_thr", "_att_thr", "_att_plane_thr"):
            thr, d0 = getattr(self, key), d[key]
            setattr(self, key, np.where(d0 < thr, np.minimum(thr, d0 - slack), thr))
        for g1, g2, dist in self._self_contacts():
            self._allowed[(g1, g2)] = min(self._allowed.get((g1, g2), np.inf), dist)

    # --- checking --------------------------------------------------------------------------------------------
    def _pose(self, q: np.ndarray) -> None:
        self.data.qpos[self._arm] = q
        mujoco.mj_kinematics(self.model, self.data)

    def _distances(self, pts: np.ndarray, grip: np.ndarray) -> np.ndarray:
        out = np.empty(len(pts))
        if self._arm_field is self._grip_field:
            return self._arm_field(pts)
        if grip.any():
            out[grip] = self._grip_field(pts[grip])
        if not grip.all():
            out[~grip] = self._arm_field(pts[~grip])
        return out

    def _measure(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every clearance at ``q`` (all surface points, no early exit): for the snapshot and :meth:`collisions`."""
        self._pose(q)
        s = self.spheres
        pts, _ = s.sphere_points(self.data, np.arange(len(s.radii)))
        heights = s.vert_heights(self.data, self._a, self._b)
        att = self.attached_points(q)
        return {
            "_point_thr": self._distances(pts, self._point_grip),
            "_vert_thr": heights,
            "_att_thr": self._grip_field(att) if len(att) else np.zeros(0),
            "_att_plane_thr": att @ self._a + self._b,
        }

    def _self_contacts(self) -> list[tuple[int, int, float]]:
        """Penetrating contacts between robot geoms in ``self.data`` (after :meth:`_pose`), as (g1 < g2, dist)."""
        d = self.data
        mujoco.mj_collision(self.model, d)
        out = []
        for i in range(d.ncon):
            if d.contact.dist[i] < 0:
                g1, g2 = sorted((int(d.contact.geom[i, 0]), int(d.contact.geom[i, 1])))
                out.append((g1, g2, float(d.contact.dist[i])))
        return out

    def is_valid(self, q: np.ndarray) -> bool:
        """True when the arm configuration ``q`` ((7,) radians) is within limits and collision-free."""
        self.n_checks += 1
        q = np.asarray(q, dtype=float)
        if np.any(q < self._lo) or np.any(q > self._hi):
            return False
        self._pose(q)
        s = self.spheres
        if np.any(self.data.geom_xpos[s.hull_geoms] @ self._a < self._plane_clear) and np.any(
                s.vert_heights(self.data, self._a, self._b) < self._vert_thr):
            return False
        near = np.flatnonzero(self._distances(s.centres_world(self.data), s.gripper) < self._sphere_thr)
        if len(near):
            pts, idx = s.sphere_points(self.data, near)
            if np.any(self._distances(pts, self._point_grip[idx]) < self._point_thr[idx]):
                return False
        if self.attached is not None:
            b = self.robot.hand_body
            att = self.attached.points @ self.data.xmat[b].reshape(3, 3).T + self.data.xpos[b]
            if np.any(att @ self._a + self._b < self._att_plane_thr) or np.any(
                    self._grip_field(att) < self._att_thr):
                return False
        for g1, g2, dist in self._self_contacts():
            d0 = self._allowed.get((g1, g2))
            if d0 is None or dist < d0 - self.initial_slack:
                return False
        return True

    def is_segment_valid(self, qa: np.ndarray, qb: np.ndarray, resolution: float = 0.02) -> bool:
        """True when every configuration on the straight joint-space segment ``qa`` -> ``qb`` ((7,) radians) is
        valid, checked at points no more than ``resolution`` radians apart in every joint (both ends included)."""
        return self.is_path_valid(np.stack([np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)]), resolution)

    def is_path_valid(self, path: np.ndarray, resolution: float = 0.02) -> bool:
        """True when the piecewise-linear joint path ``path`` ((T, 7) radians) is valid at ``resolution``."""
        return all(self.is_valid(q) for q in densify(np.asarray(path, dtype=float).reshape(-1, 7), resolution))

    def collisions(self, q: np.ndarray) -> list[tuple[str, str, float]]:
        """Why ``q`` is invalid: (robot geom or carried object, what it touches, signed distance m, negative =
        deeper than allowed), one per offender; ``("joint<i>", "limit", excess rad)`` for a joint limit."""
        q = np.asarray(q, dtype=float)
        out = [(f"joint{i + 1}", "limit", float(max(self._lo[i] - q[i], q[i] - self._hi[i])))
               for i in range(7) if q[i] < self._lo[i] or q[i] > self._hi[i]]
        d = self._measure(q)
        s, m = self.spheres, self.model
        geom_of = {"_point_thr": s.point_geom, "_vert_thr": s.vert_geom}
        what = {"_point_thr": "perceived occupied space", "_vert_thr": "the table plane",
                "_att_thr": "perceived occupied space", "_att_plane_thr": "the table plane"}
        for key, gap in d.items():
            excess = gap - getattr(self, key)
            seen: set[str] = set()
            for i in np.flatnonzero(excess < 0):
                name = m.geom(int(geom_of[key][i])).name if key in geom_of else f"held {self.attached.label}"
                if name not in seen:
                    seen.add(name)
                    out.append((name, what[key], float(excess[i])))
        for g1, g2, dist in self._self_contacts():
            d0 = self._allowed.get((g1, g2))
            if d0 is None or dist < d0 - self.initial_slack:
                out.append((m.geom(g1).name, m.geom(g2).name, dist))
        return out
