"""The sensor-only world model: one observation's picture of the scene from what a real robot has.

From the cameras' RGB-D frames and calibration, the arm's measured joint state and the robot's own model:

1. the robot's pixels are masked from its own model at its measured state (:class:`RobotSelfFilter`);
2. the rest is fused into one robot-free world-frame cloud (HGM's input);
3. the support surface is fitted to it (:func:`fit_table_plane`);
4. each pointed object's cloud is grown from its lifted 3D points (the pointer's pixels and the depth under them),
   everything else above the table is obstacle clusters (:func:`segment_scene`); obstacle points touching an
   object (its faces the growth missed) are given to that object;
5. the planner's obstacle points are a few spread points per obstacle cluster.

Nothing here reads segmentation images, object poses or contacts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from hiwe.geometry.cloud import PointCloud
from hiwe.geometry.sampling import farthest_point_order
from hiwe.types import Observation
from hiwe.world.config import WorldModelConfig
from hiwe.world.plane import Plane, fit_table_plane
from hiwe.world.robot_model import RobotModel
from hiwe.world.segment import SegmentedScene, segment_scene
from hiwe.world.self_filter import RobotSelfFilter, filter_cloud

#: obstacle points closer than this to an object's cloud belong to the object (its faces the growth missed), m.
TOUCHING = 0.012
#: an obstacle cluster at least half inside an object's bounding box grown by this belongs to the object, m.
BOX_MARGIN = 0.015
#: obstacle clusters with fewer points are left out of the planner's obstacle points (specks; still occupied space).
MIN_CLUSTER = 10


@dataclass(frozen=True)
class PerceivedWorld:
    """One observation's sensor-only picture of the scene (world frame = robot base frame, metres).

    Attributes:
        cloud: the fused robot-free cloud (every camera, 4 mm voxels).
        plane: the fitted support surface.
        scene: the pointed objects' clouds and the obstacle clusters.
        robot_masks: camera -> (H, W) bool, the pixels the robot covers.
    """

    cloud: PointCloud
    plane: Plane
    scene: SegmentedScene
    robot_masks: dict[str, np.ndarray]

    def obstacle_points(self, per_cluster: int) -> np.ndarray:
        """(M, 3) points spread over each obstacle cluster (farthest-point order), at most ``per_cluster`` each."""
        out = [c.points[farthest_point_order(c.points, per_cluster)]
               for c in self.scene.obstacle_clusters.values() if len(c) >= MIN_CLUSTER]
        return np.concatenate(out) if out else np.zeros((0, 3))


def _absorb_touching(scene: SegmentedScene, touching: float, box_margin: float) -> SegmentedScene:
    """Obstacle points that are an object's faces the growth missed move to that object: those within ``touching``
    of its cloud (nearest object wins), and whole clusters at least half inside its bounding box grown by
    ``box_margin``."""
    if not scene.objects or len(scene.obstacles) == 0:
        return scene
    names = list(scene.objects)
    pts, labels = scene.obstacles.points, scene.obstacle_labels
    trees = [cKDTree(scene.objects[n].points) if len(scene.objects[n]) else None for n in names]
    dists = np.stack([t.query(pts)[0] if t is not None else np.full(len(pts), np.inf) for t in trees])
    owner = np.argmin(dists, axis=0)
    near = dists[owner, np.arange(len(owner))] < touching
    for i, n in enumerate(names):
        obj = scene.objects[n].points
        if len(obj) == 0:
            continue
        inside = np.all((pts >= obj.min(axis=0) - box_margin) & (pts <= obj.max(axis=0) + box_margin), axis=1)
        for lab in np.unique(labels[inside]):
            members = labels == lab
            if inside[members].mean() >= 0.5:
                owner[members & ~near], near = i, near | members
    if not near.any():
        return scene
    objects = dict(scene.objects)
    for i, n in enumerate(names):
        take = np.flatnonzero(near & (owner == i))
        if len(take):
            objects[n] = _concat(objects[n], scene.obstacles.select(take))
    keep = np.flatnonzero(~near)
    return replace(scene, objects=objects, obstacles=scene.obstacles.select(keep),
                   obstacle_labels=scene.obstacle_labels[keep])


def _concat(a: PointCloud, b: PointCloud) -> PointCloud:
    cols = None if a.colors is None or b.colors is None else np.concatenate([a.colors, b.colors])
    return PointCloud(points=np.concatenate([a.points, b.points]), colors=cols)


class SensorWorldModel:
    """Builds :class:`PerceivedWorld` s from observations (holds the robot's model and its renderer).

    Args:
        config: the world-model options.
        robot_model: the robot's own model (a new one by default).
    """

    def __init__(self, config: WorldModelConfig | None = None, robot_model: RobotModel | None = None) -> None:
        self.config = config or WorldModelConfig()
        self.robot = robot_model or RobotModel()
        self.filter = RobotSelfFilter(self.robot)

    def build(self, obs: Observation, seeds: dict[str, np.ndarray], rng: np.random.Generator) -> PerceivedWorld:
        """The world model of ``obs``; ``seeds``: object name -> (K, 3) lifted points of the pointed objects.

        Raises:
            hiwe.world.plane.PlaneNotFoundError: no support surface in the cloud (an ObservationError).
        """
        masks = self.filter.masks(obs)
        cloud = filter_cloud(obs.cameras, masks)
        plane = fit_table_plane(cloud.points, rng=rng)
        scene = _absorb_touching(segment_scene(cloud, plane, seeds), TOUCHING, BOX_MARGIN)
        return PerceivedWorld(cloud=cloud, plane=plane, scene=scene, robot_masks=masks)

    def close(self) -> None:
        """Release the renderer."""
        self.filter.close()
