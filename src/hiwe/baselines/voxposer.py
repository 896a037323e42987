"""VoxPoser (Huang et al. 2023) as a method of the evaluation harness: ``hiwe eval --method voxposer``.

The language model (the selected planner backend, as for CaP) writes one Python program, in the restricted
interpreter (:mod:`hiwe.baselines.interpreter`), that composes *value maps* over a voxel grid of the workspace and
hands them to ``execute``, once per sub-task ("move above the block", "grasp it", "lift it", ...):

- **perception (PRIVILEGED)**: ``detect(name)`` gives an object of the segmented point clouds (the simulator's
  instance segmentation on the ``front``, ``left_shoulder`` and ``right_shoulder`` RGB-D cameras, as VoxPoser's
  RLBench protocol): ``{'position': [i, j, k], 'aabb': [[i0, j0, k0], [i1, j1, k1]], 'occupancy_map': map}``
  in voxel indices (position: the voxel of the centre of the points' bounding box); ``get_objects()``;
  ``get_ee_position()`` (the gripper's voxel, following the executed sub-tasks); ``cm2index(cm, axis)``;
  ``grasp_yaw(name)`` (degrees: a top-down grasp closing across the object's narrowest horizontal side);
- **maps**: ``get_empty_affordance_map()`` (zeros: where to go, the highest value wins),
  ``get_empty_avoidance_map()`` (zeros: where not to pass, 0 to 1), ``get_empty_rotation_map()`` (NaN: the
  gripper's yaw in degrees at each voxel; NaN keeps it), ``get_empty_gripper_map()`` (NaN: 1 opens, 0 closes the
  gripper when the path reaches the voxel; NaN leaves it), ``get_empty_tilt_map()`` (NaN: degrees the gripper
  leans from pointing down toward ``(cos yaw, -sin yaw)``, across its fingers, to lean into a push; NaN keeps
  it), ``set_voxel_by_radius(map, [i, j, k], radius_cm, value)``; maps are numpy arrays of the grid's shape,
  indexed ``map[i, j, k]`` (x, y, z);
- **execute(affordance_map, avoidance_map=None, rotation_map=None, gripper_map=None, tilt_map=None)**: the
  planner of :class:`MapPlanner` follows the composed cost map from the gripper's voxel to the affordance's best
  voxels (A* on the 26-neighbour grid, each step's cost its length times ``1 + AVOIDANCE_WEIGHT * blurred
  avoidance``); the path is shortened by string pulling (straight segments that pass nothing costlier) into
  end-effector waypoints, the last at the exact centre of the affordance's best voxels, with the rotation and tilt
  maps' orientation and the gripper map's commands where the path reaches them. The first waypoint of the plan is
  reached by a collision-free joint-space motion, the rest by straight lines.

The waypoints of every ``execute`` become one plan (at most :data:`MAX_WAYPOINTS`) in the plan protocol, validated
and executed by the same IK + OMPL stack as HiWE's plans; a refused or failing program is fed back to the model.

Differences from the original: VoxPoser is a hierarchy of LMPs (a planner, a composer and one LMP per map) and
re-plans with fresh perception after each sub-task under an MPC; here one program writes every map of every
sub-task from the perception at the episode's start (so it cannot react to what its own motions did), the grid
is :data:`VOXEL_M` voxels over the workspace (VoxPoser: 100^3), there is no velocity map, the orientation is a yaw
and a lean (a rotation map and a tilt map) rather than a full rotation, and the path search is A* instead of VoxPoser's
greedy descent.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hiwe.baselines.cap import ProgramAgent, scene_of
from hiwe.baselines.interpreter import InterpreterLimits, run_program
from hiwe.baselines.objects import NOT_OBJECTS, ObjectState, points_state
from hiwe.baselines.program_planner import ProgramPlanner, extract_program
from hiwe.baselines.value_maps import (  # noqa: F401 - the map planner's names, re-exported
    AVOIDANCE_BLUR,
    AVOIDANCE_WEIGHT,
    MAX_TILT_DEG,
    MAX_WAYPOINTS,
    VOXEL_M,
    MapPlanner,
    VoxelGrid,
)
from hiwe.errors import ProgramRuntimeError
from hiwe.geometry.camera import frame_to_points
from hiwe.geometry.top_down import top_down_yaw
from hiwe.types import Plan, SceneDescription, Workspace

#: Cameras whose segmented clouds make the objects (VoxPoser's RLBench cameras).
CAMERAS = ("front", "left_shoulder", "right_shoulder")


def segmented_clouds(world, cameras: tuple[str, ...] = CAMERAS) -> dict[str, np.ndarray]:
    """PRIVILEGED: each task entity's points (N, 3), world frame, metres, from the simulator's instance
    segmentation of ``cameras``' RGB-D frames. Entities no camera sees are left out."""
    pts, ids = [], []
    for cam in cameras:
        frame = world.render(cam, segmentation=True)
        p, _, uv = frame_to_points(frame)
        pts.append(p)
        ids.append(frame.segmentation[uv[:, 1], uv[:, 0]])
    points, labels = np.concatenate(pts), np.concatenate(ids)
    out = {}
    for name, eid in world.entity_ids.items():
        if name in NOT_OBJECTS:
            continue
        mine = points[labels == eid]
        if len(mine):
            out[name] = mine
    return out


