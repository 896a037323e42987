"""The values that pass between HiWE's stages.

Every stage takes and returns one of these frozen dataclasses; no stage reaches around its neighbour.

Conventions (the whole package keeps them):

- **World frame = robot base frame.** Metres; x forward (away from the robot, towards the front camera),
  y to the robot's left, z up. The table top is the plane z = 0. Every 3D point a planner sees is in it.
- **Images.** Pixel coordinates (u, v): origin at the top-left corner of the top-left pixel's centre, u = column
  (to the right), v = row (down). Arrays are indexed ``image[v, u]``. Normalised coordinates are u / W, v / H.
- **Cameras.** Intrinsics ``K`` is the 3x3 OpenCV matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; extrinsics
  ``T_world_camera`` is the 4x4 camera-to-world transform of an OpenCV camera (x right, y down, z = viewing
  direction). MuJoCo's camera frame (looking along -z, y up) is converted in :mod:`hiwe.sim.cameras` only.
- **Depth.** float32 metres along the camera's z axis (not ray length); invalid = NaN, never 0.
- **Quaternions.** (w, x, y, z), MuJoCo's order, everywhere; rotations as 3x3 matrices where possible.
- **Gripper orientation.** A gripper pose's rotation has columns (x, y, z) = (finger-closing direction,
  z cross x, approach direction), as in M2T2/Contact-GraspNet. Its position is the tool centre point (TCP), the
  point midway between the fingertip pads.
- **Seeds.** One integer seed drives an episode (scene sampling, sensor noise, planner sampling).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from hiwe.errors import MalformedFrameError
from hiwe.stages import Stage as Stage  # re-exported: ``from hiwe.types import Stage`` keeps working

#: Entity names of the pointing-data generator's clutter objects start with this and a space ("clutter 0"; see
#: :class:`hiwe.sim.world.WorldConfig`): never an answer, a competitor in referring expressions.
CLUTTER_PREFIX = "clutter"


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class CameraFrame:
    """One RGB-D(-segmentation) image from one camera.

    Attributes:
        name: camera name (``front``, ``left_shoulder``, ``right_shoulder``, ``wrist``).
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32, metres along the camera z axis; NaN where invalid (no surface, out of range).
        K: (3, 3) float64 OpenCV intrinsics, pixels.
        T_world_camera: (4, 4) float64 camera-to-world transform (OpenCV camera axes).
        segmentation: (H, W) int32 instance ids, or None when not rendered. -1 = background / nothing.
        id_to_name: instance id -> entity name (task objects by their task name; ``table``; ``robot``).
    """

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    segmentation: np.ndarray | None = None
    id_to_name: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if np.ndim(self.depth) != 2:
            raise MalformedFrameError(f"camera {self.name}: depth must be (H, W), got shape {np.shape(self.depth)}")
        h, w = self.depth.shape
        if self.rgb.shape != (h, w, 3) or self.rgb.dtype != np.uint8:
            raise MalformedFrameError(
                f"camera {self.name}: rgb must be ({h}, {w}, 3) uint8, got {self.rgb.shape} {self.rgb.dtype}"
            )
        if self.depth.dtype != np.float32:
            raise MalformedFrameError(f"camera {self.name}: depth must be float32 metres, got {self.depth.dtype}")
        if self.K.shape != (3, 3) or self.T_world_camera.shape != (4, 4):
            raise MalformedFrameError(f"camera {self.name}: K must be 3x3 and T_world_camera 4x4")
        if self.segmentation is not None and self.segmentation.shape != (h, w):
            raise MalformedFrameError(f"camera {self.name}: segmentation must be ({h}, {w})")
        for a in (self.rgb, self.depth, self.K, self.T_world_camera, self.segmentation):
            if a is not None:
                _readonly(a)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.depth.shape[1], self.depth.shape[0]

    def mask(self, name: str) -> np.ndarray:
        """(H, W) bool mask of the entity called ``name`` (all False when absent or unsegmented)."""
        if self.segmentation is None:
            return np.zeros(self.depth.shape, dtype=bool)
        ids = [i for i, n in self.id_to_name.items() if n == name]
        return np.isin(self.segmentation, ids)


@dataclass(frozen=True)
class Observation:
    """What the agent sees at one instant.

    Attributes:
        cameras: camera name -> frame.
        instruction: the natural-language instruction.
        gripper_open: True when the gripper is open.
        tcp_position: (3,) current tool-centre-point position, world frame, metres.
        joint_positions: (7,) arm joint angles, radians.
        finger_width: measured opening between the fingers, metres (None when the robot does not report it).
    """

    cameras: dict[str, CameraFrame]
    instruction: str
    gripper_open: bool
    tcp_position: np.ndarray
    joint_positions: np.ndarray
    finger_width: float | None = None


@dataclass(frozen=True)
class ObjectPoints2D:
    """Image points per task-relevant object, as a pointer (PointVLM, oracle, ...) returns them.

    Attributes:
        camera: the camera whose image was pointed on.
        points: object name -> (N, 2) float64 pixel coordinates (u, v) in that camera's image.
        raw_text: the pointer's answer text, verbatim (``{object: (x, y), ...}``).
    """

    camera: str
    points: dict[str, np.ndarray]
    raw_text: str = ""


@dataclass(frozen=True)
class SceneObject:
    """One named object lifted to 3D.

    Attributes:
        name: object name as the pointer named it.
        points: (N, 3) world-frame points, metres (N >= 1).
        center: (3,) centre of the points' axis-aligned bounding box, metres.
        extent: (3,) size of that bounding box (max - min), metres.
        colors: (M, 3) uint8 RGB under the object's pointed pixels in the first pointed camera's image (each pixel
            rounded to the nearest; those outside the image left out; the pointer's order), or None when that
            camera's answer has none. M need not equal N: a point without depth keeps its colour, and the points
            of other cameras have none. HGM's colour reference.
    """

    name: str
    points: np.ndarray
    center: np.ndarray
    extent: np.ndarray
    colors: np.ndarray | None = None


@dataclass(frozen=True)
class Workspace:
    """Axis-aligned box the end effector must stay in, world frame, metres."""

    low: tuple[float, float, float] = (0.05, -0.45, 0.0)
    high: tuple[float, float, float] = (0.75, 0.45, 0.60)

    def outside_axis(self, p: np.ndarray, tol: float = 1e-9) -> int | None:
        """The first axis (0 = x, 1 = y, 2 = z) on which the (3,) point ``p`` (world frame, metres) lies outside
        the box grown by ``tol`` metres (a NaN coordinate counts as outside), or None when it lies inside."""
        p = np.asarray(p, dtype=float)
        for k in range(3):
            if not self.low[k] - tol <= p[k] <= self.high[k] + tol:
                return k
        return None

    def contains(self, p: np.ndarray, tol: float = 1e-9) -> bool:
        """True when the (3,) point lies inside the box (borders included, grown by ``tol`` metres)."""
        return self.outside_axis(p, tol) is None


@dataclass(frozen=True)
class ImageView:
    """The image a pointer pointed in, with what is needed to lift pixels: for planners that plan in image
    coordinates (the ``2d`` planner ablation, :mod:`hiwe.planning.image2d`) and then lift their waypoints.

    Attributes:
        camera: the camera's name (``front`` by default).
        K: (3, 3) OpenCV intrinsics, pixels.
        T_world_camera: (4, 4) camera-to-world transform (OpenCV camera axes).
        depth: (H, W) float32 metres along the camera z axis; NaN where invalid.
        points: object name -> (N, 2) float64 pixel coordinates (u, v), the pointer's points, in its order.
    """

    camera: str
    K: np.ndarray
    T_world_camera: np.ndarray
    depth: np.ndarray
    points: dict[str, np.ndarray]

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.depth.shape[1], self.depth.shape[0]


@dataclass(frozen=True)
class SceneDescription:
    """The textual 3D scene a planner reads, before it is written as text.

    Attributes:
        instruction: the instruction.
        objects: task-relevant objects, in the pointer's order.
        obstacles: (M, 3) world-frame points on other surfaces (table excluded), metres; may be empty.
        workspace: the end-effector workspace box.
        gripper_open: current gripper state.
        tcp_position: (3,) current tool-centre-point position, metres.
    """

    instruction: str
    objects: tuple[SceneObject, ...]
    obstacles: np.ndarray
    workspace: Workspace
    gripper_open: bool
    tcp_position: np.ndarray

    def object(self, name: str) -> SceneObject:
        """The object called ``name``; KeyError listing the known names otherwise."""
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object {name!r} in the scene; known: {[o.name for o in self.objects]}")


@dataclass(frozen=True)
class ImageScene(SceneDescription):
    """A scene description together with the pointed image it was lifted from, for planners that declare they
    read it (``Planner.reads_image``: the ``2d`` planner ablation, :mod:`hiwe.planning.image2d`, and the rules
    planner's skills that correct for where the camera saw the points from). Built by
    :func:`hiwe.geometry.image_view.image_scene`; every other planner gets the plain :class:`SceneDescription`.

    Attributes:
        view: the first pointed camera's K, T_world_camera and depth with that camera's 2D points (the other
            attributes are those of :class:`SceneDescription`).
    """

    view: ImageView


class GripperCommand(str, Enum):
    """A discrete gripper action."""

    OPEN = "open"
    CLOSE = "close"


@dataclass(frozen=True)
class Waypoint:
    """An end-effector target.

    Attributes:
        position: (3,) TCP position, world frame, metres.
        approach: (3,) unit approach direction (gripper z axis), world frame, or None to keep the current one.
        yaw_deg: rotation of the finger-closing axis about the approach axis, degrees (see
            :func:`hiwe.geometry.rotations.gripper_rotation`), or None to keep the current one. Only
            meaningful together with ``approach``.
        linear: move the TCP along a straight line (contact with movable objects allowed: pushing, final
            approach), instead of a collision-free joint-space path.
        grasp: name of the object this waypoint grasps (the next step closes the gripper on it); HGM may
            refine the pose of such a waypoint.
    """

    position: np.ndarray
    approach: np.ndarray | None = None
    yaw_deg: float | None = None
    linear: bool = False
    grasp: str | None = None


PlanStep = Waypoint | GripperCommand


@dataclass(frozen=True)
class Plan:
    """A planner's output: waypoints interleaved with gripper commands (at most 20 waypoints).

    Attributes:
        steps: the steps, executed in order.
        raw_text: the text the plan was parsed from (verbatim).
    """

    steps: tuple[PlanStep, ...]
    raw_text: str = ""

    @property
    def waypoints(self) -> list[Waypoint]:
        """The waypoint steps, in order."""
        return [s for s in self.steps if isinstance(s, Waypoint)]


@dataclass(frozen=True)
class Grasp:
    """A selected grasp.

    Attributes:
        pose: (4, 4) gripper pose in the world frame: rotation columns (closing, z x closing, approach), origin
            at the TCP (midway between the fingertip pads), metres.
        width: finger opening at contact, metres.
        score: selection score (lower is better: distance of the grasp centre to the object centre, metres).
        object_name: the object grasped.
        n_candidates: candidates generated before filtering.
        n_collision_free: candidates left after the collision filter.
    """

    pose: np.ndarray
    width: float
    score: float
    object_name: str
    n_candidates: int = 0
    n_collision_free: int = 0


@dataclass(frozen=True)
class Trajectory:
    """A joint-space path for the arm.

    Attributes:
        q: (T, 7) arm joint positions, radians; q[0] is the start.
        planner: how it was made (``linear-joint``, ``rrtconnect`` or ``linear-cartesian``).
        planning_time_s: wall time spent planning, seconds.
    """

    q: np.ndarray
    planner: str
    planning_time_s: float = 0.0
