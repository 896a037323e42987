"""The response cache: reruns replay the answers for free; keys by model, messages and parameters; never API keys."""

from __future__ import annotations

import numpy as np
import pytest
from llm_server import API_KEY, ok

from hiwe.planning.base import make_planner
from hiwe.planning.cache import ResponseCache, default_cache_dir, request_key

pytest.importorskip("openai")


def planner(server, **kw):
    return make_planner("openai", **({"model": "test-model", "base_url": server.base_url, "retry_backoff_s": 0.01}
                                      | kw))


def cache_text(directory) -> str:
    return "\n".join(p.read_text() for p in sorted(directory.glob("*/*.json")))


def test_a_rerun_is_served_from_the_cache(chat_server, block_scene, good_plan, llm_env):
    chat_server.default = lambda body: ok(good_plan, reasoning_content="thought")
    first = planner(chat_server).plan_with_trace(block_scene, rng=np.random.default_rng(0))
    again = planner(chat_server).plan_with_trace(block_scene, rng=np.random.default_rng(0))
    assert len(chat_server.requests) == 1
    assert not first.attempts[0].completion.cached and again.attempts[0].completion.cached
    assert again.plan.raw_text == first.plan.raw_text and again.attempts[0].completion.reasoning == "thought"
    assert len(ResponseCache(llm_env)) == 1


def test_cache_off_asks_every_time(chat_server, block_scene, good_plan, llm_env):
    chat_server.default = lambda body: ok(good_plan)
    for _ in range(2):
        planner(chat_server, cache=False).plan(block_scene, rng=np.random.default_rng(0))
    assert len(chat_server.requests) == 2 and len(ResponseCache(llm_env)) == 0


def test_parameters_model_and_messages_are_in_the_key(chat_server, block_scene, good_plan):
    chat_server.default = lambda body: ok(good_plan)
    rng = np.random.default_rng
    planner(chat_server).plan(block_scene, rng=rng(0))
    planner(chat_server, temperature=0.5).plan(block_scene, rng=rng(0))
    planner(chat_server, max_tokens=100).plan(block_scene, rng=rng(0))
    planner(chat_server, model="other").plan(block_scene, rng=rng(0))
    planner(chat_server).plan(block_scene, rng=rng(1))  # another seed
    from dataclasses import replace

    planner(chat_server).plan(replace(block_scene, instruction="put the red block onto the target"), rng=rng(0))
    assert len(chat_server.requests) == 6
    planner(chat_server, temperature=0.5).plan(block_scene, rng=rng(0))
    assert len(chat_server.requests) == 6


def test_a_retry_sequence_replays_exactly(chat_server, block_scene, good_plan):
    chat_server.script = [ok("", reasoning_content="blank"), ok("PLAN:\nnonsense"), ok(good_plan)]
    first = planner(chat_server, response_format="text").plan_with_trace(block_scene, rng=np.random.default_rng(3))
    assert len(chat_server.requests) == 3 and first.plan is not None
    again = planner(chat_server).plan_with_trace(block_scene, rng=np.random.default_rng(3))
    assert len(chat_server.requests) == 3  # all three answers from the cache, in order
    assert [a.error.split(":")[0] for a in again.attempts] == ["LLMEmptyAnswerError", "UnknownCommandError", ""]
    assert all(a.completion.cached for a in again.attempts)


def test_api_keys_are_never_stored(chat_server, block_scene, good_plan, llm_env, monkeypatch):
    chat_server.default = lambda body: ok(good_plan, reasoning_content="r")
    planner(chat_server).plan(block_scene, rng=np.random.default_rng(0))
    monkeypatch.setenv("MY_SECRET_VAR", "sk-custom-variable-key-98765")
    planner(chat_server, api_key_env="MY_SECRET_VAR").plan(block_scene, rng=np.random.default_rng(1))
    assert chat_server.requests[1]["headers"]["authorization"] == "Bearer sk-custom-variable-key-98765"
    text = cache_text(llm_env)
    assert len(ResponseCache(llm_env)) == 2
    assert API_KEY not in text and "sk-custom-variable-key-98765" not in text
    assert "Bearer" not in text and chat_server.base_url not in text  # no headers, no endpoint either
    assert '"model": "test-model"' in text and "put the red block on the target" in text


def test_an_entry_holding_a_key_is_refused(tmp_path, monkeypatch):
    cache = ResponseCache(tmp_path, secrets=("sk-passed-secret-1",))
    with pytest.raises(ValueError, match="API key"):
        cache.put({"messages": ["sk-passed-secret-1"]}, {"content": "x"})
    with pytest.raises(ValueError, match="API key"):  # the environment's key, even if nobody passed it
        cache.put({"m": 1}, {"content": f"echo {API_KEY}"})
    assert len(cache) == 0 and not list(tmp_path.rglob("*.json"))


def test_keys_are_canonical_and_bad_entries_ignored(tmp_path):
    assert request_key({"a": 1, "b": [1, 2]}) == request_key({"b": [1, 2], "a": 1})
    assert request_key({"a": 1}) != request_key({"a": 2})
    cache = ResponseCache(tmp_path)
    p = cache.put({"a": 1}, {"content": "hello"})
    assert cache.get({"a": 1}) == {"content": "hello"} and p.parent.parent == tmp_path
    p.write_text("{not json")
    assert cache.get({"a": 1}) is None


def test_default_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("HIWE_LLM_CACHE_DIR", str(tmp_path / "c"))
    assert default_cache_dir() == tmp_path / "c"
    monkeypatch.delenv("HIWE_LLM_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert default_cache_dir() == tmp_path / "x" / "hiwe" / "llm"


def test_an_answer_echoing_the_key_is_used_but_not_stored(chat_server, block_scene, good_plan, llm_env):
    chat_server.script = [ok(good_plan, reasoning_content=f"the key is {API_KEY}")]
    plan = planner(chat_server).plan(block_scene)
    assert len(plan.waypoints) == 6 and len(ResponseCache(llm_env)) == 0
