"""Value maps on a voxel grid and the planner that follows them (the VoxPoser baseline's ``execute``,
:mod:`hiwe.baselines.voxposer`).

:class:`VoxelGrid` spans the workspace (world frame = robot base frame, metres); :class:`MapPlanner` turns composed
affordance, avoidance, rotation, tilt and gripper maps into plan-protocol lines: A* over the 26-neighbour grid from
the gripper's voxel to the affordance's best voxels, each step costing its length times
``1 + AVOIDANCE_WEIGHT * blurred avoidance``, shortened by string pulling, the last waypoint at the exact centre of
the best voxels.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from hiwe.errors import ProgramRuntimeError
from hiwe.planning.protocol import move_line
from hiwe.types import Workspace

#: Voxel edge, metres (the grid of :class:`VoxelGrid` spans the workspace).
VOXEL_M = 0.015
#: Waypoints a VoxPoser program's plan may hold (each sub-task's path counts).
MAX_WAYPOINTS = 60
#: How much a fully avoided voxel costs on top of its length (A*'s edge cost factor is ``1 + w * avoidance``).
AVOIDANCE_WEIGHT = 20.0
#: Blur of the avoidance map, voxels (VoxPoser smooths its maps into potential fields).
AVOIDANCE_BLUR = 1.5
#: The most a tilt map may lean the gripper from pointing down, degrees.
MAX_TILT_DEG = 60.0


@dataclass(frozen=True)
class VoxelGrid:
    """A voxel grid over a box of the world frame (metres); voxel ``(i, j, k)`` is centred at
    ``low + (i + 0.5, j + 0.5, k + 0.5) * voxel``."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    voxel: float = VOXEL_M

    @classmethod
    def of(cls, workspace: Workspace, voxel: float = VOXEL_M, top: float = 0.30) -> VoxelGrid:
        """The grid over ``workspace``, up to ``top`` metres above the table."""
        return cls(workspace.low, (workspace.high[0], workspace.high[1], min(workspace.high[2], top)), voxel)

    @property
    def shape(self) -> tuple[int, int, int]:
        """(nx, ny, nz) voxels."""
        n = np.ceil((np.array(self.high) - np.array(self.low)) / self.voxel - 1e-9).astype(int)
        return int(n[0]), int(n[1]), int(n[2])

    def index(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) int voxel indices, clipped into the grid."""
        ijk = np.floor((np.asarray(p, dtype=float) - np.array(self.low)) / self.voxel).astype(int)
        return np.clip(ijk, 0, np.array(self.shape) - 1)

    def center(self, ijk: np.ndarray) -> np.ndarray:
        """(..., 3) voxel indices (ints or fractional) -> (..., 3) world points at their centres, metres."""
        return np.array(self.low) + (np.asarray(ijk, dtype=float) + 0.5) * self.voxel


class MapPlanner:
    """Follows composed value maps to end-effector waypoints (the ``execute`` primitive); collects plan lines.

    Args:
        grid: the voxel grid the maps live on.
        tcp: (3,) the gripper's position at the start, world frame, metres.
        workspace: where waypoints may go.
        gripper_open: the gripper's state at the start.
    """

    def __init__(self, grid: VoxelGrid, tcp: np.ndarray, workspace: Workspace, gripper_open: bool = True) -> None:
        self.grid, self.workspace = grid, workspace
        self.tcp = np.asarray(tcp, dtype=float).copy()
        self.gripper_open = bool(gripper_open)
        self.yaw: float | None = None
        self.tilt = 0.0
        self.lines: list[str] = []
        self.waypoints = 0

    def _map(self, m: Any, what: str, default: float) -> np.ndarray:
        if m is None:
            return np.full(self.grid.shape, default)
        a = np.asarray(m, dtype=float) if not isinstance(m, np.ndarray) else m.astype(float, copy=False)
        if a.shape != self.grid.shape:
            raise ProgramRuntimeError(f"execute: the {what} must be a map of shape {self.grid.shape}, got "
                                      f"{getattr(a, 'shape', type(m).__name__)}")
        return a

    def _search(self, start: tuple[int, int, int], goals: np.ndarray, cost: np.ndarray) -> list[tuple[int, ...]]:
        """A* from ``start`` to any voxel of ``goals`` (bool map); edge cost = step length * ``cost`` there."""
        goal_idx = np.argwhere(goals)
        shape = np.array(self.grid.shape)
        steps = [d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)]

        lo, hi = goal_idx.min(axis=0), goal_idx.max(axis=0)
        wide = len(goal_idx) > 64  # a wide goal: the distance to its bounding box keeps h admissible and cheap

        def h(v: tuple[int, ...]) -> float:
            a = np.array(v)
            if wide:
                return float(np.linalg.norm(np.maximum(0, np.maximum(lo - a, a - hi))))
            return float(np.min(np.linalg.norm(goal_idx - a, axis=1)))

        best = {start: 0.0}
        came: dict[tuple[int, ...], tuple[int, ...]] = {}
        frontier = [(h(start), 0.0, start)]
        expanded = 0
        while frontier:
            _, g, v = heapq.heappop(frontier)
            if g > best.get(v, np.inf):
                continue
            if goals[v]:
                path = [v]
                while path[-1] in came:
                    path.append(came[path[-1]])
                return path[::-1]
            expanded += 1
            if expanded > 200_000:
                break
            for d in steps:
                n = (v[0] + d[0], v[1] + d[1], v[2] + d[2])
                if not (0 <= n[0] < shape[0] and 0 <= n[1] < shape[1] and 0 <= n[2] < shape[2]):
                    continue
                ng = g + float(np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)) * cost[n]
                if ng < best.get(n, np.inf):
                    best[n], came[n] = ng, v
                    heapq.heappush(frontier, (ng + h(n), ng, n))
        raise ProgramRuntimeError("execute: no path reaches the affordance within the grid")

    def execute(self, affordance_map: Any, avoidance_map: Any = None, rotation_map: Any = None,
                gripper_map: Any = None, tilt_map: Any = None) -> None:
        """Move along the cheapest path to the affordance's best voxels (see the module docstring)."""
        aff = self._map(affordance_map, "affordance map", 0.0)
        avoid = self._map(avoidance_map, "avoidance map", 0.0)
        rot = self._map(rotation_map, "rotation map", np.nan)
        grip = self._map(gripper_map, "gripper map", np.nan)
        tilt = self._map(tilt_map, "tilt map", np.nan)
        if not np.all(np.isfinite(aff)) or float(aff.max()) <= 0.0:
            raise ProgramRuntimeError("execute: the affordance map has no positive voxel (set where to go)")
        goals = aff >= float(aff.max()) - 1e-9
        from scipy.ndimage import gaussian_filter

        avoid = np.clip(np.nan_to_num(avoid), 0.0, 1.0)
        cost = 1.0 + AVOIDANCE_WEIGHT * np.clip(gaussian_filter(avoid, AVOIDANCE_BLUR) + avoid, 0.0, 1.0)
        start = tuple(int(v) for v in self.grid.index(self.tcp))
        path = self._search(start, goals, cost)
        end = self.grid.center(np.argwhere(goals).mean(axis=0))  # the affordance's exact centre, sub-voxel
        pts = self.grid.center(np.array(path))
        pts[0], pts[-1] = self.tcp, end
        keep = _shortcut(path, cost)
        for n in keep[1:]:
            v = path[n]
            self._go(pts[n], rot[v], grip[v], tilt[v])

    def _go(self, p: np.ndarray, yaw: float, grip: float, tilt: float) -> None:
        axis = self.workspace.outside_axis(p)
        if axis is not None:
            raise ProgramRuntimeError(f"execute: the path leaves the workspace on {'xyz'[axis]} at "
                                      f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})")
        if np.isfinite(yaw):
            self.yaw = float((yaw + 180.0) % 360.0 - 180.0)
        if np.isfinite(tilt):
            if not 0.0 <= tilt <= MAX_TILT_DEG:
                raise ProgramRuntimeError(f"execute: a tilt must be 0 to {MAX_TILT_DEG:g} degrees, got {tilt:g}")
            self.tilt = float(tilt)
        self.waypoints += 1
        if self.waypoints > MAX_WAYPOINTS:
            raise ProgramRuntimeError(f"execute: the paths need more than {MAX_WAYPOINTS} waypoints in all")
        a = np.deg2rad(self.yaw if self.yaw is not None else 0.0)
        linear = bool(self.lines)
        if self.tilt == 0.0:
            self.lines.append(move_line(p, approach="down", yaw=float(np.rad2deg(a)), linear=linear))
        else:  # lean toward (cos a, -sin a), across the closing direction (sin a, cos a)
            t = np.deg2rad(self.tilt)
            approach = np.array([np.cos(a) * np.sin(t), -np.sin(a) * np.sin(t), -np.cos(t)])
            self.lines.append(move_line(p, approach=approach, closing=np.array([np.sin(a), np.cos(a), 0.0]),
                                        linear=linear))
        self.tcp = np.asarray(p, dtype=float)
        if np.isfinite(grip) and (grip >= 0.5) != self.gripper_open:
            self.gripper_open = grip >= 0.5
            self.lines.append("open" if self.gripper_open else "close")


def _shortcut(path: list[tuple[int, ...]], cost: np.ndarray) -> list[int]:
    """Indices of ``path`` (voxels) kept when each kept voxel is joined to the farthest later one whose straight
    segment passes no voxel costlier than the path between them did (string pulling): a path through free space
    becomes one straight line, one around an avoided region keeps its corners. The ends are always kept."""
    p = np.array(path, dtype=float)

    def clear(a: int, b: int) -> bool:
        n = int(np.ceil(np.abs(p[b] - p[a]).max() * 2)) + 1
        line = np.rint(p[a] + np.linspace(0.0, 1.0, n)[:, None] * (p[b] - p[a])).astype(int)
        worst = max(float(cost[path[k]]) for k in range(a, b + 1))
        return float(cost[line[:, 0], line[:, 1], line[:, 2]].max()) <= worst + 1e-9

    kept, a = [0], 0
    while a < len(path) - 1:
        b = len(path) - 1
        while b > a + 1 and not clear(a, b):
            b -= 1
        kept.append(b)
        a = b
    return kept
