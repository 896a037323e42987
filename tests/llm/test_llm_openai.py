"""Planner ``openai`` against a loopback chat-completions server: the requests, and every failure as specified."""

from __future__ import annotations

import json
import sys
import time

import numpy as np
import pytest
from llm_server import API_KEY, error, ok

from hiwe.commands.run import RunConfig
from hiwe.errors import (
    ConfigError,
    LLMEmptyAnswerError,
    LLMEndpointError,
    LLMTimeoutError,
    LLMTruncatedError,
    OutOfWorkspaceError,
    PlanParseError,
    TooManyWaypointsError,
)
from hiwe.planning.base import make_planner, make_planner_from_config
from hiwe.planning.config import OpenAIPlannerConfig, PlannerConfig
from hiwe.planning.protocol import PLAN_JSON_SCHEMA, parse_plan, plan_to_json
from hiwe.types import GripperCommand

pytest.importorskip("openai")


def planner(server, **kw):
    opts = dict(model="test-model", base_url=server.base_url, retry_backoff_s=0.01, timeout_s=5.0, cache=False)
    return make_planner("openai", **(opts | kw))


def no_reasoning_sent(bodies) -> bool:
    return all(set(m) == {"role", "content"} for b in bodies for m in b["messages"])


# -- requests and answers -------------------------------------------------------------------------------------------


def test_text_answer_with_deepseek_reasoning_content(chat_server, block_scene, good_plan):
    chat_server.script = [ok("PLAN:\n" + good_plan, reasoning_content="The block is at x 0.4; go above it first.")]
    p = planner(chat_server, temperature=0.2, max_tokens=1234)
    trace = p.plan_with_trace(block_scene, rng=np.random.default_rng(0))
    assert trace.error is None and trace.plan is not None
    assert trace.plan.steps[0] == GripperCommand.OPEN and len(trace.plan.waypoints) == 6
    assert trace.attempts[0].completion.reasoning.startswith("The block is at x 0.4")
    [req] = chat_server.requests
    assert req["path"] == "/v1/chat/completions"
    assert req["headers"]["authorization"] == f"Bearer {API_KEY}"
    body = req["body"]
    assert body["model"] == "test-model" and body["max_tokens"] == 1234 and body["temperature"] == 0.2
    assert isinstance(body["seed"], int) and "response_format" not in body
    assert [m["role"] for m in body["messages"]] == ["system", "user"]
    assert "move X Y Z" in body["messages"][0]["content"] and "PLAN:" in body["messages"][0]["content"]
    user = body["messages"][1]["content"]
    assert '"put the red block on the target"' in user and '"red block"' in user and "Obstacles" in user


def test_same_episode_seed_gives_the_same_request_seed(chat_server, block_scene, good_plan):
    chat_server.default = lambda body: ok(good_plan)
    p = planner(chat_server)
    p.plan(block_scene, rng=np.random.default_rng(7))
    p.plan(block_scene, rng=np.random.default_rng(7))
    p.plan(block_scene, rng=np.random.default_rng(8))
    seeds = [b["seed"] for b in chat_server.bodies]
    assert seeds[0] == seeds[1] != seeds[2]
    planner(chat_server, send_seed=False).plan(block_scene, rng=np.random.default_rng(7))
    assert "seed" not in chat_server.bodies[-1]


def test_vllm_reasoning_field_and_json_schema_structured_output(chat_server, block_scene, good_plan):
    as_json = plan_to_json(parse_plan(good_plan, block_scene.workspace))
    chat_server.script = [ok(as_json, reasoning="vLLM puts the chain of thought here.")]
    p = planner(chat_server, response_format="json_schema")
    trace = p.plan_with_trace(block_scene)
    assert trace.plan is not None and len(trace.plan.waypoints) == 6
    assert trace.attempts[0].completion.all_reasoning == "vLLM puts the chain of thought here."
    body = chat_server.bodies[0]
    rf = body["response_format"]
    assert rf["type"] == "json_schema" and rf["json_schema"]["schema"] == PLAN_JSON_SCHEMA
    assert rf["json_schema"]["strict"] is True
    assert '{"steps"' in body["messages"][0]["content"]  # the prompt teaches the JSON form


def test_think_block_in_content_is_reasoning_ollama_style(chat_server, block_scene, good_plan):
    chat_server.script = [ok(f"<think>\nabove the block, then down\n</think>\n```\n{good_plan}```\n")]
    trace = planner(chat_server).plan_with_trace(block_scene)
    assert trace.plan is not None
    assert trace.attempts[0].completion.all_reasoning == "above the block, then down"


