"""The world-model stage's configuration: where the agent's picture of the scene comes from.

``sensor`` builds it from what a real robot has: the cameras' RGB-D frames and calibration, the arm's
measured joint state and the robot's own model (:mod:`hiwe.world.model`). ``simulator`` is PRIVILEGED: obstacles
and robot removal from the renderer's instance segmentation and motion checked against a copy of the true MuJoCo
scene, kept as a ceiling and for debugging; it is still the default, until the sensor world reaches its success goal
(BENCHMARKS.md, section world).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hiwe.errors import ConfigError


@dataclass(frozen=True)
class WorldModelConfig:
    """Where obstacles, the robot-free cloud and the collision world come from, and their resolution."""

    backend: Literal["sensor", "simulator"] = "sensor"
    """sensor (the default): RGB-D + calibration + joint state + the robot's own model; simulator: PRIVILEGED
    segmentation and the true MuJoCo scene, kept as a ceiling and for debugging"""
    voxel: float = 0.01
    """occupancy voxel edge of the collision world, m"""
    margin: float = -0.008
    """extra clearance kept from perceived occupied space, m; negative: tolerated penetration. The checker already
    keeps half a voxel plus its 4 mm surface step from occupied voxel centres, so -0.008 with 1 cm voxels leaves
    about 1 mm (contact moves touch their objects; measured on 4 contact-heavy tasks: 11/12 vs 5/12 at 0)"""
    obstacle_points: int = 12
    """points per perceived obstacle cluster given to the planner"""
    denoise: bool = True
    """median-filter (5 x 5) a frame's depth when its noise, estimated from the frame itself, exceeds
    denoise_threshold at its median depth (hiwe.world.denoise; exact depth passes untouched)"""
    denoise_threshold: float = 0.001
    """estimated depth noise (standard deviation at the frame's median depth) above which it is filtered, m"""
    refine_extrinsics: bool = True
    """correct each camera's pose against the robot's own body seen at its measured joint state (point-to-plane
    ICP; a camera that sees too little of the robot against the others; hiwe.world.extrinsics); a pose that
    already agrees is left alone"""
    noisy_min_points: int = 3
    """points of the fused cloud (4 mm voxels) a 'voxel' of the collision world needs when the depth was noisy
    (denoised): isolated noise points leave space free; with exact depth every point counts"""
    reobserve: bool = True
    """observe again after each gripper command (the arm has changed the scene) before planning the next motion"""

    def __post_init__(self) -> None:
        if not self.denoise_threshold > 0 or self.noisy_min_points < 1:
            raise ConfigError(f"--world.denoise_threshold must be > 0 and --world.noisy_min_points >= 1 (got "
                              f"{self.denoise_threshold}, {self.noisy_min_points})")
        if not self.voxel > 0 or self.obstacle_points < 0:
            raise ConfigError(f"--world.voxel must be > 0 and --world.obstacle_points >= 0 (got "
                              f"{self.voxel}, {self.obstacle_points})")

    def check_suite(self, suite: str) -> None:
        """Refuse the sensor-only world on a suite it does not model (robosuite's scenes: another robot mount,
        table and camera set; its robot model and self-filter are HiWE's Panda in HiWE's cell).

        Raises:
            ConfigError: naming the option that runs it.
        """
        if suite != "hiwe" and not self.privileged:
            raise ConfigError(f"the sensor-only world models HiWE's own cell; suite {suite!r} runs with "
                              f"--world.backend simulator (PRIVILEGED)")

    @property
    def privileged(self) -> bool:
        """True for the simulator's ground-truth world model."""
        return self.backend == "simulator"
