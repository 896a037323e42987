"""Fixtures of the language-model planner tests: the loopback chat server, a clean environment, a scene."""

from __future__ import annotations

import threading
from http.server import ThreadingHTTPServer

import numpy as np
import pytest
from llm_server import API_KEY, GOOD_PLAN, ChatServer, cube, handler

from hiwe.types import SceneDescription, SceneObject, Workspace


@pytest.fixture
def chat_server():
    state = ChatServer()
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler(state))
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    host, port = server.server_address[:2]
    state.url = f"http://{host}:{port}"
    try:
        yield state
    finally:
        state.wake.set()
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)
        assert not thread.is_alive()


@pytest.fixture(autouse=True)
def llm_env(monkeypatch, tmp_path):
    """No LLM variables from the developer's shell; the cache in a temporary directory; the test key set."""
    for var in ("HIWE_LLM_BASE_URL", "HIWE_LLM_MODEL", "HIWE_LLM_API_KEY", "OPENAI_API_KEY", "DEEPSEEK_API_KEY",
                "OPENAI_BASE_URL", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy",
                "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HIWE_LLM_CACHE_DIR", str(tmp_path / "llm-cache"))
    monkeypatch.setenv("HIWE_LLM_API_KEY", API_KEY)
    return tmp_path / "llm-cache"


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