def test_deepseek_json_mode_blank_content_is_asked_again(chat_server, block_scene, good_plan):
    as_json = plan_to_json(parse_plan(good_plan, block_scene.workspace))
    chat_server.script = [ok("", reasoning_content="long thought"), ok(None, reasoning_content="again"),
                          ok(as_json, reasoning_content="ok now")]
    p = planner(chat_server, response_format="json_object")
    trace = p.plan_with_trace(block_scene)
    assert trace.plan is not None and len(trace.attempts) == 3
    assert [a.error.split(":")[0] for a in trace.attempts] == ["LLMEmptyAnswerError", "LLMEmptyAnswerError", ""]
    bodies = chat_server.bodies
    assert all(b["response_format"] == {"type": "json_object"} for b in bodies)
    assert "json" in bodies[0]["messages"][0]["content"].lower()  # DeepSeek's JSON mode needs the word
    assert bodies[0]["messages"] == bodies[1]["messages"] == bodies[2]["messages"]  # asked again, nothing appended
    assert no_reasoning_sent(bodies)


def test_blank_every_time_is_a_typed_error_after_the_budget(chat_server, block_scene):
    chat_server.default = lambda body: ok("   ", reasoning_content="...")
    with pytest.raises(LLMEmptyAnswerError, match="3 attempts"):
        planner(chat_server, plan_retries=2).plan(block_scene)
    assert len(chat_server.requests) == 3


# -- HTTP failures ---------------------------------------------------------------------------------------------------


def test_429_then_success_waits_and_retries(chat_server, block_scene, good_plan):
    chat_server.script = [error(429, "rate limited", retry_after="0.3"), ok(good_plan)]
    t0 = time.perf_counter()
    plan = planner(chat_server, max_retries=2).plan(block_scene)
    assert len(plan.waypoints) == 6 and len(chat_server.requests) == 2
    assert time.perf_counter() - t0 >= 0.3  # the server's Retry-After is honoured


def test_500_then_success(chat_server, block_scene, good_plan):
    chat_server.script = [error(500), error(503), ok(good_plan)]
    plan = planner(chat_server, max_retries=2).plan(block_scene)
    assert len(plan.waypoints) == 6 and len(chat_server.requests) == 3


def test_server_errors_are_retried_a_bounded_number_of_times(chat_server, block_scene):
    chat_server.default = lambda body: error(502, "bad gateway")
    with pytest.raises(LLMEndpointError, match=r"HTTP 502.*in each of 3 tries"):
        planner(chat_server, max_retries=2).plan(block_scene)
    assert len(chat_server.requests) == 3


def test_backoff_doubles(chat_server, block_scene):
    chat_server.default = lambda body: error(500)
    t0 = time.perf_counter()
    with pytest.raises(LLMEndpointError):
        planner(chat_server, max_retries=2, retry_backoff_s=0.15).plan(block_scene)
    assert time.perf_counter() - t0 >= 0.15 + 0.30


def test_client_errors_are_not_retried_and_keep_the_server_message(chat_server, block_scene):
    chat_server.script = [error(400, "reasoning_content is not allowed in the input")]
    with pytest.raises(LLMEndpointError, match="HTTP 400.*reasoning_content is not allowed"):
        planner(chat_server, max_retries=3).plan(block_scene)
    assert len(chat_server.requests) == 1
    chat_server.script = [error(401, f"bad key {API_KEY}")]
    with pytest.raises(LLMEndpointError, match="HTTP 401") as info:
        planner(chat_server, max_retries=3).plan(block_scene)
    assert API_KEY not in str(info.value)  # the key is scrubbed from the server's echo


def test_timeout_is_typed_and_bounded(chat_server, block_scene, good_plan):
    chat_server.default = lambda body: _slow(good_plan)
    t0 = time.perf_counter()
    with pytest.raises(LLMTimeoutError, match=r"no answer within 0.3 s in 2 tries"):
        planner(chat_server, timeout_s=0.3, max_retries=1).plan(block_scene)
    elapsed = time.perf_counter() - t0
    assert len(chat_server.requests) == 2 and elapsed < 2.5


def _slow(content):
    r = ok(content)
    r.delay_s = 5.0
    return r


def test_connection_refused_is_an_endpoint_error(block_scene):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    p = make_planner("openai", model="m", base_url=f"http://127.0.0.1:{port}/v1", max_retries=1,
                     retry_backoff_s=0.01, cache=False)
    with pytest.raises(LLMEndpointError, match="connection failed"):
        p.plan(block_scene)


# -- truncation and rejected plans -----------------------------------------------------------------------------------


