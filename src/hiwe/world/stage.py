"""The agent's observation and world-model stage: from the cameras to the scene description, HGM's cloud and the
collision world of the motions, with either world model (:class:`~hiwe.world.config.WorldModelConfig`).

- ``sensor`` (default): the frames, after the configured sensor faults (:mod:`hiwe.sim.sensors`) and the frame
  checks (unusable cameras dropped), are stripped of the renderer's segmentation before anything but the pointer
  sees them (only the PRIVILEGED oracle pointer reads it); the points are lifted through depth, the world model is
  built from the robot-free cloud (:class:`~hiwe.world.model.SensorWorldModel`), the planner's obstacles are its
  obstacle clusters, HGM gets its cloud and the motions its occupancy (:class:`~hiwe.world.motion.PerceivedScene`).
- ``simulator`` (PRIVILEGED): obstacles and robot removal from the renderer's segmentation, motions checked
  against a copy of the true scene, as before the sensor world existed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from hiwe.errors import ObservationError
from hiwe.geometry.cloud import PointCloud, fuse_frames
from hiwe.geometry.lifting import lift_scene
from hiwe.sim.sensors import EpisodeSensors, SensorConfig
from hiwe.types import ObjectPoints2D, Observation, SceneDescription, Workspace
from hiwe.world.config import WorldModelConfig
from hiwe.world.denoise import denoise_observation
from hiwe.world.extrinsics import refine_extrinsics
from hiwe.world.frames import usable_frames

#: added to the episode seed for the world model's own generator (RANSAC), so the episode's draws are unchanged.
_WORLD_SEED = 0x301D


def without_segmentation(obs: Observation) -> Observation:
    """``obs`` with every frame's instance segmentation removed (what a real camera delivers)."""
    frames = {n: replace(f, segmentation=None, id_to_name={}) for n, f in obs.cameras.items()}
    return replace(obs, cameras=frames)


class WorldStage:
    """Observation and world model of an agent (one per agent; its renderer and sphere fit are reused).

    Args:
        world: the world-model options; ``sensors`` the simulated sensor faults (off by default).
    """

    def __init__(self, world: WorldModelConfig, sensors: SensorConfig) -> None:
        self.config, self.sensors = world, sensors
        self._model = None
        self._faults: EpisodeSensors | None = None

    def observe(self, world, instruction: str, seed: int, *, again: bool = False,
                ) -> tuple[Observation, dict[str, ObservationError]]:
        """Observe, apply the episode's sensor faults, drop unusable frames: (observation, camera -> why dropped).

        The first observation of an episode (``again=False``) starts the episode's faulty sensors from ``seed``;
        a re-observation (``again=True``) keeps their calibration errors and draws new noise and dropouts, as a
        real camera's next frame would.

        Raises:
            CameraLostError: no usable camera is left.
        """
        if not again or self._faults is None or self._faults.seed != int(seed):
            self._faults = EpisodeSensors(self.sensors, seed)
        obs = self._faults(world.observe(instruction))
        return usable_frames(obs, expected=world.cameras)

    def _sensed(self, obs: Observation) -> tuple[Observation, bool]:
        """What the sensor world reads of ``obs`` (no segmentation, depth denoised where it is noisy, each camera's
        pose refined against the robot's body), and whether any frame was noisy (the collision world then asks more
        points of a voxel)."""
        sensed, noisy = without_segmentation(obs), False
        if self.config.denoise:
            sensed, noisy = denoise_observation(sensed, self.config.denoise_threshold)
        if self.config.refine_extrinsics:
            sensed, _ = refine_extrinsics(sensed, self._model.filter)
        return sensed, noisy

    def describe(self, world, obs: Observation, views: list[ObjectPoints2D], *, obstacles: bool, seed: int,
                 ) -> tuple[SceneDescription, Callable[[], PointCloud], object | None]:
        """The planner's scene, a function giving HGM's cloud, and the motions' scene (None: the PRIVILEGED one).

        Raises:
            LiftingError: an object has no valid depth under its points.
            PlaneNotFoundError: no support surface in the robot-free cloud (sensor world).
        """
        if self.config.privileged:
            scene = lift_scene(obs, views, Workspace(), obstacles=obstacles)
            return scene, lambda: fuse_frames(obs.cameras.values()), None
        from hiwe.world.model import SensorWorldModel
        from hiwe.world.motion import PerceivedScene

        if self._model is None:
            self._model = SensorWorldModel(self.config)
        sensed, noisy = self._sensed(obs)
        scene = lift_scene(sensed, views, Workspace(), obstacles=False)
        rng = np.random.default_rng([int(seed), _WORLD_SEED])
        perceived = self._model.build(sensed, {o.name: o.points for o in scene.objects}, rng)
        if obstacles:
            scene = replace(scene, obstacles=perceived.obstacle_points(self.config.obstacle_points))

        def reobserve(previous, moved):  # objects re-grown from where they were seen last or released
            again, _ = self.observe(world, obs.instruction, seed, again=True)
            seeds = {n: c.points for n, c in previous.scene.objects.items() if len(c)} | moved
            return self._model.build(self._sensed(again)[0], seeds, rng)

        motion = PerceivedScene(perceived, self._model.robot, voxel=self.config.voxel, margin=self.config.margin,
                                reobserve=reobserve if self.config.reobserve else None,
                                min_points=self.config.noisy_min_points if noisy else 1)
        return scene, lambda: perceived.cloud, motion

