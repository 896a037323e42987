"""Scene collision checks of the real arm's joint paths: its links, its gripper and what it carries against the
sensor world's obstacle cloud.

Every link from the base to the flange is a capsule between consecutive frame origins of the kinematic model
(:meth:`hiwe.real.kinematics.PiperKinematics.frames`; :data:`SEGMENT_RADII`, the twin's shapes: its base cylinder,
then :data:`hiwe.real.twin_model.LINK_RADII`). A path point collides when an obstacle point lies within a capsule
grown by ``clearance``. The obstacle cloud is the sensor world's arm-free cloud above the table
(:class:`hiwe.real.world.RealWorld`), the pointed objects included: the links never touch anything.

On free-space moves (waypoints not ``linear``) the gripper and what it carries are checked too:

- the gripper is HGM's box model of it (:data:`hiwe.real.grasping.PIPER_GRIPPER`: palm, wrist and the two fingers
  at their present opening), each box grown by ``gripper_clearance`` (:data:`GRIPPER_CLEARANCE`) except the fingers'
  inner faces (what stands between the fingers is not in their way), in the TCP frame (fingers closing along its
  x axis, or y with ``closing_axis="y"``), against the scene less the pointed objects, along the move but not within
  :data:`END_ZONE` of its start or goal: the planner brings the gripper next to things there by design (a pre-grasp
  beside a drawer front and its cabinet), and the sweep between is what nothing else checks;
- a ``close`` takes hold of the pointed object with the most cloud points between the fingers (at least
  :data:`MIN_HELD_POINTS`), with the unlabelled points joined to it close by (:data:`ATTACH_STEP`,
  :data:`ATTACH_REACH`: parts of it the segmentation missed): its points leave the scene and ride with the TCP,
  and must stay ``gripper_clearance`` from the rest of it (less the :data:`SEAM` where it stood against it) and
  above the table; the fingers then stand at that object's width. An ``open`` puts its points back into the scene
  where the TCP left them (a later close can take hold of it again), and the fingers at the open width. A close
  with nothing between the fingers holds nothing. With the table plane (``table_height``) no gripper box reaches
  below the table.

Linear moves (approaches, lifts, pulls: the planner's contacts by design) check the links only; near a grasp it is
HGM's collision filter that checks the gripper. Not modelled: a held object that swings or slips, and parts of the
scene the camera does not see. Frames: the arm's base frame, metres.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from hiwe.errors import MotionPlanningError
from hiwe.geometry.camera import transform_points
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.twin_model import LINK_RADII
from hiwe.types import GripperCommand

#: Radius of each checked segment, metres: base -> frame 1 (the base cylinder), then frame i -> frame i + 1.
SEGMENT_RADII = (0.06, *LINK_RADII[:5])
#: :meth:`PathChecker.collision`'s part numbers beyond the arm's segments (1 = the base, 2 .. 6 = links 1 .. 5).
GRIPPER, CARRIED = len(SEGMENT_RADII) + 1, len(SEGMENT_RADII) + 2
#: On a free-space move the gripper is not checked where the TCP is within this of the move's start or goal, metres:
#: those poses are the planner's, next to an object on purpose (a pre-grasp beside a cabinet, a carry's start just
#: above where the object stood); the sweep between them is what nothing else checks.
END_ZONE = 0.03
#: A close holds an object only with at least this many of its points between the fingers.
MIN_HELD_POINTS = 3
#: The gripper's and the carried object's clearance on free-space moves, metres: one 4 mm voxel of the sensor
#: world's cloud.
GRIPPER_CLEARANCE = 0.004
#: Obstacle points within this of a pointed object's cloud are that object's, metres (the sensor world's 4 mm voxels:
#: an object's cloud may hold voxel means and lifted seed points that are not points of the obstacle cloud).
LABEL_RADIUS = 0.004
#: While an object is held, the points that were this near it at the grasp (where it stood against the rest, a
#: patch of a neighbouring surface taken with it) are not obstacles of the carried object, metres.
SEAM = 0.015
#: A held object also takes the unlabelled points joined to it (gaps up to ATTACH_STEP) within ATTACH_REACH of its
#: points' bounding box, metres: its own points that the segmentation gave to no object.
ATTACH_STEP, ATTACH_REACH = 0.012, 0.03


def part_name(part: int) -> str:
    """What :meth:`PathChecker.collision`'s part number names ("the base", "link 2", "the gripper", ...)."""
    if part == 1:
        return "the base"
    if part == GRIPPER:
        return "the gripper"
    if part == CARRIED:
        return "the carried object"
    return f"link {part - 1}"


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