def test_truncated_answer_is_never_parsed_and_asked_again_with_more_tokens(chat_server, block_scene, good_plan):
    # the cut answer parses (two valid steps) but is incomplete: it must not be used
    chat_server.script = [ok("PLAN:\nopen\nmove 0.400 -0.150 0.150", finish_reason="length"), ok(good_plan)]
    trace = planner(chat_server, max_tokens=500).plan_with_trace(block_scene)
    assert trace.plan is not None and len(trace.plan.waypoints) == 6
    assert [b["max_tokens"] for b in chat_server.bodies] == [500, 1000]
    assert trace.attempts[0].error.startswith("LLMTruncatedError")


def test_truncated_every_time_raises_after_the_budget_with_capped_growth(chat_server, block_scene):
    chat_server.default = lambda body: ok("", reasoning_content="thinking...", finish_reason="length")
    with pytest.raises(LLMTruncatedError, match="max_tokens"):
        planner(chat_server, max_tokens=100, plan_retries=3).plan(block_scene)
    assert [b["max_tokens"] for b in chat_server.bodies] == [100, 200, 400, 400]


def test_unparseable_answer_is_fed_back_then_the_corrected_plan_is_used(chat_server, block_scene, good_plan):
    chat_server.script = [ok("PLAN:\ngrab the red block and put it down", reasoning_content="secret chain"),
                          ok("PLAN:\n" + good_plan)]
    trace = planner(chat_server).plan_with_trace(block_scene)
    assert trace.plan is not None and len(trace.attempts) == 2
    first, second = chat_server.bodies
    assert len(second["messages"]) == 4
    assert second["messages"][:2] == first["messages"]
    assert second["messages"][2] == {"role": "assistant", "content": "PLAN:\ngrab the red block and put it down"}
    feedback = second["messages"][3]
    assert feedback["role"] == "user"
    assert "step 1 (line 2: 'grab the red block and put it down')" in feedback["content"]
    err_type, err_text = trace.attempts[0].error.split(": ", 1)
    assert err_type == "UnknownCommandError" and err_text in feedback["content"]  # str(err) is what goes back
    assert "secret chain" not in json.dumps(second) and no_reasoning_sent([second])


def test_think_reasoning_is_stripped_before_it_goes_back(chat_server, block_scene, good_plan):
    chat_server.script = [ok("<think>private</think>\nPLAN:\nmove 0.4 0.1"), ok(good_plan)]
    planner(chat_server).plan(block_scene)
    sent = chat_server.bodies[1]["messages"][2]
    assert sent == {"role": "assistant", "content": "PLAN:\nmove 0.4 0.1"}


def test_rejected_every_time_raises_the_typed_error_after_the_budget(chat_server, block_scene):
    chat_server.default = lambda body: ok("PLAN:\nopen\nmove 0.40 0.00 0.95 approach=down yaw=0\n")
    with pytest.raises(OutOfWorkspaceError, match=r"no valid plan in 3 attempts.*z = 0.950 m") as info:
        planner(chat_server, plan_retries=2).plan(block_scene)
    assert info.value.step == 2 and info.value.line == 3
    assert len(chat_server.requests) == 3
    assert [len(b["messages"]) for b in chat_server.bodies] == [2, 4, 6]
    assert "z must be <= 0.600 m" in chat_server.bodies[1]["messages"][3]["content"]


def test_no_retries_means_one_request(chat_server, block_scene):
    chat_server.default = lambda body: ok("nonsense")
    with pytest.raises(PlanParseError, match="1 attempt;"):
        planner(chat_server, plan_retries=0).plan(block_scene)
    assert len(chat_server.requests) == 1


def test_too_many_waypoints_is_rejected(chat_server, block_scene):
    many = "\n".join(f"move 0.40 0.00 {0.10 + 0.01 * i:.2f}" for i in range(21))
    chat_server.default = lambda body: ok(many)
    with pytest.raises(TooManyWaypointsError, match="at most 20 waypoints"):
        planner(chat_server, plan_retries=1).plan(block_scene)


# -- configuration ---------------------------------------------------------------------------------------------------


def test_options_from_the_environment(chat_server, block_scene, good_plan, monkeypatch):
    monkeypatch.setenv("HIWE_LLM_BASE_URL", chat_server.base_url)
    monkeypatch.setenv("HIWE_LLM_MODEL", "env-model")
    chat_server.script = [ok(good_plan)]
    p = make_planner("openai", cache=False)
    p.plan(block_scene)
    assert chat_server.bodies[0]["model"] == "env-model"


