"""Fixtures of the language-model planner tests: a scene (the loopback chat server and the clean environment are
in tests/conftest.py)."""

from __future__ import annotations

import numpy as np
import pytest
from llm_server import GOOD_PLAN, cube

from hiwe.types import SceneDescription, SceneObject, Workspace


@pytest.fixture(autouse=True)
def _clean_llm_env(llm_env):
    """Every test here runs in :func:`llm_env`'s clean environment (tests/conftest.py)."""
    return llm_env


@pytest.fixture
def block_scene() -> SceneDescription:
    """A red block and a target patch; obstacle points of a mug in between."""
    g = np.linspace(-0.08, 0.08, 5)
    patch = np.array([(0.45 + a, 0.15 + b, 0.001) for a in g for b in g])
    lo, hi = patch.min(axis=0), patch.max(axis=0)
    target = SceneObject(name="target", points=patch, center=(lo + hi) / 2, extent=hi - lo)
    mug = np.array([(0.42 + 0.03 * np.cos(a), 0.0 + 0.03 * np.sin(a), z)
                    for a in np.linspace(0, 2 * np.pi, 6, endpoint=False) for z in (0.02, 0.08)])
    return SceneDescription(instruction="put the red block on the target", objects=(cube("red block", (0.4, -0.15)),
                            target), obstacles=mug, workspace=Workspace(), gripper_open=True,
                            tcp_position=np.array([0.3, 0.0, 0.45]))


@pytest.fixture
def good_plan() -> str:
    return GOOD_PLAN
