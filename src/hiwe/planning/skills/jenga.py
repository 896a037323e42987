"""Rules skills ``jenga_pull`` (Play_jenga: take the protruding block out) and ``jenga_insert`` (Insert_block: push
it back in).

Both read two scene objects: the protruding block (a name with ``block`` / ``brick``) and the tower (``tower``).

- **The brick's axis.** The tower is a box: its points, lifted from the pointer's points on its silhouette, lie on
  its footprint's outline, so the footprint's orientation is fitted to them
  (:func:`~hiwe.planning.skills._tabletop.rectangle_orientation`). The brick sticks out of one of the tower's
  sides along that side's normal: of the four side normals the one nearest to the direction from the tower's
  centre to the brick's centre is its axis ``u`` (pointing out of the tower).
- **The brick.** Its line is the middle of its points across ``u`` (shifted away from the camera by half the
  depth a pointer's points keep inside an outline, when the scene carries the pointed camera's view: the side
  facing the camera is seen down to its side face, the far one only as the top face's edge); its outer end the
  farthest of its points along ``u``; its height the middle of its points' heights, at most 1.5 cm under their
  top (a brick lying in a layer). The tower's face is the farthest of the tower's points along ``u``.
- **Pull** (``jenga_pull``): open; a pre-grasp 5 cm beyond the brick's end; a grasp (``grasp=``, HGM refines it)
  3 cm inside the end, the gripper pointing back along the axis and pitched 30 degrees down (reachable from the
  robot's side of the tower), the fingers closing horizontally across the brick; close; a straight pull of
  0.16 m along ``u``.
- **Push** (``jenga_insert``): close; the closed fingertips 5 cm beyond the brick's end, pitched only 10 degrees
  (a steeper push presses the brick down and wedges it under the layer above), 1.5 cm under the brick's top (the
  end face's middle for a brick up to 3 cm thick); a straight push until they are 2 mm short of the tower's face;
  back off 8 cm.
"""

from __future__ import annotations

import numpy as np

from hiwe.errors import PlanningError
from hiwe.geometry.image_view import view_of
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import find_object, move, rectangle_orientation, snap_direction, words
from hiwe.types import ImageView, SceneDescription, SceneObject

_Z = np.array([0.0, 0.0, 1.0])
PITCH_DEG = 30.0


def _tip(pitch_deg: float) -> float:
    """How far the closed fingertips' leading edge is ahead of the TCP along the brick's axis (1.3 cm ahead along
    the approach, 1 cm half-width), at a pitch (degrees below horizontal)."""
    return 0.013 * np.cos(np.deg2rad(pitch_deg)) + 0.01 * np.sin(np.deg2rad(pitch_deg))

_JENGA = {"jenga", "tower", "protruding"}
_INSERT = {"insert", "into", "flush"}
#: How far inside an object's outline a pointer's points typically lie, pixels (the oracle erodes masks by 2 px
#: and samples pixel centres).
OUTLINE_INSET_PX = 2.5
_PULL = {"play", "take", "remove", "out", "pull", "extract", "slide", "withdraw"}


class _Brick:
    """The brick's geometry from the scene (world frame, metres)."""

    def __init__(self, brick: SceneObject, tower: SceneObject, view: ImageView | None = None) -> None:
        bp = np.asarray(brick.points, dtype=float).reshape(-1, 3)
        tp = np.asarray(tower.points, dtype=float).reshape(-1, 3)
        if len(tp) < 3:
            raise PlanningError(f"rules planner: {len(tp)} points on {tower.name!r} cannot give its orientation")
        rough = np.asarray(brick.center, dtype=float)[:2] - np.asarray(tower.center, dtype=float)[:2]
        if np.linalg.norm(rough) < 1e-3:
            raise PlanningError(f"rules planner: {brick.name!r} is not beside {tower.name!r}; no axis to pull along")
        self.u = snap_direction(rough, rectangle_orientation(tp[:, :2]))
        self.n = np.cross(_Z, self.u)
        across = bp @ self.n
        self.end = float((bp @ self.u).max())
        self.face = float((tp @ self.u).max())
        top, bottom = float(bp[:, 2].max()), float(bp[:, 2].min())
        self.top = top
        self.z = max((top + bottom) / 2, top - 0.015)
        mid = (across.max() + across.min()) / 2
        if view is not None:
            # The side facing the camera is seen down to its side face, whose points lie on the brick's edge; the
            # far side only as the top face's edge, and pointed points stay inside an outline (the oracle's by
            # ~2 px): shift the line away from the camera's side by half of that, in metres at the brick's depth.
            cam = np.asarray(view.T_world_camera, dtype=float)
            c = np.asarray(brick.center, dtype=float)
            depth = float((np.linalg.inv(cam) @ np.r_[c, 1.0])[2])
            if depth > 0:
                near = np.sign(self.n @ (cam[:3, 3] - c))
                mid -= near * OUTLINE_INSET_PX / 2 * depth / float(view.K[0, 0])
        self.line = self.n * mid  # a point of the brick's centre line (xy)

    def at(self, along: float) -> np.ndarray:
        """The point on the brick's centre line ``along`` metres along the axis, at the brick's height."""
        p = self.line + self.u * along
        return np.array([p[0], p[1], self.z])

    def approach(self, pitch_deg: float = PITCH_DEG) -> np.ndarray:
        c, s = np.cos(np.deg2rad(pitch_deg)), np.sin(np.deg2rad(pitch_deg))
        return -self.u * c - _Z * s


