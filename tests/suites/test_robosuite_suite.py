"""The suite registry and the evaluation harness with ``--suite robosuite``."""

from __future__ import annotations

import pytest

from hiwe.errors import ConfigError
from hiwe.eval.config import EvalConfig
from hiwe.eval.presets import resolve_tasks
from hiwe.perception.config import PointerConfig
from hiwe.suites import SUITES
from hiwe.world.config import WorldModelConfig


def test_suites_are_registered():
    assert SUITES.names() == ["hiwe", "robosuite"]
    assert SUITES.get("robosuite").tasks() == ["Door", "Lift", "NutAssemblySquare", "PickPlaceCan", "Stack"]
    assert "pick_and_lift" in SUITES.get("hiwe").tasks()


def test_eval_resolves_the_suites_tasks():
    assert resolve_tasks(EvalConfig(suite="robosuite", tasks=("Lift",))) == ["Lift"]
    assert resolve_tasks(EvalConfig(suite="robosuite", tasks=("all",))) == SUITES.get("robosuite").tasks()
    with pytest.raises(ConfigError, match="unknown task 'pick_and_lift'"):
        resolve_tasks(EvalConfig(suite="robosuite", tasks=("pick_and_lift",)))
    with pytest.raises(ConfigError, match="--tasks"):
        resolve_tasks(EvalConfig(suite="robosuite", preset="main"))
    with pytest.raises(ConfigError, match="unknown suite"):
        EvalConfig(suite="nope")


def test_robosuite_grasps_physically_only():
    with pytest.raises(ConfigError, match="friction"):
        SUITES.get("robosuite").make_env("Lift", grasp_mode="attach")


def test_eval_refuses_the_sensor_world_on_robosuite():
    from hiwe.eval.presets import resolve_variants

    with pytest.raises(ConfigError, match="--world.backend simulator"):
        resolve_variants(EvalConfig(suite="robosuite", tasks=("Lift",)))
    cfg = EvalConfig(suite="robosuite", tasks=("Lift",), world=WorldModelConfig(backend="simulator"),
                     pointer=PointerConfig(backend="oracle"))
    assert resolve_variants(cfg)[0].agent.world.privileged
