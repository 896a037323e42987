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
  x axis, or y with ``closing_axis="y"``), against the scene less the pointed objects: the planner brings the
  gripper near those by design (a pre-grasp beside a drawer front), and must keep it clear of everything else;
- a ``close`` takes hold of the pointed object with the most cloud points between the fingers (at least
  :data:`MIN_HELD_POINTS`), with the unlabelled points joined to it close by (:data:`ATTACH_STEP`,
  :data:`ATTACH_REACH`: parts of it the segmentation missed): its points leave the scene and ride with the TCP,
  and must stay ``gripper_clearance`` from the rest of it; the fingers then stand at that object's width. An
  ``open`` puts them back into the scene where the TCP left them, and the fingers at the open width. A close with
  nothing between the fingers holds nothing.

Linear moves (approaches, lifts, pulls: the planner's contacts by design) check the links only; near a grasp it is
HGM's collision filter that checks the gripper. Not modelled: a held object that swings or slips, and parts of the
scene the camera does not see. Frames: the arm's base frame, metres.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from hiwe.errors import MotionPlanningError
from hiwe.real.kinematics import PiperKinematics
from hiwe.real.twin_model import LINK_RADII
from hiwe.types import GripperCommand

#: Radius of each checked segment, metres: base -> frame 1 (the base cylinder), then frame i -> frame i + 1.
SEGMENT_RADII = (0.06, *LINK_RADII[:5])
#: :meth:`PathChecker.collision`'s part numbers beyond the arm's segments (1 = the base, 2 .. 6 = links 1 .. 5).
GRIPPER, CARRIED = len(SEGMENT_RADII) + 1, len(SEGMENT_RADII) + 2
#: A close holds an object only with at least this many of its points between the fingers.
MIN_HELD_POINTS = 3
#: The gripper's and the carried object's clearance on free-space moves, metres: one 4 mm voxel of the sensor
#: world's cloud.
GRIPPER_CLEARANCE = 0.004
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
            checked.
        closing_axis: the TCP frame's axis the fingers close along (``x`` or ``y``, as the motion config's).
        open_width: the fingers' opening after an ``open`` (and at the start), metres.
        close_width: their opening after a ``close`` that holds nothing, metres.
        gripper_clearance: how far the gripper and the carried object must stay from the scene on free-space moves,
            metres (less than the links': a pre-grasp stands close to its object by design).
    """

    def __init__(self, obstacles: np.ndarray, kinematics: PiperKinematics | None = None,
                 clearance: float = 0.01, *, objects: dict[str, np.ndarray] | None = None, gripper="piper",
                 closing_axis: str = "x", open_width: float = 0.07, close_width: float = 0.0,
                 gripper_clearance: float = GRIPPER_CLEARANCE) -> None:
        if gripper == "piper":
            from hiwe.real.grasping import PIPER_GRIPPER

            gripper = PIPER_GRIPPER
        self.points = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.kin = kinematics or PiperKinematics()
        self.clearance = float(clearance)
        self.gripper_clearance = float(gripper_clearance)
        self.gripper = gripper
        self.to_gripper = _TO_GRIPPER[closing_axis]
        self.open_width, self.close_width = float(open_width), float(close_width)
        self.labels = np.full(len(self.points), -1, dtype=int)
        self.object_names = list(objects or {})
        if objects and len(self.points):
            tree = cKDTree(self.points)
            for k, name in enumerate(self.object_names):
                pts = np.asarray(objects[name], dtype=float).reshape(-1, 3)
                if len(pts):
                    d, idx = tree.query(pts, distance_upper_bound=1e-6)
                    self.labels[idx[np.isfinite(d)]] = k
        self.reset()

    # --- state along a plan ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the scene as observed: nothing held, the fingers open."""
        self._in_scene = np.ones(len(self.points), dtype=bool)
        self._placed: list[np.ndarray] = []  # released objects, world frame
        self.width = self.open_width
        self.held: str | None = None
        self._carried = np.zeros((0, 3))  # the held object's points, TCP frame
        self._rebuild()

    def _rebuild(self) -> None:
        self._scene = np.concatenate([self.points[self._in_scene], *self._placed])
        self.tree = cKDTree(self._scene) if len(self._scene) else None
        self._others = self.points[self._in_scene & (self.labels < 0)]  # what the gripper must not come near
        self._others_tree = cKDTree(self._others) if len(self._others) else None

    def grasp(self, q: np.ndarray) -> str | None:
        """A ``close`` at joints ``q``: the pointed object with the most points between the fingers is held (see
        the module docstring). Returns its name, or None when nothing is."""
        T = self.kin.fk(q)
        self.held, self._carried, self.width = None, np.zeros((0, 3)), self.close_width
        if not self.object_names or self.gripper is None:
            return None
        g = self.gripper
        local = (self.points - T[:3, 3]) @ T[:3, :3] @ self.to_gripper.T
        between = ((np.abs(local[:, 0]) <= self.open_width / 2 + 0.005)
                   & (np.abs(local[:, 1]) <= g.finger_half_width + 0.01)
                   & (local[:, 2] >= g.finger_base_z - 0.005) & (local[:, 2] <= g.finger_tip + 0.005)
                   & self._in_scene & (self.labels >= 0))
        counts = np.bincount(self.labels[between], minlength=len(self.object_names))
        if counts.max(initial=0) < MIN_HELD_POINTS:
            return None
        k = int(np.argmax(counts))
        mine = self._attached((self.labels == k) & self._in_scene)
        self.width = float(min(self.open_width, 2 * np.abs(local[between & (self.labels == k), 0]).max()))
        self._carried = (self.points[mine] - T[:3, 3]) @ T[:3, :3]
        self._in_scene &= ~mine
        self.held = self.object_names[k]
        self._rebuild()
        return self.held

    def _attached(self, held: np.ndarray) -> np.ndarray:
        """``held`` (N,) bool and the unlabelled scene points joined to it: within :data:`ATTACH_STEP` of it, step
        by step, inside its bounding box grown by :data:`ATTACH_REACH` (the part of the object its segmentation
        left out; a cabinet behind a handle stays, beyond the reach)."""
        lo, hi = self.points[held].min(axis=0) - ATTACH_REACH, self.points[held].max(axis=0) + ATTACH_REACH
        cand = np.flatnonzero(self._in_scene & (self.labels < 0)
                              & np.all((self.points >= lo) & (self.points <= hi), axis=1))
        out = held.copy()
        if not len(cand):
            return out
        tree, front = cKDTree(self.points[cand]), self.points[held]
        taken = np.zeros(len(cand), dtype=bool)
        while len(front):
            near = {j for js in tree.query_ball_point(front, ATTACH_STEP) for j in js}
            new = np.array(sorted(j for j in near if not taken[j]), dtype=int)
            taken[new] = True
            front = self.points[cand[new]]
        out[cand[taken]] = True
        return out

    def release(self, q: np.ndarray) -> None:
        """An ``open`` at joints ``q``: a held object stays where the TCP puts it (back in the scene), the fingers
        open."""
        if len(self._carried):
            T = self.kin.fk(q)
            self._placed.append(self._carried @ T[:3, :3].T + T[:3, 3])
            self._rebuild()
        self.held, self._carried, self.width = None, np.zeros((0, 3)), self.open_width

    # --- checks -------------------------------------------------------------------------------------------
    def collision(self, q: np.ndarray, free: bool = True) -> tuple[int, float, np.ndarray] | None:
        """The first part at joints ``q`` (6,) radians nearer an obstacle than the clearance: (part, distance to its
        surface in metres, the obstacle point), or None. Parts: 1 = the base, 2 = link 1, ..., then
        :data:`GRIPPER` and :data:`CARRIED` (checked only when ``free``: a free-space move)."""
        if self.tree is None:
            return None
        origins = [np.zeros(3)] + [F[:3, 3] for F in self.kin.frames(q)[:6]]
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
        T = self.kin.fk(q)
        if self.gripper is not None:
            hit = self._gripper_hit(T)
            if hit is not None:
                return hit
        if len(self._carried):
            world = self._carried @ T[:3, :3].T + T[:3, 3]
            d, idx = self.tree.query(world, distance_upper_bound=self.gripper_clearance)
            k = int(np.argmin(d))
            if np.isfinite(d[k]):
                return CARRIED, float(d[k]), self._scene[idx[k]]
        return None

    def _gripper_hit(self, T: np.ndarray) -> tuple[int, float, np.ndarray] | None:
        g = dataclasses.replace(self.gripper, open_width=self.width, contact_tolerance=0.0, margin=0.0)
        low0, high0 = g.boxes(np.array([self.width]))
        c = self.gripper_clearance
        low, high = low0[0] - c, high0[0] + c
        # the fingers' inner faces are not grown: what stands between the open fingers (an object just let go, one
        # about to be grasped) is no collision unless a finger sweeps into it (GripperModel's box order: tip +x,
        # tip -x, root +x, root -x, then the hand boxes)
        low[[0, 2], 0], high[[1, 3], 0] = low0[0, [0, 2], 0], high0[0, [1, 3], 0]
        if self._others_tree is None:
            return None
        near = self._others_tree.query_ball_point(T[:3, 3], g.reach() + c)
        if not near:
            return None
        pts = self._others[near]
        local = (pts - T[:3, 3]) @ T[:3, :3] @ self.to_gripper.T
        inside = np.any(np.all((local[:, None, :] >= low) & (local[:, None, :] <= high), axis=2), axis=1)
        if not inside.any():
            return None
        k = int(np.flatnonzero(inside)[0])
        return GRIPPER, 0.0, pts[k]

    def check(self, path: np.ndarray, free: bool = False) -> None:
        """Refuse a joint path (N, 6) radians whose any point collides, in the present state (before anything
        moves); ``free``: a free-space move (the gripper and the carried object checked too).

        Raises:
            MotionPlanningError: naming the path point, the part and the obstacle point.
        """
        path = np.atleast_2d(np.asarray(path, dtype=float))
        for n, q in enumerate(path):
            hit = self.collision(q, free)
            if hit is not None:
                part, gap, p = hit
                raise MotionPlanningError(
                    f"path point {n + 1} of {len(path)}: {part_name(part)} (arm segment {part}) comes "
                    f"{gap * 100:.1f} cm from the scene at {np.round(p, 3).tolist()} m (clearance "
                    f"{self.clearance * 100:.1f} cm): nothing was sent")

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
                    (self.release if step is GripperCommand.OPEN else self.grasp)(q)
                    continue
                try:
                    self.check(step, free=not lin)
                except MotionPlanningError as e:
                    held = f", holding {self.held}" if self.held else ""
                    raise MotionPlanningError(f"move {n + 1} of the plan{held}: {e}") from None
                q = np.asarray(step, dtype=float)[-1]
        finally:
            self.reset()


__all__ = ["ATTACH_REACH", "ATTACH_STEP", "CARRIED", "GRIPPER", "GRIPPER_CLEARANCE", "MIN_HELD_POINTS",
           "SEGMENT_RADII", "PathChecker", "part_name"]