def _objects(scene: SceneDescription) -> tuple[SceneObject, SceneObject]:
    return find_object(scene, {"block", "brick"}, "jenga block"), find_object(scene, {"tower"}, "jenga tower")


def _is_jenga(instruction: str, scene: SceneDescription) -> bool:
    w = set(words(instruction))
    names = {x for o in scene.objects for x in words(o.name)}
    return bool(w & _JENGA) and "tower" in names and bool(names & {"block", "brick"})


def _is_insert(instruction: str) -> bool:
    w = set(words(instruction))
    return bool(w & _INSERT) or ("push" in w and "in" in w)


class JengaPull:
    """Take the protruding block out of the jenga tower (see the module docstring)."""

    PULL = 0.16
    GRASP_INSIDE = 0.03

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """"play jenga", "take / remove / slide the protruding block out (of the jenga tower)"."""
        return _is_jenga(instruction, scene) and not _is_insert(instruction) and bool(
            set(words(instruction)) & _PULL)

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        brick, tower = _objects(scene)
        b = _Brick(brick, tower, view_of(scene))
        a = b.approach()
        g = b.at(b.end - self.GRASP_INSIDE)
        return [
            f"# the brick's axis (out of the tower) is ({b.u[0]:.3f}, {b.u[1]:.3f}); its end at {b.end:.3f} along it",
            "open",
            move(b.at(b.end + 0.05), approach=a, closing=b.n, note="5 cm beyond the brick's end, facing the tower"),
            move(g, approach=a, closing=b.n, linear=True, grasp=brick.name,
                 note=f"{self.GRASP_INSIDE:.2f} m inside the end, fingers across the brick"),
            "close",
            move(g + b.u * self.PULL, linear=True, note=f"pull {self.PULL:.2f} m straight out along the axis"),
        ]


class JengaInsert:
    """Push the protruding block back into the jenga tower (see the module docstring)."""

    STOP = 0.002
    PUSH_BELOW_TOP = 0.015
    PITCH_DEG = 10.0
    RETREAT = 0.08

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """"push / insert / slide the (protruding) block back into the (jenga) tower"."""
        return _is_jenga(instruction, scene) and _is_insert(instruction)

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        brick, tower = _objects(scene)
        b = _Brick(brick, tower, view_of(scene))
        if b.end <= b.face + self.STOP:
            raise PlanningError(f"rules planner: {brick.name!r} does not stick out of {tower.name!r}; nothing to push")
        a = b.approach(self.PITCH_DEG)
        tip = _tip(self.PITCH_DEG)
        # push the end face's middle (a push above it tilts the brick and wedges it under the layer above): 1.5 cm
        # under the brick's top, i.e. a brick at most 3 cm thick
        b.z = min(b.z, b.top - self.PUSH_BELOW_TOP)
        stop = b.at(b.face + self.STOP + tip)
        return [
            f"# the brick's axis (out of the tower) is ({b.u[0]:.3f}, {b.u[1]:.3f}); it sticks out "
            f"{b.end - b.face:.3f} m",
            "close",
            move(b.at(b.end + tip + 0.05), approach=a, closing=b.n, note="closed fingers 5 cm beyond the brick's end"),
            move(stop, linear=True, note=f"push until the fingertips are {self.STOP:.3f} m short of the tower's face"),
            move(stop + b.u * self.RETREAT, linear=True, note="back off"),
        ]


JENGA_PULL = JengaPull()
JENGA_INSERT = JengaInsert()
