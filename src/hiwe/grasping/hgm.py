"""HGM, the hybrid grasping module: crop -> candidates -> collision filter -> nearest-centre selection.

From the paper: "HGM uses the task-relevant 3D points to restrict the region of interest in the RGB-D
reconstruction, generates candidate poses in the object-centred cloud, rejects candidates that fail its collision
check and selects the remaining candidate whose grasp centre is nearest to the object centre."

Steps of :meth:`HGM.solve` (world frame, metres):

1. **Region.** ``use_points``: the fused cloud inside the object's 3D points' bounding box grown by
   ``crop_margin``; the object centre is ``SceneObject.center``. Without points there is no target guidance: the
   region is everything above the table and the "object centre" is the centre of that region.
2. **Target cloud.** The table plane is dropped by height (z <= ``table_height``). ``use_rgb`` (with points):
   only points whose colour is close to the object's colours stay (:mod:`hiwe.grasping.segment`); without it
   the target is geometry only. PCA normals are estimated on the target (unless the cloud carries normals).
3. **Candidates** from the registered generator (``generator``, default ``"antipodal"``). Approaches from below
   (approach z > 0) are dropped.
4. **Collision filter** (``collision_filter``): the Panda box model (:mod:`hiwe.grasping.collision`) against the
   whole scene cloud, table and neighbours included. A colliding candidate gets one retry ``retreat`` further back
   along its approach (contacts lower on the pads), which lets thin objects be grasped above the table.
5. **Selection** among the survivors, those within ``approach_cone_deg`` of the preferred approach first:
   ``"nearest"`` takes the one whose grasp centre (the contacts' midpoint) is nearest the object centre, ties
   broken by approach alignment; ``"random"`` draws one uniformly (seeded).

Nothing left at any step raises :class:`hiwe.errors.GraspError` naming the step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from hiwe.errors import ConfigError, GraspError
from hiwe.geometry.cloud import PointCloud, crop_around, crop_box, estimate_normals, voxel_downsample
from hiwe.geometry.rotations import gripper_rotation
from hiwe.grasping.antipodal import MAX_UPWARD_APPROACH
from hiwe.grasping.base import GraspCandidates, GraspGenerator, GraspRequest
from hiwe.grasping.collision import GripperModel, collision_free
from hiwe.grasping.segment import above_table, color_mask, reference_colors
from hiwe.types import Grasp, SceneObject

SELECTIONS = ("nearest", "random")


@dataclass
class HGMConfig:
    """HGM options (the HGM ablations of the paper are the first four switches).

    Attributes:
        use_rgb: refine the crop by the object's colours ("w/o rgb" = False: depth/geometry only).
        use_points: crop around the object's 3D points ("w/o 3D point" = False: no target guidance).
        collision_filter: reject candidates whose gripper boxes contain scene points ("w/o filter-C").
        selection: ``"nearest"`` (grasp centre nearest the object centre) or ``"random"`` ("w/o filter-N").
        generator: name of the candidate generator in :data:`hiwe.grasping.GRASP_GENERATORS`.
        crop_margin: growth of the object points' bounding box, metres.
        n_candidates: candidate poses requested from the generator.
        max_width: widest graspable contact distance, metres (the Panda opens 0.08 m).
        approach_cone_deg: half-angle of the preferred-approach cone, degrees.
        preferred_approach: default preferred approach direction, world frame (straight down).
        table_height: points at or below this height (metres) are the table plane.
        color_tolerance: colour distance in the hue-saturation disc for ``use_rgb`` (0..2).
        normal_neighbors: k of the PCA normal estimate.
        min_points: fewest target points worth sampling.
        retreat: back-off along the approach for a colliding candidate's single retry, metres (0 = none).
        collision_margin: inflation of the gripper boxes, metres.
        collision_voxel: the scene is voxel-downsampled to this for the collision check, metres (0 = as is).
        seed: seed of the candidate sampling and random selection when no ``rng`` is passed.
    """

    use_rgb: bool = True
    use_points: bool = True
    collision_filter: bool = True
    selection: Literal["nearest", "random"] = "nearest"
    generator: str = "antipodal"
    crop_margin: float = 0.03
    n_candidates: int = 350
    max_width: float = 0.08
    approach_cone_deg: float = 45.0
    preferred_approach: tuple[float, float, float] = (0.0, 0.0, -1.0)
    table_height: float = 0.005
    color_tolerance: float = 0.25
    normal_neighbors: int = 16
    min_points: int = 10
    retreat: float = 0.006
    collision_margin: float = 0.002
    collision_voxel: float = 0.006
    seed: int = 0

    def __post_init__(self) -> None:
        if self.selection not in SELECTIONS:
            raise ConfigError(f"hgm.selection must be one of {SELECTIONS}, got {self.selection!r}")
        if self.n_candidates < 1 or not 0 < self.max_width <= 0.2 or self.crop_margin < 0:
            raise ConfigError("hgm: need n_candidates >= 1, 0 < max_width <= 0.2 and crop_margin >= 0")
        if not 0 < self.approach_cone_deg <= 180:
            raise ConfigError(f"hgm.approach_cone_deg must be in (0, 180], got {self.approach_cone_deg}")
        if len(self.preferred_approach) != 3 or np.linalg.norm(self.preferred_approach) < 1e-9:
            raise ConfigError(f"hgm.preferred_approach must be a non-zero 3-vector, got {self.preferred_approach}")


@dataclass(frozen=True)
class HGMResult:
    """Everything one HGM call produced (for inspection, tests and debugging).

    Attributes:
        grasp: the selected grasp.
        crop: the region of interest cut from the fused cloud (table included).
        target: the object-centred cloud the candidates were generated on (with normals).
        center: (3,) the object centre the selection measured to, world frame, metres.
        candidates: every generated candidate (retreated poses substituted where the retry succeeded).
        collision_free: (P,) bool, candidates that passed the collision filter (all True without the filter).
        alignment: (P,) cosine between each candidate's approach and the preferred approach.
        in_cone: (P,) bool, approach within the preferred cone.
        selected: index of the selected candidate.
    """

    grasp: Grasp
    crop: PointCloud
    target: PointCloud
    center: np.ndarray
    candidates: GraspCandidates
    collision_free: np.ndarray
    alignment: np.ndarray
    in_cone: np.ndarray
    selected: int


def canonical_yaw(pose: np.ndarray) -> np.ndarray:
    """The same grasp (4, 4) turned half a turn about its approach axis if needed, so that its yaw (see
    :func:`hiwe.geometry.rotations.gripper_rotation`) lies in [-90, 90] degrees. The parallel gripper is symmetric,
    so both poses grasp alike; the canonical one keeps the wrist's last joint near its centre."""
    out = np.array(pose, dtype=float, copy=True)
    x0 = gripper_rotation(out[:3, 2], 0.0)[:, 0]
    if out[:3, 0] @ x0 < -1e-9:
        out[:3, 0] *= -1.0
        out[:3, 1] *= -1.0
    return out