SYSTEM_PROMPT = """\
You write Python 3 programs that move a robot arm with a parallel gripper by composing 3D value maps over a \
voxel grid of the workspace, as VoxPoser does. The functions below already exist; call them directly. Do not \
import anything (math and np, a subset of numpy, are available); do not define classes; write only code.
Voxel indices [i, j, k] run along x (forward from the robot base), y (to the left) and z (up); the table top is \
k = 0. A map is an array indexed map[i, j, k].

# get_objects() -> the names of the objects on the table.
# detect(name) -> {'position': [i, j, k], 'aabb': [[i0, j0, k0], [i1, j1, k1]], 'occupancy_map': map}: the \
voxel of the object's centre, its bounding box in voxels and a map that is 1 where the object is.
# get_ee_position() -> [i, j, k] of the gripper.
# cm2index(cm, axis) -> the number of voxels that make cm centimetres along axis 'x', 'y' or 'z'.
# grasp_yaw(name) -> the yaw in degrees of a top-down grasp across the object's narrow side.
# get_empty_affordance_map() -> zeros; the gripper goes to the voxels of the highest value.
# get_empty_avoidance_map() -> zeros; 1 where the path must keep away.
# get_empty_rotation_map() -> the gripper's yaw in degrees at each voxel (it points down); NaN keeps it.
# get_empty_gripper_map() -> 1 opens and 0 closes the gripper when the path reaches a voxel; NaN leaves it.
# get_empty_tilt_map() -> degrees the gripper leans from pointing down, toward the direction (cos yaw, -sin yaw) \
across its fingers (lean into a push); NaN keeps it.
# set_voxel_by_radius(map, [i, j, k], radius_cm, value) -> sets the voxels within radius_cm of [i, j, k].
# execute(affordance_map, avoidance_map=None, rotation_map=None, gripper_map=None, tilt_map=None) -> moves the \
gripper along the cheapest path to the affordance; call it once per sub-task, in order.

Examples:

objects = ['blue block', 'yellow bowl']
# Query: put the blue block in the yellow bowl.
block = detect('blue block')
bowl = detect('yellow bowl')
yaw = grasp_yaw('blue block')
rotation_map = get_empty_rotation_map()
rotation_map[:, :, :] = yaw
gripper_map = get_empty_gripper_map()
above = get_empty_affordance_map()
i, j, k = block['position']
above[i, j, block['aabb'][1][2] + cm2index(8, 'z')] = 1
gripper_map[i, j, block['aabb'][1][2] + cm2index(8, 'z')] = 1
avoidance_map = get_empty_avoidance_map()
avoidance_map = avoidance_map + bowl['occupancy_map']
execute(above, avoidance_map=avoidance_map, rotation_map=rotation_map, gripper_map=gripper_map)
grasp = get_empty_affordance_map()
grasp[i, j, k] = 1
gripper_map = get_empty_gripper_map()
gripper_map[i, j, k] = 0
execute(grasp, rotation_map=rotation_map, gripper_map=gripper_map)
lift = get_empty_affordance_map()
lift[i, j, k + cm2index(15, 'z')] = 1
execute(lift)
bi, bj, bk = bowl['position']
drop = get_empty_affordance_map()
drop[bi, bj, bowl['aabb'][1][2] + (k - block['aabb'][0][2]) + cm2index(1, 'z')] = 1
gripper_map = get_empty_gripper_map()
gripper_map[bi, bj, bowl['aabb'][1][2] + (k - block['aabb'][0][2]) + cm2index(1, 'z')] = 1
execute(drop, gripper_map=gripper_map)

objects = ['cube', 'goal patch']
# Query: slide the cube onto the goal patch.
cube = detect('cube')
goal = detect('goal patch')
i, j, k = cube['position']
gi, gj, gk = goal['position']
d = np.array([gi - i, gj - j])
d = d / np.linalg.norm(d)
back = cm2index(3, 'x') + cm2index(5, 'x')
reach = cm2index(3, 'x') + cm2index(1, 'x')
gripper_map = get_empty_gripper_map()
start = get_empty_affordance_map()
start[int(round(i - d[0] * back)), int(round(j - d[1] * back)), cube['aabb'][1][2] + cm2index(5, 'z')] = 1
gripper_map[:, :, :] = 0
rotation_map = get_empty_rotation_map()
rotation_map[:, :, :] = np.degrees(np.arctan2(-d[1], d[0]))
tilt_map = get_empty_tilt_map()
tilt_map[:, :, :] = 20
avoidance_map = cube['occupancy_map']
execute(start, avoidance_map=avoidance_map, rotation_map=rotation_map, gripper_map=gripper_map, tilt_map=tilt_map)
down = get_empty_affordance_map()
down[int(round(i - d[0] * back)), int(round(j - d[1] * back)), k] = 1
execute(down)
push = get_empty_affordance_map()
push[int(round(gi - d[0] * reach)), int(round(gj - d[1] * reach)), k] = 1
execute(push)
away = get_empty_affordance_map()
away[int(round(gi - d[0] * reach)), int(round(gj - d[1] * reach)), cube['aabb'][1][2] + cm2index(10, 'z')] = 1
execute(away)
"""


