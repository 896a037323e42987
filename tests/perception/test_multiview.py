"""Multi-view pointing: the agent points on each configured camera and the lifted points merge by object name."""

import numpy as np
import pytest

from hiwe.commands.run import RunConfig
from hiwe.env import TaskEnv
from hiwe.errors import ConfigError, PointParseError
from hiwe.geometry.lifting import lift_points
from hiwe.perception import POINTERS
from hiwe.perception.config import PointerConfig, QwenPointerConfig
from hiwe.perception.oracle import OraclePointer
from hiwe.pipeline import AgentConfig, HiWEAgent


@pytest.fixture(scope="module")
def env():
    e = TaskEnv("pick_and_lift")
    yield e
    e.close()


def test_points_from_two_views_merge_into_one_object(env):
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(cameras=("front", "right_shoulder"))))
    res, art = agent.run_episode(env, 0)
    views = art.pointed_views
    assert [v.camera for v in views] == ["front", "right_shoulder"] and art.pointed is views[0]
    obs = art.observation
    expected = sum(len(lift_points(obs.cameras[v.camera], v.points["red block"])) for v in views)
    obj = art.scene.object("red block")
    assert len(obj.points) == expected > len(views[0].points["red block"])
    # The colours lifted for HGM are the first view's only: the RGB under its rounded pixels, in its order.
    uv = np.rint(views[0].points["red block"]).astype(int)
    np.testing.assert_array_equal(obj.colors, obs.cameras["front"].rgb[uv[:, 1], uv[:, 0]])
    # Both views see the same cube: its merged points stay within a cube's size of each other.
    assert np.all(obj.extent < 0.08)
    assert set(res.info["pointer_answers"]) == {"front", "right_shoulder"}
    assert res.success, res.failure_reason


class _BlindOnLeft(OraclePointer):
    """The oracle, except that its answer on the left shoulder camera cannot be parsed."""

    name = "oracle"  # told the task's objects, as the oracle is

    def point(self, frame, instruction):
        if frame.name == "left_shoulder":
            raise PointParseError("scripted: unreadable answer")
        return super().point(frame, instruction)


def test_a_failing_view_is_recorded_and_the_others_are_used(env, monkeypatch):
    monkeypatch.setattr(POINTERS, "_targets", {**POINTERS._targets, "blind_left": _BlindOnLeft})
    cfg = PointerConfig(backend="blind_left", cameras=("left_shoulder", "front"))
    res, art = HiWEAgent(AgentConfig(pointer=cfg)).run_episode(env, 1)
    assert [v.camera for v in art.pointed_views] == ["front"]
    assert set(art.pointing_failures) == {"left_shoulder"}
    assert "left_shoulder" in res.info["pointing_failures"]
    assert res.failed_stage != "point"
    # Every view failing ends the episode at the point stage with the first view's error.
    cfg = PointerConfig(backend="blind_left", cameras=("left_shoulder",))
    res, _ = HiWEAgent(AgentConfig(pointer=cfg)).run_episode(env, 1)
    assert res.failure.stage == "point" and res.failure.error_type == "PointParseError"


def test_a_camera_that_is_not_observed_is_an_observation_error(env):
    res, _ = HiWEAgent(AgentConfig(pointer=PointerConfig(cameras=("front", "ceiling")))).run_episode(env, 0)
    assert res.failure.stage == "observe" and res.failure.error_type == "ObservationError"
    assert "ceiling" in res.failure.message  # names the camera


def test_model_options_reach_the_backend_and_wrong_ones_are_config_errors(env):
    with pytest.raises(ConfigError, match="--pointer.qwen.model is set"):  # the oracle takes no model
        RunConfig(pointer=PointerConfig(qwen=QwenPointerConfig(model="/nowhere")))
    with pytest.raises(ConfigError, match="/nowhere"):  # no checkpoint there: refused before any episode
        HiWEAgent(AgentConfig(pointer=PointerConfig(backend="qwen", qwen=QwenPointerConfig(model="/nowhere"))))
    with pytest.raises(ConfigError, match="needs a model: --pointer.qwen.model"):
        HiWEAgent(AgentConfig(pointer=PointerConfig(backend="qwen")))
