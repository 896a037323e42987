"""The planner registry: lazy lookup, typed errors, one decorator."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hiwe.errors import ConfigError, UnknownNameError
from hiwe.planning import base
from hiwe.planning.base import Planner, available_planners, make_planner, planner_class, register_planner
from hiwe.planning.protocol import parse_plan
from hiwe.types import Plan, SceneDescription


def test_import_is_light():
    code = (
        "import sys, hiwe.planning; "
        "heavy = [m for m in ('hiwe.planning.rules', 'hiwe.planning.protocol', 'hiwe.planning.prompt', 'mujoco', "
        "'openai', 'torch') if m in sys.modules]; print(heavy); assert not heavy"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("name", available_planners())
def test_every_registered_planner_imports_and_is_decorated(name):
    cls = planner_class(name)
    assert issubclass(cls, Planner) and cls.name == name


def test_make_planner_builds_rules_with_options():
    p = make_planner("rules", lift_z=0.3)
    assert p.name == "rules" and p.lift_z == 0.3


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(UnknownNameError) as info:
        make_planner("gpt-9")
    assert "unknown planner 'gpt-9'" in str(info.value) and "rules" in str(info.value)
    assert info.value.valid == available_planners()


def test_unknown_option_is_a_config_error():
    with pytest.raises(ConfigError, match="lift_z"):
        make_planner("rules", lift_height=0.3)
    with pytest.raises(ConfigError, match="put_skill"):
        make_planner("rules", put_skill="throw")


class _Fixed(Planner):
    def __init__(self, *, z: float = 0.2) -> None:
        self.z = z

    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        return parse_plan(f"move 0.4 0.0 {self.z}", scene.workspace)


def test_a_decorated_planner_from_elsewhere_is_made_by_name(monkeypatch, scenes):
    monkeypatch.setattr(base.PLANNERS, "_targets", dict(base.PLANNERS._targets))
    register_planner("fixed")(_Fixed)
    assert "fixed" in available_planners()
    p = make_planner("fixed", z=0.3)
    assert isinstance(p, _Fixed)
    plan = p.plan(scenes.scene("anything", ()))
    assert plan.waypoints[0].position[2] == 0.3


def test_registering_a_taken_name_or_a_non_planner_raises(monkeypatch):
    monkeypatch.setattr(base.PLANNERS, "_targets", dict(base.PLANNERS._targets))
    with pytest.raises(ConfigError, match="already registered"):
        register_planner("rules")(_Fixed)
    with pytest.raises(ConfigError, match="not a Planner"):
        register_planner("thing")(dict)


def test_a_declared_but_undecorated_class_is_refused(monkeypatch):
    monkeypatch.setattr(base.PLANNERS, "_targets", {**base.PLANNERS._targets, "ghost": f"{__name__}:_Fixed"})
    with pytest.raises(ConfigError, match="not decorated"):
        planner_class("ghost")