def voxposer_user_message(instruction: str, names: list[str]) -> str:
    """The user message: the objects and the query, as in VoxPoser's prompts."""
    return f"objects = {names!r}\n# Query: {instruction.strip().rstrip('.')}."


class VoxPoserPlanner(ProgramPlanner):
    """The language model of the VoxPoser baseline (see the module docstring); :meth:`begin` sets the episode's
    segmented clouds and gripper state."""

    method = "voxposer"

    def __init__(self, inner: object, limits: InterpreterLimits | None = None) -> None:
        super().__init__(inner, limits)
        self.clouds: dict[str, np.ndarray] = {}
        self.tcp = np.zeros(3)
        self.gripper_open = True
        self.grid = VoxelGrid.of(Workspace())

    def begin(self, clouds: dict[str, np.ndarray], tcp: np.ndarray, gripper_open: bool) -> None:
        """The episode's PRIVILEGED segmented clouds (world frame, metres) and the gripper's start state."""
        self.clouds, self.tcp, self.gripper_open = clouds, np.asarray(tcp, dtype=float).copy(), bool(gripper_open)
        self.programs, self.printed = [], []

    def messages(self, scene: SceneDescription) -> list[dict[str, str]]:  # type: ignore[override]
        return [{"role": "system", "content": SYSTEM_PROMPT},
                {"role": "user", "content": voxposer_user_message(scene.instruction, sorted(self.clouds))}]

    def primitives(self, planner: MapPlanner) -> dict[str, Any]:
        """The perception and map primitives of one program run, over ``planner``'s grid and state."""
        grid = self.grid

        def cloud(name: Any) -> np.ndarray:
            if not isinstance(name, str) or name not in self.clouds:
                raise ProgramRuntimeError(f"unknown object {name!r}; the objects are: {', '.join(sorted(self.clouds))}")
            return self.clouds[name]

        def detect(name: str) -> dict[str, Any]:
            pts = cloud(name)
            lo, hi = grid.index(pts.min(axis=0)), grid.index(pts.max(axis=0))
            occ = np.zeros(grid.shape)
            ijk = grid.index(pts)
            occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = 1.0
            occ[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = 1.0  # the box: the unseen inside is solid
            centre = grid.index((pts.min(axis=0) + pts.max(axis=0)) / 2)
            return {"position": [int(v) for v in centre], "aabb": [[int(v) for v in lo], [int(v) for v in hi]],
                    "occupancy_map": occ}

        def cm2index(cm: float, axis: str = "x") -> int:
            if axis not in ("x", "y", "z"):
                raise ProgramRuntimeError(f"cm2index: axis must be 'x', 'y' or 'z', got {axis!r}")
            return int(round(float(cm) / 100.0 / grid.voxel))

        def set_voxel_by_radius(m: np.ndarray, ijk: Any, radius_cm: float = 0.0, value: float = 1.0) -> None:
            if not isinstance(m, np.ndarray) or m.shape != grid.shape:
                raise ProgramRuntimeError(f"set_voxel_by_radius: the map must be of shape {grid.shape}")
            c = np.asarray(ijk, dtype=float).reshape(-1)[:3]
            r = float(radius_cm) / 100.0 / grid.voxel
            ii, jj, kk = np.ogrid[:grid.shape[0], :grid.shape[1], :grid.shape[2]]
            m[(ii - c[0]) ** 2 + (jj - c[1]) ** 2 + (kk - c[2]) ** 2 <= max(r, 0.5) ** 2] = float(value)

        return {
            "get_objects": lambda: sorted(self.clouds),
            "detect": detect,
            "get_ee_position": lambda: [int(v) for v in grid.index(planner.tcp)],
            "cm2index": cm2index,
            "grasp_yaw": lambda name: round(top_down_yaw(cloud(name))[0], 1),
            "get_empty_affordance_map": lambda: np.zeros(grid.shape),
            "get_empty_avoidance_map": lambda: np.zeros(grid.shape),
            "get_empty_rotation_map": lambda: np.full(grid.shape, np.nan),
            "get_empty_gripper_map": lambda: np.full(grid.shape, np.nan),
            "get_empty_tilt_map": lambda: np.full(grid.shape, np.nan),
            "set_voxel_by_radius": set_voxel_by_radius,
            "execute": planner.execute,
        }

    def parse_answer(self, content: str, scene: SceneDescription) -> Plan:  # type: ignore[override]
        """Run the answer's program; the waypoints of its ``execute`` calls as a validated plan.

        Raises:
            ProgramError: the program was refused, stopped at a limit, or failed (also: it executed nothing).
            PlanningError: its plan breaks a rule of the plan protocol.
        """
        from hiwe.planning.protocol import parse_plan

        program = extract_program(content)
        self.programs.append(program)
        planner = MapPlanner(self.grid, self.tcp, scene.workspace, self.gripper_open)
        result = run_program(program, self.primitives(planner), limits=self.limits)
        self.printed = list(result.printed)
        if not planner.lines:
            raise ProgramRuntimeError("the program executed nothing (compose an affordance map and call execute)")
        return parse_plan("\n".join(planner.lines), scene.workspace, max_waypoints=MAX_WAYPOINTS)


class VoxPoserAgent(ProgramAgent):
    """``--method voxposer``: value maps composed by the model over PRIVILEGED segmented clouds (see the module
    docstring)."""

    method = "voxposer"
    planner_class = VoxPoserPlanner

    def _begin(self, world, instruction: str) -> SceneDescription:
        clouds = segmented_clouds(world)
        tcp = world.tcp_pose()[:3, 3]
        self.planner.begin(clouds, tcp, world.gripper_open)
        states: dict[str, ObjectState] = {n: points_state(n, p) for n, p in clouds.items()}
        return scene_of(states, instruction, tcp, world.gripper_open)