#: The TCP frame to the gripper frame (x = closing axis) for each ``closing_axis``.
_TO_GRIPPER = {"x": np.eye(3), "y": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])}


class PathChecker:
    """Checks joint paths against an obstacle cloud (see the module docstring).

    Args:
        obstacles: (N, 3) obstacle points, metres.
        kinematics: the arm's model.
        clearance: how far every link must stay from every obstacle point, metres.
        objects: the pointed objects' clouds (name -> (M, 3), points of ``obstacles``): what a close can take hold
            of. None: nothing is ever held (a close only narrows the fingers).
        gripper: the gripper's box model (default :data:`hiwe.real.grasping.PIPER_GRIPPER`); None: the gripper is not
            checked and a close holds nothing (the links alone).
        closing_axis: the TCP frame's axis the fingers close along (``x`` or ``y``, as the motion config's).
        open_width: the fingers' opening after an ``open`` (and at the start), metres.
        close_width: their opening after a ``close`` that holds nothing, metres.
        gripper_clearance: how far the gripper and the carried object must stay from the scene on free-space moves,
            metres (less than the links': a pre-grasp stands close to its object by design).
        table_height: the fitted table plane's signed height of (N, 3) points, metres (the sensor world's
            ``plane.height``): no gripper box corner below it, the carried object ``gripper_clearance`` above it
            (the obstacle cloud leaves the table out). None: not checked.
    """

    def __init__(self, obstacles: np.ndarray, kinematics: PiperKinematics | None = None,
                 clearance: float = 0.01, *, objects: dict[str, np.ndarray] | None = None, gripper="piper",
                 closing_axis: str = "x", open_width: float = 0.07, close_width: float = 0.0,
                 gripper_clearance: float = GRIPPER_CLEARANCE,
                 table_height: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        if gripper == "piper":
            from hiwe.real.grasping import PIPER_GRIPPER

            gripper = PIPER_GRIPPER
        self.points = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.kin = kinematics or PiperKinematics()
        self.clearance = float(clearance)
        self.gripper_clearance = float(gripper_clearance)
        self.gripper = gripper
        self.table_height = table_height
        self.to_gripper = _TO_GRIPPER[closing_axis]
        self.open_width, self.close_width = float(open_width), float(close_width)
        self.labels = np.full(len(self.points), -1, dtype=int)
        self.object_names = list(objects or {})
        if objects and len(self.points):
            tree = cKDTree(self.points)
            for k, name in enumerate(self.object_names):
                pts = np.asarray(objects[name], dtype=float).reshape(-1, 3)
                if len(pts):  # an object's cloud may hold voxel means and seed points: every point near one
                    for idx in tree.query_ball_point(pts, LABEL_RADIUS):
                        self.labels[idx] = k
        self.reset()

    # --- state along a plan ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the scene as observed: nothing held, the fingers open."""
        self._pos = self.points.copy()  # where each point is now (a released object's where it was put)
        self._in_scene = np.ones(len(self.points), dtype=bool)
        self._seam = np.zeros(len(self.points), dtype=bool)  # where the held object touched the rest at its grasp
        self._set_width(self.open_width)
        self.held: str | None = None
        self._mine = np.zeros(len(self.points), dtype=bool)
        self._carried = np.zeros((0, 3))  # the held object's points, TCP frame
        self._rebuild()

    def _rebuild(self) -> None:
        self._scene = self._pos[self._in_scene]
        self.tree = cKDTree(self._scene) if len(self._scene) else None
        self._others = self._pos[self._in_scene & (self.labels < 0)]  # what the gripper must not come near
        self._others_tree = cKDTree(self._others) if len(self._others) else None
        rest = self._pos[self._in_scene & ~self._seam]  # what the carried object must not come near
        self._rest_tree = cKDTree(rest) if len(rest) else None
        self._rest = rest

    def grasp(self, q: np.ndarray) -> str | None:
        """A ``close`` at joints ``q``: the pointed object with the most points between the fingers is held (see
        the module docstring). Returns its name, or None when nothing is (a close while holding keeps holding)."""
        if self.held is not None:
            return self.held
        T = self.kin.fk(q)
        self._carried = np.zeros((0, 3))
        self._set_width(self.close_width)
        if not self.object_names or self.gripper is None:
            return None
        g = self.gripper
        local = (self._pos - T[:3, 3]) @ T[:3, :3] @ self.to_gripper.T
        between = ((np.abs(local[:, 0]) <= self.open_width / 2 + 0.005)
                   & (np.abs(local[:, 1]) <= g.finger_half_width + 0.01)
                   & (local[:, 2] >= g.finger_base_z - 0.005) & (local[:, 2] <= g.finger_tip + 0.005)
                   & self._in_scene & (self.labels >= 0))
        counts = np.bincount(self.labels[between], minlength=len(self.object_names))
        if counts.max(initial=0) < MIN_HELD_POINTS:
            return None
        k = int(np.argmax(counts))
        mine = self._attached((self.labels == k) & self._in_scene)
        self._set_width(float(min(self.open_width, 2 * np.abs(local[between & (self.labels == k), 0]).max())))
        self._carried = (self._pos[mine] - T[:3, 3]) @ T[:3, :3]
        self._in_scene &= ~mine
        self._mine = mine
        rest = np.flatnonzero(self._in_scene)
        if len(rest):
            d, _ = cKDTree(self._pos[mine]).query(self._pos[rest], distance_upper_bound=SEAM)
            self._seam[rest[np.isfinite(d)]] = True
        self.held = self.object_names[k]
        self._rebuild()
        return self.held

    def _attached(self, held: np.ndarray) -> np.ndarray:
        """``held`` (N,) bool and the unlabelled scene points joined to it: within :data:`ATTACH_STEP` of it, step
        by step, inside its bounding box grown by :data:`ATTACH_REACH` (the part of the object its segmentation
        left out; a cabinet behind a handle stays, beyond the reach)."""
        lo, hi = self._pos[held].min(axis=0) - ATTACH_REACH, self._pos[held].max(axis=0) + ATTACH_REACH
        cand = np.flatnonzero(self._in_scene & (self.labels < 0)
                              & np.all((self._pos >= lo) & (self._pos <= hi), axis=1))
        out = held.copy()
        if not len(cand):
            return out
        tree, front = cKDTree(self._pos[cand]), self._pos[held]
        taken = np.zeros(len(cand), dtype=bool)
        while len(front):
            near = {j for js in tree.query_ball_point(front, ATTACH_STEP) for j in js}
            new = np.array(sorted(j for j in near if not taken[j]), dtype=int)
            taken[new] = True
            front = self._pos[cand[new]]
        out[cand[taken]] = True
        return out

    def release(self, q: np.ndarray) -> None:
        """An ``open`` at joints ``q``: a held object stays where the TCP puts it (back in the scene, where a later
        close can take hold of it again), the fingers open."""
        if self.held is not None:
            T = self.kin.fk(q)
            self._pos[self._mine] = transform_points(T, self._carried)
            self._in_scene |= self._mine
            self._seam[:] = False
            self._rebuild()
        self.held, self._carried = None, np.zeros((0, 3))
        self._set_width(self.open_width)
        self._mine = np.zeros(len(self.points), dtype=bool)

    def follow(self, command: GripperCommand, q: np.ndarray) -> None:
        """A plan's gripper command at joints ``q``: :meth:`release` for ``open``, :meth:`grasp` for ``close``."""
        (self.release if command is GripperCommand.OPEN else self.grasp)(q)

    def _set_width(self, width: float) -> None:
        """The fingers' opening, metres, and the gripper's boxes at it (gripper frame, grown by the gripper
        clearance but for the fingers' inner faces; computed once per opening, not per path point)."""
        self.width = float(width)
        if self.gripper is None:
            return
        g = dataclasses.replace(self.gripper, open_width=self.width, contact_tolerance=0.0, margin=0.0)
        low0, high0 = g.boxes(np.array([self.width]))
        c = self.gripper_clearance
        low, high = low0[0] - c, high0[0] + c
        # the fingers' inner faces are not grown: what stands between the open fingers (an object just let go, one
        # about to be grasped) is no collision unless a finger sweeps into it (GripperModel's box order: tip +x,
        # tip -x, root +x, root -x, then the hand boxes)
        low[[0, 2], 0], high[[1, 3], 0] = low0[0, [0, 2], 0], high0[0, [1, 3], 0]
        corners = np.stack([np.where(np.array(bits, bool), high, low) for bits in np.ndindex(2, 2, 2)], axis=1)
        self._boxes = (low, high, corners.reshape(-1, 3), g.reach() + c * np.sqrt(3))

    # --- checks -------------------------------------------------------------------------------------------
    def end_points(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(2, 3) TCP positions at a move's start and goal joints (for :meth:`near_ends`)."""
        return np.array([self.kin.fk(start)[:3, 3], self.kin.fk(goal)[:3, 3]])

    def near_ends(self, q: np.ndarray, ends: np.ndarray | None) -> bool:
        """Whether the TCP at joints ``q`` lies within :data:`END_ZONE` of either of a move's end TCPs ``ends``
        (:meth:`end_points`); False without ends or without a gripper model."""
        if ends is None or self.gripper is None:
            return False
        return bool(np.min(np.linalg.norm(ends - self.kin.fk(q)[:3, 3], axis=1)) < END_ZONE)

    def path_collision(self, path: np.ndarray, start: np.ndarray, free: bool
                       ) -> tuple[int, int, float, np.ndarray] | None:
        """The first point of a move (``path`` (N, 6) from joints ``start``) that collides, as (point index, part,
        gap, obstacle point), or None; on a free-space move the gripper is checked away from its ends."""
        path = np.atleast_2d(np.asarray(path, dtype=float))
        ends = self.end_points(start, path[-1]) if free and self.gripper is not None else None
        for n, q in enumerate(path):
            hit = self.collision(q, free, gripper=not self.near_ends(q, ends))
            if hit is not None:
                return (n, *hit)
        return None

    def collision(self, q: np.ndarray, free: bool = True, gripper: bool = True
                  ) -> tuple[int, float, np.ndarray] | None:
        """The first part at joints ``q`` (6,) radians too near an obstacle (or, the gripper and the carried object,
        below the table): (part, distance to its surface in metres, the obstacle point), or None. Parts: 1 = the
        base, 2 = link 1, ..., then :data:`GRIPPER` and :data:`CARRIED` (checked only when ``free``: a free-space
        move; the gripper only with ``gripper``). A gripper hit's distance is 0 (the point is inside its grown
        boxes)."""
        frames = self.kin.frames(q)
        if self.tree is not None:
            origins = [np.zeros(3)] + [F[:3, 3] for F in frames[:6]]
            for i, (a, b) in enumerate(zip(origins[:-1], origins[1:])):
                r = SEGMENT_RADII[i] + self.clearance
                mid, half = (a + b) / 2, np.linalg.norm(b - a) / 2
                near = self.tree.query_ball_point(mid, half + r)
                if not near:
                    continue
                pts = self._scene[near]
                d = _segment_distances(pts, a, b)
                k = int(np.argmin(d))
                if d[k] < r:
                    return i + 1, float(d[k] - SEGMENT_RADII[i]), pts[k]
        if not free:
            return None
        T = frames[-1]  # the TCP (PiperKinematics.fk)
        if self.gripper is not None and gripper:
            hit = self._gripper_hit(T)
            if hit is not None:
                return hit
        if len(self._carried):
            world = transform_points(T, self._carried)
            if self.table_height is not None:
                h = self.table_height(world)
                k = int(np.argmin(h))
                if h[k] < self.gripper_clearance:
                    return CARRIED, float(h[k]), world[k]
            if self._rest_tree is not None:
                d, idx = self._rest_tree.query(world, distance_upper_bound=self.gripper_clearance)
                k = int(np.argmin(d))
                if np.isfinite(d[k]):
                    return CARRIED, float(d[k]), self._rest[idx[k]]
        return None

    def _gripper_hit(self, T: np.ndarray) -> tuple[int, float, np.ndarray] | None:
        low, high, corners, reach = self._boxes
        R = T[:3, :3] @ self.to_gripper.T  # gripper frame -> world
        if self.table_height is not None:  # no box corner below the table
            world = corners @ R.T + T[:3, 3]
            h = self.table_height(world)
            k = int(np.argmin(h))
            if h[k] < 0:
                return GRIPPER, float(h[k]), world[k]
        if self._others_tree is None:
            return None
        near = self._others_tree.query_ball_point(T[:3, 3], reach)
        if not near:
            return None
        pts = self._others[near]
        local = (pts - T[:3, 3]) @ R
        inside = np.any(np.all((local[:, None, :] >= low) & (local[:, None, :] <= high), axis=2), axis=1)
        if not inside.any():
            return None
        k = int(np.flatnonzero(inside)[0])
        return GRIPPER, 0.0, pts[k]

    def check(self, path: np.ndarray, free: bool = False, start: np.ndarray | None = None) -> None:
        """Refuse a joint path (N, 6) radians whose any point collides, in the present state (before anything
        moves); ``free``: a free-space move (the gripper, away from the move's ends, and the carried object checked
        too; ``start``: the move's start joints, default its first point).

        Raises:
            MotionPlanningError: naming the path point, the part and the obstacle point.
        """
        path = np.atleast_2d(np.asarray(path, dtype=float))
        found = self.path_collision(path, path[0] if start is None else start, free)
        if found is not None:
            n, *hit = found
            part, gap, p = hit
            where = f"{np.round(p, 3).tolist()} m"
            if part == GRIPPER:
                what = (f"the gripper reaches below the table at {where}" if gap < 0 else
                        f"the gripper comes within its {self.gripper_clearance * 100:.1f} cm clearance of the "
                        f"scene at {where}")
            elif part == CARRIED:
                what = (f"the carried object comes {gap * 100:.1f} cm from the scene at {where} (clearance "
                        f"{self.gripper_clearance * 100:.1f} cm, the table included)")
            else:
                what = (f"{part_name(part)} (arm segment {part}) comes {gap * 100:.1f} cm from the scene at {where} "
                        f"(clearance {self.clearance * 100:.1f} cm)")
            raise MotionPlanningError(f"path point {n + 1} of {len(path)}: {what}: nothing was sent")

    def check_steps(self, steps: list, linear: list[bool], q0: np.ndarray) -> None:
        """Check a prepared plan from joints ``q0``: its joint paths (free-space ones, ``linear`` False, with the
        gripper and the carried object) and its gripper commands (a close takes hold, an open lets go), from the
        scene as observed. Leaves the checker :meth:`reset`.

        Raises:
            MotionPlanningError: naming the move.
        """
        self.reset()
        q = np.asarray(q0, dtype=float)
        try:
            for n, (step, lin) in enumerate(zip(steps, linear, strict=True)):
                if isinstance(step, GripperCommand):
                    self.follow(step, q)
                    continue
                try:
                    self.check(step, free=not lin, start=q)
                except MotionPlanningError as e:
                    held = f", holding {self.held}" if self.held else ""
                    raise MotionPlanningError(f"move {n + 1} of the plan{held}: {e}") from None
                q = np.asarray(step, dtype=float)[-1]
        finally:
            self.reset()


__all__ = ["ATTACH_REACH", "ATTACH_STEP", "CARRIED", "END_ZONE", "GRIPPER", "GRIPPER_CLEARANCE", "LABEL_RADIUS",
           "MIN_HELD_POINTS", "SEAM", "SEGMENT_RADII", "PathChecker", "part_name"]
