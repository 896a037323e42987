"""Fixtures for the motion tests (scenes in :mod:`motion_scenes`)."""

from __future__ import annotations

import numpy as np
import pytest
from motion_scenes import build_world

from hiwe.sim.world import World


@pytest.fixture(scope="module")
def bare_world() -> World:
    return build_world()


@pytest.fixture(scope="module")
def wall_world() -> World:
    return build_world(wall=True)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)
