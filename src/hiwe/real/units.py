"""Conversions between SI units and the piper_sdk's integer units, in one place.

The SDK (``C_PiperInterface_V2``) speaks integers: joint angles and Euler angles in 0.001 degree, positions in
0.001 mm, the gripper opening in 0.001 mm and its effort in 0.001 N/m. Everything above this module is radians,
metres and newtons.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: SDK angle units per radian (0.001 degree).
MDEG_PER_RAD = 180_000.0 / math.pi
#: SDK length units per metre (0.001 mm).
UM_PER_M = 1_000_000.0


def rad_to_mdeg(q: float | Sequence[float] | np.ndarray) -> list[int]:
    """Radians -> SDK integers (0.001 degree), rounded to the nearest; a scalar gives a one-element list."""
    return [int(round(float(v) * MDEG_PER_RAD)) for v in np.atleast_1d(np.asarray(q, dtype=float))]


def mdeg_to_rad(v: int | Sequence[int]) -> np.ndarray:
    """SDK integers (0.001 degree) -> radians, (n,) float."""
    return np.atleast_1d(np.asarray(v, dtype=float)) / MDEG_PER_RAD


def m_to_um(x: float | Sequence[float] | np.ndarray) -> list[int]:
    """Metres -> SDK integers (0.001 mm), rounded to the nearest."""
    return [int(round(float(v) * UM_PER_M)) for v in np.atleast_1d(np.asarray(x, dtype=float))]


def um_to_m(v: int | Sequence[int]) -> np.ndarray:
    """SDK integers (0.001 mm) -> metres, (n,) float."""
    return np.atleast_1d(np.asarray(v, dtype=float)) / UM_PER_M


def effort_to_sdk(newton_per_m: float) -> int:
    """Gripper effort, N/m -> SDK integer (0.001 N/m), clipped to the SDK's 0..5000 (0 to 5 N/m)."""
    return int(np.clip(round(float(newton_per_m) * 1000.0), 0, 5000))
