"""Fixtures for the robosuite suite tests: one environment per task per module (building one takes ~3 s)."""

from __future__ import annotations

import pytest

pytest.importorskip("robosuite")


@pytest.fixture(scope="module")
def lift_env():
    from hiwe.suites.robosuite_env import RobosuiteEnv

    env = RobosuiteEnv("Lift")
    yield env
    env.close()


@pytest.fixture(scope="module")
def stack_env():
    from hiwe.suites.robosuite_env import RobosuiteEnv

    env = RobosuiteEnv("Stack")
    yield env
    env.close()
