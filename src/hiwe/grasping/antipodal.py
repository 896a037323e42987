"""The built-in geometric grasp generator: antipodal point pairs on the object-centred cloud.

A pair of surface points (p_i, p_j) is antipodal when the segment between them lies inside both points' friction
cones: the outward normal at p_i points against the segment direction and the one at p_j along it, each within
``friction_deg``. Pairs are chosen spread out over the object (farthest-point sampling of their centres and
axes), so that the candidates cover it evenly whatever the selection rule. Each chosen pair gives a closing axis
(the mean of the two inward normals, so a face pair closes exactly along the face normal), a grasp centre (the
contacts' midpoint, which becomes the TCP) and a width; the approach direction is then swept about the closing
axis, around the preferred approach first.

Everything is vectorised: the all-pairs test runs on a random subsample of at most ``max_points`` points.
"""

from __future__ import annotations

import numpy as np

from hiwe.grasping.base import GraspCandidates, GraspRequest

#: Approaches whose z component exceeds this come from below the object (and the table): never proposed.
MAX_UPWARD_APPROACH = 1e-6


class AntipodalGenerator:
    """Antipodal pair sampler.

    Args:
        max_points: subsample of the target cloud used for the all-pairs test.
        friction_deg: friction-cone half-angle of the antipodal test, degrees.
        min_width: narrowest pair, metres (rejects pairs of neighbouring points on folded surfaces).
        width_clearance: the pair must fit ``max_width - width_clearance`` (room for the fingers to open).
        cone_rotations: approaches per pair spread over [-cone, +cone] about the preferred one.
        side_rotations: extra approach angles (degrees about the closing axis from the preferred one) proposed
            as fall-backs outside the cone.
        sampling: how pairs are chosen among the antipodal ones: ``"diverse"`` (farthest-point sampling of their
            centres and closing axes, so the candidates cover the object evenly) or ``"uniform"`` (at random).
        axis_weight: metres that two orthogonal closing axes count for in the diversity distance.
        max_pairs: antipodal pairs kept (at random) before the diversity sampling.
    """

    name = "antipodal"

    def __init__(
        self,
        max_points: int = 500,
        friction_deg: float = 15.0,
        min_width: float = 0.004,
        width_clearance: float = 0.004,
        cone_rotations: int = 5,
        side_rotations: tuple[float, ...] = (-90.0, 90.0, 180.0),
        sampling: str = "diverse",
        axis_weight: float = 0.05,
        max_pairs: int = 20000,
    ) -> None:
        if max_points < 2 or cone_rotations < 1 or not 0 < friction_deg < 90:
            raise ValueError("need max_points >= 2, cone_rotations >= 1 and 0 < friction_deg < 90")
        if sampling not in ("diverse", "uniform"):
            raise ValueError(f"sampling must be 'diverse' or 'uniform', got {sampling!r}")
        self.max_points = int(max_points)
        self.friction_deg = float(friction_deg)
        self.min_width = float(min_width)
        self.width_clearance = float(width_clearance)
        self.cone_rotations = int(cone_rotations)
        self.side_rotations = tuple(float(a) for a in side_rotations)
        self.sampling = sampling
        self.axis_weight = float(axis_weight)
        self.max_pairs = int(max_pairs)

    def rotations_deg(self, cone_deg: float) -> np.ndarray:
        """Approach angles about the closing axis, degrees, in-cone ones first (0 = nearest the preferred)."""
        cone = min(float(cone_deg), 180.0)
        inner = np.linspace(-cone, cone, self.cone_rotations) if self.cone_rotations > 1 else np.zeros(1)
        inner = inner[np.argsort(np.abs(inner), kind="stable")]
        side = [a for a in self.side_rotations if abs((a + 180.0) % 360.0 - 180.0) > cone + 1e-6]
        out: list[float] = []
        for a in (*inner, *side):
            if all(abs(((a - b) + 180.0) % 360.0 - 180.0) > 1e-6 for b in out):
                out.append(float(a))
        return np.array(out)

    def pairs(
        self, points: np.ndarray, normals: np.ndarray, max_width: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All antipodal pairs among (M, 3) ``points`` with outward unit ``normals``.

        Returns:
            i, j: (K,) int indices, the segment from points[i] to points[j] entering the object at i.
            quality: (K,) in [0, 1], 1 when both normals lie exactly on the segment.
        """
        d = points[None, :, :] - points[:, None, :]  # d[i, j] = p_j - p_i
        dist = np.linalg.norm(d, axis=2)
        ok = (dist > self.min_width) & (dist <= max_width - self.width_clearance)
        np.fill_diagonal(ok, False)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = d / dist[:, :, None]
        ci = np.einsum("ik,ijk->ij", normals, u)  # n_i . u: must be <= -cos(friction)
        cj = np.einsum("jk,ijk->ij", normals, u)  # n_j . u: must be >= cos(friction)
        cosf = np.cos(np.deg2rad(self.friction_deg))
        ok &= (ci <= -cosf) & (cj >= cosf)
        ok = np.triu(ok, 1)  # (i, j) and (j, i) are the same pair
        i, j = np.nonzero(ok)
        worst = np.minimum(-ci[i, j], cj[i, j])
        return i, j, np.clip((worst - cosf) / (1.0 - cosf), 0.0, 1.0)

    def diverse(self, center: np.ndarray, axis: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
        """Indices of ``k`` of the (K, 3) pair centres/closing axes spread out by farthest-point sampling.

        Distance = centre distance (metres) + ``axis_weight`` x (1 - |cos| between the closing axes), so pairs at
        the same place closing along other axes count as distinct. The first pick is random (seeded).
        """
        n = len(center)
        if k >= n:
            return np.arange(n)
        chosen = np.empty(k, dtype=np.int64)
        chosen[0] = rng.integers(n)
        dist = np.full(n, np.inf)
        for m in range(1, k):
            c = chosen[m - 1]
            d = np.linalg.norm(center - center[c], axis=1) + self.axis_weight * (1.0 - np.abs(axis @ axis[c]))
            dist = np.minimum(dist, d)
            chosen[m] = int(np.argmax(dist))
        return chosen

    def generate(self, request: GraspRequest, rng: np.random.Generator) -> GraspCandidates:
        """Sample antipodal pairs (spread out, or uniformly) and sweep approaches about each pair's closing axis."""
        target = request.target
        if target.normals is None:
            raise ValueError("the antipodal generator needs a target cloud with normals")
        n = len(target)
        if n < 2:
            return GraspCandidates.empty()
        sub = rng.choice(n, size=min(n, self.max_points), replace=False)
        p, nrm = target.points[sub], target.normals[sub]
        i, j, quality = self.pairs(p, nrm, request.max_width)
        if len(i) == 0:
            return GraspCandidates.empty()
        phis = np.deg2rad(self.rotations_deg(request.cone_deg))
        # About one rotation per pair (the one opposite the preferred approach) comes from below and is dropped.
        per_pair = max(1, len(phis) - 1)
        n_pairs = min(len(i), max(1, -(-request.n_candidates // per_pair)))
        if len(i) > self.max_pairs:  # bound the diversity sampling's cost
            keep = rng.choice(len(i), size=self.max_pairs, replace=False)
            i, j, quality = i[keep], j[keep], quality[keep]

        seg = p[j] - p[i]
        axis = nrm[j] - nrm[i]  # outward at j, inward at i: both along the segment
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        flip = np.einsum("ij,ij->i", axis, seg) < 0
        axis[flip] *= -1.0
        center = (p[i] + p[j]) / 2.0
        width = np.abs(np.einsum("ij,ij->i", seg, axis))
        if self.sampling == "diverse":
            pick = self.diverse(center, axis, n_pairs, rng)
        else:
            pick = rng.choice(len(i), size=n_pairs, replace=False)
        axis, center, width, quality = axis[pick], center[pick], width[pick], quality[pick]

        # Approach basis in the plane normal to the closing axis: b1 = the preferred approach projected.
        pref = np.asarray(request.preferred_approach, dtype=float)
        b1 = pref[None, :] - (axis @ pref)[:, None] * axis
        bad = np.linalg.norm(b1, axis=1) < 1e-3
        if bad.any():
            helper = np.where(np.abs(axis[bad, 2:3]) < 0.9, [[0.0, 0.0, -1.0]], [[1.0, 0.0, 0.0]])
            b1[bad] = helper - np.einsum("ij,ij->i", helper, axis[bad])[:, None] * axis[bad]
        b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
        b2 = np.cross(axis, b1)
        z = np.cos(phis)[None, :, None] * b1[:, None, :] + np.sin(phis)[None, :, None] * b2[:, None, :]  # (S, R, 3)
        x = np.broadcast_to(axis[:, None, :], z.shape)
        y = np.cross(z, x)
        keep = z[..., 2] <= MAX_UPWARD_APPROACH
        s_idx, _ = np.nonzero(keep)
        poses = np.zeros((len(s_idx), 4, 4))
        poses[:, :3, 0] = x[keep]
        poses[:, :3, 1] = y[keep]
        poses[:, :3, 2] = z[keep]
        poses[:, :3, 3] = center[s_idx]
        poses[:, 3, 3] = 1.0
        m = min(len(poses), request.n_candidates)
        return GraspCandidates(poses[:m], width[s_idx][:m], center[s_idx][:m], quality[s_idx][:m])
