"""Whole episodes whose plan comes over HTTP from the loopback chat server, executed in simulation."""

from __future__ import annotations

import numpy as np
import pytest
from llm_server import ok, to_pixels

from hiwe.env import TaskEnv
from hiwe.pipeline import AgentConfig, HiWEAgent
from hiwe.planning.base import Planner
from hiwe.planning.config import OpenAIPlannerConfig, PlannerConfig
from hiwe.planning.prompt import build_messages
from hiwe.types import ImageScene

pytest.importorskip("openai")


class _Recorder(Planner):
    """Wraps a planner; keeps the scene it saw and the plan it made."""

    def __init__(self, inner: Planner) -> None:
        self.inner, self.name, self.reads_image = inner, inner.name, inner.reads_image
        self.scenes, self.plans = [], []

    def plan(self, scene, *, rng=None):
        self.scenes.append(scene)
        self.plans.append(self.inner.plan(scene, rng=rng))
        return self.plans[-1]


@pytest.fixture(scope="module")
def env():
    e = TaskEnv("pick_and_lift")
    yield e
    e.close()


def openai_agent(server, **kw) -> HiWEAgent:
    cfg = PlannerConfig(backend="openai", openai=OpenAIPlannerConfig(
        model="deepseek-reasoner", base_url=server.base_url, retry_backoff_s=0.01, **kw))
    return HiWEAgent(AgentConfig(planner=cfg))


def test_pick_and_lift_with_the_plan_served_over_http(env, chat_server, llm_env):
    # The rules planner's plan for seed 0 is what the "model" answers, after some reasoning.
    rules = HiWEAgent()
    rec = rules.planner = _Recorder(rules.planner)
    baseline, _ = rules.run_episode(env, 0)
    assert baseline.success, baseline.failure_reason
    scene, plan_text = rec.scenes[0], rec.plans[0].raw_text
    expected_user = build_messages(scene)[1]["content"]
    answer = "PLAN:\n" + plan_text

    same_scene = []

    def serve(body):
        same_scene.append(body["messages"][1]["content"] == expected_user)
        return ok(answer, reasoning_content="Pre-grasp above the block, descend, close, lift.")

    chat_server.default = serve
    agent = openai_agent(chat_server)
    res, art = agent.run_episode(env, 0)
    assert res.success, (res.failed_stage, res.failure_reason)
    assert res.failed_stage is None and len(chat_server.requests) == 1
    assert same_scene == [True]  # the request held exactly the scene the pipeline lifted for this seed
    assert res.info["plan_text"] == answer
    assert [type(s) for s in art.plan.steps] == [type(s) for s in rec.plans[0].steps]
    assert all(seg.get("tcp_error_m", 0.0) < 0.02 for seg in res.info["segments"])

    # the same episode again: the answer comes from the cache, no request
    res2, _ = openai_agent(chat_server).run_episode(env, 0)
    assert res2.success and len(chat_server.requests) == 1


def test_2d_ablation_episode_plans_in_pixels_and_lifts(env, chat_server):
    rules = HiWEAgent()
    rec = rules.planner = _Recorder(rules.planner)
    rules.run_episode(env, 0)
    scene = rec.scenes[0]
    assert isinstance(scene, ImageScene) and scene.view.camera == "front"  # the rules planner reads the image
    plan_text = "\n".join(ln.split("#")[0].rstrip() for ln in rec.plans[0].raw_text.splitlines())
    chat_server.default = lambda body: ok("PLAN:\n" + to_pixels(plan_text, scene))
    res, art = openai_agent(chat_server, ablation="2d", cache=False).run_episode(env, 0)
    assert res.success, (res.failed_stage, res.failure_reason)
    assert "pixels (" in chat_server.bodies[0]["messages"][1]["content"]
    for a, b in zip(art.plan.waypoints, rec.plans[0].waypoints):  # lifted back to within a few millimetres
        np.testing.assert_allclose(a.position, b.position, atol=0.01)


def test_a_plan_rejected_every_time_ends_the_episode_at_the_plan_stage_unexecuted(env, chat_server):
    chat_server.default = lambda body: ok("PLAN:\nopen\nmove 0.40 0.00 1.50 approach=down yaw=0\nclose\n")
    agent = openai_agent(chat_server, cache=False)
    env.reset(0)
    q0 = env.world.q.copy()
    res, art = agent.run_episode(env, 0)
    assert not res.success and res.failed_stage == "plan"
    assert res.failure.error_type == "OutOfWorkspaceError" and "3 attempts" in res.failure.message
    assert art.plan is None and "segments" not in res.info  # nothing executed
    np.testing.assert_allclose(env.world.q, q0, atol=1e-3)
    assert len(chat_server.requests) == 3


def test_an_endpoint_failure_ends_the_episode_at_the_plan_stage(env, chat_server):
    from llm_server import error

    chat_server.default = lambda body: error(503, "overloaded")
    res, _ = openai_agent(chat_server, cache=False, max_retries=1).run_episode(env, 0)
    assert res.failure.stage == "plan" and res.failure.error_type == "LLMEndpointError"
    assert "503" in res.failure.message