def test_missing_model_or_endpoint_is_a_config_error():
    with pytest.raises(ConfigError, match="needs a model"):
        make_planner("openai", base_url="http://127.0.0.1:9/v1")
    with pytest.raises(ConfigError, match="needs an endpoint"):
        make_planner("openai", model="m")
    with pytest.raises(ConfigError, match="http"):
        make_planner("openai", model="m", base_url="ftp://x")
    with pytest.raises(ConfigError, match="no credentials"):
        make_planner("openai", model="m", base_url="http://user:pw@127.0.0.1/v1")
    with pytest.raises(ConfigError, match="response_format"):
        make_planner("openai", model="m", base_url="http://127.0.0.1:9/v1", response_format="yaml")
    with pytest.raises(ConfigError, match="ablation"):
        make_planner("openai", model="m", base_url="http://127.0.0.1:9/v1", ablation="3d")


def test_api_key_choice(monkeypatch):
    from hiwe.planning.openai_chat import resolve_api_key

    monkeypatch.delenv("HIWE_LLM_API_KEY")
    monkeypatch.setenv("OPENAI_API_KEY", "sk-openai-xxxxxxxx")
    monkeypatch.setenv("DEEPSEEK_API_KEY", "sk-deepseek-xxxxxx")
    assert resolve_api_key("https://api.deepseek.com", None) == ("sk-deepseek-xxxxxx", "$DEEPSEEK_API_KEY")
    assert resolve_api_key("http://localhost:8000/v1", None)[0] == "sk-openai-xxxxxxxx"  # never DeepSeek's elsewhere
    monkeypatch.setenv("MY_KEY", "sk-mine-xxxxxxxx")
    assert resolve_api_key("http://localhost:8000/v1", "MY_KEY") == ("sk-mine-xxxxxxxx", "$MY_KEY")
    with pytest.raises(ConfigError, match="NOT_SET"):
        resolve_api_key("http://localhost:8000/v1", "NOT_SET")
    monkeypatch.delenv("OPENAI_API_KEY")
    assert resolve_api_key("http://localhost:11434/v1", None)[0] == "EMPTY"  # local servers take any key
    monkeypatch.setenv("HIWE_LLM_API_KEY", "sk-hiwe-xxxxxxxx")
    assert resolve_api_key("https://api.deepseek.com", None)[0] == "sk-hiwe-xxxxxxxx"


def test_the_key_is_not_in_the_planner_repr(chat_server):
    p = planner(chat_server)
    assert API_KEY not in repr(p) and "HIWE_LLM_API_KEY" in repr(p)


def test_planner_config_reaches_the_backend(chat_server, block_scene, good_plan):
    chat_server.script = [ok(good_plan)]
    cfg = PlannerConfig(backend="openai", openai=OpenAIPlannerConfig(
        model="cfg-model", base_url=chat_server.base_url, max_tokens=777, temperature=0.0, cache=False,
        max_retries=0, timeout_s=3.0))
    p = make_planner_from_config(cfg)
    assert (p.model_name, p.max_tokens, p.temperature, p.max_retries, p.timeout_s, p.cache) == (
        "cfg-model", 777, 0.0, 0, 3.0, None)
    p.plan(block_scene)
    assert chat_server.bodies[0]["model"] == "cfg-model" and chat_server.bodies[0]["max_tokens"] == 777


def test_an_option_of_another_backend_is_refused():
    with pytest.raises(ConfigError, match=r"--planner.openai.model is set, but --planner.backend is 'rules'"):
        RunConfig(planner=PlannerConfig(backend="rules", openai=OpenAIPlannerConfig(model="x")))
    assert make_planner_from_config(PlannerConfig()).name == "rules"  # defaults pass silently
    with pytest.raises(ConfigError, match="has no option"):
        make_planner("openai", model="m", base_url="http://127.0.0.1:9/v1", device="cuda")  # an hf option


def test_a_missing_client_names_the_install_command(monkeypatch):
    from hiwe.errors import MissingDependencyError

    monkeypatch.setitem(sys.modules, "openai", None)  # as if not installed
    with pytest.raises(MissingDependencyError, match=r"pip install 'hiwe\[llm\]'"):
        make_planner("openai", model="m", base_url="http://127.0.0.1:9/v1")


def test_a_response_that_is_not_a_chat_completion_is_an_endpoint_error(chat_server, block_scene):
    from llm_server import Reply

    chat_server.script = [Reply({"unexpected": True})]
    with pytest.raises(LLMEndpointError, match="no choices"):
        planner(chat_server, max_retries=0).plan(block_scene)
