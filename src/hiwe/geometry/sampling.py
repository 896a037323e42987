"""Farthest-point sampling, shared by the oracle pointer (pixels) and the world model (3D points)."""

from __future__ import annotations

import numpy as np


def farthest_point_order(points: np.ndarray, n: int, first: int | None = None) -> np.ndarray:
    """Indices of up to ``n`` of ``points`` (N, D) spread over the set: the first is ``first`` (default: the point
    nearest the centroid), each next one the point farthest from those already chosen. Returns (min(n, N),) int
    indices."""
    points = np.asarray(points, dtype=float)
    if n <= 0 or len(points) == 0:
        return np.zeros(0, dtype=int)
    if first is None:
        first = int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    chosen = [first]
    dist = np.linalg.norm(points - points[first], axis=1)
    for _ in range(min(n, len(points)) - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(points - points[nxt], axis=1))
    return np.asarray(chosen, dtype=int)
