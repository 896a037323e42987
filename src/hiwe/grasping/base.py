"""The grasp-generator contract: an object-centred cloud in, candidate gripper poses out.

HGM (:mod:`hiwe.grasping.hgm`) crops the scene, asks a registered generator for candidates, filters them for
collision and selects one. A generator only proposes; it neither filters nor selects. Generators are registered
in :data:`hiwe.grasping.GRASP_GENERATORS` by name (``"antipodal"`` is the built-in geometric sampler; a learned
one such as M2T2 registers the same way and converts its poses with :func:`tcp_from_hand_base`).

Pose convention (see :mod:`hiwe.types`): a (4, 4) world-frame pose whose rotation columns are (x = finger-closing
axis, y = z cross x, z = approach direction) and whose origin is the TCP, midway between the fingertip pads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hiwe.geometry.cloud import PointCloud

#: M2T2 / Contact-GraspNet place the pose origin at the Panda hand base, this far behind the fingertip-pad
#: centre along the approach axis (metres; specs/formats.md).
M2T2_HAND_DEPTH = 0.1034


@dataclass(frozen=True)
class GraspRequest:
    """What HGM gives a generator.

    Attributes:
        target: the object-centred cloud (world frame, metres) with ``normals`` set.
        scene: the whole fused scene cloud (table and neighbours included), for generators that want context.
        center: (3,) the object centre HGM will select around, world frame, metres.
        preferred_approach: (3,) unit approach direction to favour (world frame).
        cone_deg: half-angle of the preferred-approach cone, degrees.
        n_candidates: how many poses to propose (an upper bound).
        max_width: widest contact-to-contact distance the gripper can take, metres.
    """

    target: PointCloud
    scene: PointCloud
    center: np.ndarray
    preferred_approach: np.ndarray
    cone_deg: float
    n_candidates: int
    max_width: float


@dataclass(frozen=True)
class GraspCandidates:
    """Proposed grasps, P of them (P may be 0).

    Attributes:
        poses: (P, 4, 4) world-frame TCP poses (columns closing, z x closing, approach; origin = TCP).
        widths: (P,) contact-to-contact distance along the closing axis, metres.
        centers: (P, 3) grasp centres (midpoint of the two contacts), world frame, metres; equal to the TCP
            position as generated.
        quality: (P,) generator-specific score in [0, 1], higher is better (informative only; HGM's selection
            rule does not use it).
    """

    poses: np.ndarray
    widths: np.ndarray
    centers: np.ndarray
    quality: np.ndarray

    def __post_init__(self) -> None:
        p = len(self.poses)
        if self.poses.shape != (p, 4, 4) or self.widths.shape != (p,) or self.centers.shape != (p, 3):
            raise ValueError(
                f"inconsistent candidate arrays: poses {self.poses.shape}, widths {self.widths.shape}, "
                f"centers {self.centers.shape}"
            )
        if self.quality.shape != (p,):
            raise ValueError(f"quality must be ({p},), got {self.quality.shape}")

    def __len__(self) -> int:
        return len(self.poses)

    @classmethod
    def empty(cls) -> GraspCandidates:
        """No candidates."""
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 3)), np.zeros(0))

    def select(self, index: np.ndarray) -> GraspCandidates:
        """The candidates at ``index`` (boolean mask or integer indices)."""
        return GraspCandidates(self.poses[index], self.widths[index], self.centers[index], self.quality[index])


class GraspGenerator(Protocol):
    """Proposes grasp poses on an object-centred cloud.

    ``generate`` must be deterministic given ``rng``'s state, return poses in the convention above with
    right-handed orthonormal rotations, and return an empty :class:`GraspCandidates` (not raise) when it finds
    nothing; HGM turns that into a GraspError naming the reason.
    """

    name: str

    def generate(self, request: GraspRequest, rng: np.random.Generator) -> GraspCandidates:
        """Candidate grasps for ``request.target``."""
        ...


def tcp_from_hand_base(poses: np.ndarray, depth: float = M2T2_HAND_DEPTH) -> np.ndarray:
    """Convert (P, 4, 4) hand-base-origin poses (M2T2's) to TCP-origin poses: origin moved ``depth`` along z."""
    out = np.array(poses, dtype=float, copy=True).reshape(-1, 4, 4)
    out[:, :3, 3] += depth * out[:, :3, 2]
    return out
