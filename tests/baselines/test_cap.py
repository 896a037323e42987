"""Code-as-Policies episodes whose program comes over HTTP from the loopback chat server, executed in simulation."""

from __future__ import annotations

import json

import pytest
from episodes import run
from llm_server import ok

from hiwe.baselines.cap import SYSTEM_PROMPT, CaPAgent, extract_program
from hiwe.env import TaskEnv
from hiwe.errors import ConfigError, ProgramSyntaxError
from hiwe.pipeline import AgentConfig, make_agent
from hiwe.planning.config import OpenAIPlannerConfig, PlannerConfig

pytest.importorskip("openai")

PUT = """Here is the program.
```python
# put the block on the target
pick('block')
place_on('target')
```"""

PUSH = """```python
goal = get_obj_pos('target')
push('block', [goal[0], goal[1]])
```"""


def cap_config(server, **kw) -> AgentConfig:
    return AgentConfig(policy="cap", planner=PlannerConfig(backend="openai", openai=OpenAIPlannerConfig(
        model="deepseek-chat", base_url=server.base_url, retry_backoff_s=0.01, **kw)))


@pytest.mark.slow
@pytest.mark.parametrize(("task", "answer"), [("put_block", PUT), ("push_block", PUSH)])
def test_cap_completes_a_task_with_a_served_program(task, answer, chat_server):
    chat_server.default = lambda body: ok(answer)
    agent = make_agent(cap_config(chat_server))
    assert isinstance(agent, CaPAgent)
    res, art = run(agent, task, 0)
    assert res.success, res.failure_reason
    assert len(chat_server.requests) == 1
    sent = chat_server.requests[0]["body"]["messages"]
    assert sent[0]["content"] == SYSTEM_PROMPT
    assert sent[1]["content"].startswith("objects = ['block', 'target']\n# ")
    assert res.info["policy"] == "cap" and res.info["answers"] == [answer]
    assert res.info["programs"] == [extract_program(answer)]
    assert art.plan is not None and res.info["plan_text"] == art.plan.raw_text
    json.dumps(res.info)  # the answers are stored with the episode


HOSTILE = """```python
import os
os.system('touch {marker}')
```"""


@pytest.mark.slow
def test_a_hostile_program_is_refused_fed_back_and_a_corrected_one_runs(chat_server, tmp_path):
    marker = tmp_path / "marker"
    chat_server.script = [ok(HOSTILE.format(marker=marker)), ok("pick('blok')\nplace_on('target')"), ok(PUT)]
    res, _ = run(make_agent(cap_config(chat_server)), "put_block", 1)
    assert res.success, res.failure_reason
    assert not marker.exists()
    errors = res.info["attempt_errors"]
    assert errors[0].startswith("ProgramRefusedError: line 1: import")
    assert errors[1].startswith("ProgramRuntimeError: line 1: unknown object 'blok'")
    second = chat_server.requests[1]["body"]["messages"]
    assert second[-1]["role"] == "user" and "ProgramRefusedError" in second[-1]["content"]
    assert len(chat_server.requests) == 3


@pytest.mark.slow
def test_a_program_that_never_stops_ends_the_episode_in_the_plan_stage(chat_server):
    chat_server.default = lambda body: ok("while True:\n    x = 1")
    res, _ = run(make_agent(cap_config(chat_server, plan_retries=1)), "put_block", 0)
    assert not res.success
    assert res.failure.stage == "plan" and res.failure.error_type == "ProgramLimitError"
    assert "evaluation steps" in res.failure.message and len(chat_server.requests) == 2
    assert len(res.info["programs"]) == 2


def test_cap_needs_a_language_model_planner():
    with pytest.raises(ConfigError, match="writes programs with a language model"):
        make_agent(AgentConfig(policy="cap"))


def test_answers_without_code_are_typed_errors():
    assert extract_program("```py\nx = 1\n```\ntext\n```python\ny = 2\n```") == "x = 1\ny = 2"
    assert extract_program("<think>hmm</think>pick('a')") == "pick('a')"
    with pytest.raises(ProgramSyntaxError):
        extract_program("<think>only thoughts</think>")


@pytest.mark.slow
def test_programs_are_cached_apart_from_plans_and_replayed(chat_server, llm_env):
    chat_server.default = lambda body: ok(PUT)
    agent = make_agent(cap_config(chat_server))
    env = TaskEnv("put_block")
    try:
        first, _ = agent.run_episode(env, 2)
        second, _ = agent.run_episode(env, 2)  # the same scene and prompt: answered from the cache
    finally:
        env.close()
    assert first.success and second.success
    assert len(chat_server.requests) == 1 and second.info["programs"] == first.info["programs"]
    assert any(llm_env.rglob("*.json"))
    # the 3DLLM planner on the same model and server is not answered with the cached program
    from hiwe.planning.base import make_planner_from_config

    planner = make_planner_from_config(cap_config(chat_server).planner)
    assert planner._cache_identity() != agent.planner._cache_identity()