@dataclass
class HGM:
    """The hybrid grasping module.

    Args:
        config: options (defaults = the full HGM of the paper).
        generator: a candidate generator instance; default: ``config.generator`` from the registry.
        gripper: the collision model; default: :class:`GripperModel` with ``config.max_width`` opening.
    """

    config: HGMConfig = field(default_factory=HGMConfig)
    generator: GraspGenerator | None = None
    gripper: GripperModel | None = None

    def __post_init__(self) -> None:
        if self.generator is None:
            from hiwe.grasping import GRASP_GENERATORS

            self.generator = GRASP_GENERATORS.make(self.config.generator)
        if self.gripper is None:
            self.gripper = GripperModel(open_width=self.config.max_width, margin=self.config.collision_margin)

    # --- public -------------------------------------------------------------------------------------------
    def grasp(self, scene_object: SceneObject | None, cloud: PointCloud, **options: Any) -> Grasp:
        """The grasp :meth:`solve` selects on ``scene_object`` in the fused scene ``cloud``; ``options`` are its
        keywords (``object_colors``, ``preferred_approach``, ``rng``)."""
        return self.solve(scene_object, cloud, **options).grasp

    def solve(
        self,
        scene_object: SceneObject | None,
        cloud: PointCloud,
        *,
        object_colors: np.ndarray | None = None,
        preferred_approach: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
    ) -> HGMResult:
        """Run HGM and return the selected grasp with its intermediate products.

        Args:
            scene_object: the target (its (N, 3) world points and centre); may be None when ``use_points`` is off.
            cloud: the fused scene cloud (world frame, metres; robot excluded), e.g. from
                :func:`hiwe.geometry.cloud.fuse_frames`.
            object_colors: (M, 3) uint8 colours of the object, the colour reference of ``use_rgb``; default: the
                colours lifted with the object (``scene_object.colors``), else the cloud's colours nearest the
                object's 3D points.
            preferred_approach: (3,) approach direction to favour, world frame; default ``config.preferred_approach``.
            rng: random generator; default ``np.random.default_rng(config.seed)`` (the same inputs give the same
                grasp).

        Returns:
            HGMResult whose ``grasp`` has ``n_candidates`` (generated) and ``n_collision_free``.

        Raises:
            GraspError: no target points, empty crop, no candidate, or every candidate colliding.
        """
        cfg = self.config
        rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        pref = np.asarray(cfg.preferred_approach if preferred_approach is None else preferred_approach, dtype=float)
        if pref.shape != (3,) or not np.isfinite(pref).all() or np.linalg.norm(pref) < 1e-9:
            raise GraspError(f"preferred approach must be a finite non-zero 3-vector, got {pref}")
        pref = pref / np.linalg.norm(pref)
        name = scene_object.name if scene_object is not None else ""
        label = repr(name) if name else "the scene"

        if object_colors is None and scene_object is not None:
            object_colors = scene_object.colors
        crop, target, center = self._region(scene_object, cloud, object_colors, label)
        if target.normals is None:
            target = estimate_normals(target, k=cfg.normal_neighbors)
        request = GraspRequest(
            target=target, scene=cloud, center=center, preferred_approach=pref, cone_deg=cfg.approach_cone_deg,
            n_candidates=cfg.n_candidates, max_width=cfg.max_width,
        )
        cands = self.generator.generate(request, rng)
        if len(cands):
            cands = cands.select(cands.poses[:, 2, 2] <= MAX_UPWARD_APPROACH)
        if len(cands) == 0:
            raise GraspError(
                f"HGM: no antipodal pair on {label} within the {cfg.max_width:.3f} m gripper opening "
                f"({len(target)} target points)"
            )

        if cfg.collision_filter:
            cands, free = self._filter(cands, cloud)
            if not free.any():
                raise GraspError(f"HGM: all {len(cands)} grasp candidates on {label} collide with the scene")
        else:
            free = np.ones(len(cands), dtype=bool)

        alignment = cands.poses[:, :3, 2] @ pref
        in_cone = alignment >= np.cos(np.deg2rad(cfg.approach_cone_deg)) - 1e-9
        pool = np.flatnonzero(free & in_cone)
        if len(pool) == 0:
            pool = np.flatnonzero(free)
        dist = np.linalg.norm(cands.centers - center, axis=1)
        if cfg.selection == "nearest":
            d = dist[pool]
            ties = pool[d <= d.min() + 1e-4]
            chosen = int(ties[np.argmax(alignment[ties])])
        else:
            chosen = int(pool[rng.integers(len(pool))])

        grasp = Grasp(
            pose=canonical_yaw(cands.poses[chosen]),
            width=float(cands.widths[chosen]),
            score=float(dist[chosen]),
            object_name=name,
            n_candidates=len(cands),
            n_collision_free=int(free.sum()),
        )
        return HGMResult(grasp, crop, target, center, cands, free, alignment, in_cone, chosen)

    def is_collision_free(self, poses: np.ndarray, widths: np.ndarray, cloud: PointCloud) -> np.ndarray:
        """(P,) bool: HGM's collision filter alone (no retreat), for (P, 4, 4) world-frame TCP poses of (P,)
        widths (metres) in the scene ``cloud``."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
        return collision_free(poses, widths, self._scene_near(poses, cloud), self.gripper)

    # --- steps ----------------------------------------------------------------------------------------------
    def _region(
        self, obj: SceneObject | None, cloud: PointCloud, object_colors: np.ndarray | None, label: str
    ) -> tuple[PointCloud, PointCloud, np.ndarray]:
        cfg = self.config
        if len(cloud) == 0:
            raise GraspError("HGM: the fused point cloud is empty")
        if cfg.use_points:
            if obj is None or len(np.asarray(obj.points).reshape(-1, 3)) == 0:
                raise GraspError("HGM with use_points needs the target object's 3D points")
            obj_pts = np.asarray(obj.points, dtype=float).reshape(-1, 3)
            crop = crop_around(cloud, obj_pts, cfg.crop_margin)
            if len(crop) == 0:
                raise GraspError(
                    f"HGM: no cloud points within {cfg.crop_margin:.3f} m of the {len(obj_pts)} points of {label}"
                )
            center = np.asarray(obj.center, dtype=float)
            target = above_table(crop, cfg.table_height)
            if cfg.use_rgb and len(target):
                refs = reference_colors(
                    cloud, obj_pts, object_colors=object_colors, table_height=cfg.table_height,
                    tolerance=cfg.color_tolerance,
                )
                target = target.select(color_mask(target.colors, refs, cfg.color_tolerance))
        else:
            crop = above_table(cloud, cfg.table_height)
            if len(crop) == 0:
                raise GraspError("HGM: no points above the table")
            center = crop.center()
            target = crop
        if len(target) < cfg.min_points:
            what = "colour-matched points" if cfg.use_rgb and cfg.use_points else "points above the table"
            raise GraspError(f"HGM: only {len(target)} {what} in the crop around {label} (need {cfg.min_points})")
        return crop, target, center

    def _scene_near(self, poses: np.ndarray, cloud: PointCloud) -> np.ndarray:
        """(N, 3) scene points the gripper can reach at ``poses`` (or retreated), at the collision resolution."""
        if len(poses) == 0:
            return np.zeros((0, 3))
        t = poses[:, :3, 3]
        reach = self.gripper.reach() + self.config.retreat
        scene = crop_box(cloud, t.min(axis=0) - reach, t.max(axis=0) + reach)
        return voxel_downsample(scene, self.config.collision_voxel).points

    def _filter(self, cands: GraspCandidates, cloud: PointCloud) -> tuple[GraspCandidates, np.ndarray]:
        scene = self._scene_near(cands.poses, cloud)
        free = collision_free(cands.poses, cands.widths, scene, self.gripper)
        retreat = self.config.retreat
        if retreat > 0 and not free.all():
            bad = np.flatnonzero(~free)
            moved = cands.poses[bad].copy()
            moved[:, :3, 3] -= retreat * moved[:, :3, 2]
            ok = collision_free(moved, cands.widths[bad], scene, self.gripper)
            if ok.any():
                poses = cands.poses.copy()
                poses[bad[ok]] = moved[ok]
                cands = GraspCandidates(poses, cands.widths, cands.centers, cands.quality)
                free = free.copy()
                free[bad[ok]] = True
        return cands, free
