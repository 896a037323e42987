"""The unchanged HiWE pipeline (oracle pointer, rules planner; the PRIVILEGED simulator world: robosuite's cell is not
the one HiWE's sensor world models) on robosuite's tasks, judged by _check_success()."""

from __future__ import annotations

import numpy as np
import pytest

from hiwe.errors import ConfigError
from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig
from hiwe.world.config import WorldModelConfig

SIMULATOR_WORLD = AgentConfig(pointer=PointerConfig(backend="oracle"), world=WorldModelConfig(backend="simulator"))


def test_reset_is_reproducible_from_the_seed(lift_env):
    lift_env.reset(4)
    a = lift_env.world.body_pos("cube_main")
    lift_env.reset(5)
    b = lift_env.world.body_pos("cube_main")
    lift_env.reset(4)
    np.testing.assert_allclose(lift_env.world.body_pos("cube_main"), a, atol=1e-12)
    assert np.linalg.norm(a - b) > 1e-4
    assert not lift_env.evaluate().success


def test_the_arm_holds_still_under_the_servos(lift_env):
    lift_env.reset(0)
    w = lift_env.world
    q0 = w.q
    w.step(500)
    assert np.max(np.abs(w.q - q0)) < 1e-3
    assert np.max(np.abs(w.data.qvel[w.arm_dof])) < 1e-3


def test_lift_succeeds_for_fixed_seeds(lift_env):  # ~10 s: kept in the fast tier
    agent = HiWEAgent(SIMULATOR_WORLD)
    results = [agent.run_episode(lift_env, seed)[0] for seed in range(5)]
    ok = [r.success for r in results]
    assert sum(ok) >= 4, [(r.seed, r.failed_stage, r.failure_reason) for r in results]
    assert all(r.info["check"] == "robosuite Lift._check_success()" for r in results)


def test_the_sensor_world_refuses_robosuite_before_the_episode(lift_env):
    with pytest.raises(ConfigError, match="--world.backend simulator"):
        HiWEAgent().run_episode(lift_env, 0)
