"""Shared test set-up: offscreen rendering through EGL unless the caller chose otherwise."""

import os
import sys
import threading
from http.server import ThreadingHTTPServer
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent / "llm"))  # llm_server: the loopback chat server of every LLM test

import pytest  # noqa: E402
from llm_server import API_KEY, ChatServer, handler  # noqa: E402


@pytest.fixture(scope="session")
def demo_store(tmp_path_factory):
    """A demonstration store with one recorded episode: the PRIVILEGED reference solution of pick_and_lift, seed 0,
    32-pixel front and wrist cameras (hiwe collect)."""
    from hiwe.demos.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("demos")
    report = collect(CollectConfig(task="pick_and_lift", episodes=1, source="reference", image_size=32,
                                   cameras=("front", "wrist"), formats=(), output_dir=str(root), progress=False))
    assert report["episodes"] == 1 and report["attempts"] == 1
    return root


@pytest.fixture(scope="session")
def demo_episode(demo_store):
    """The recorded episode of :func:`demo_store`."""
    from hiwe.demos.collect import stored_episodes
    from hiwe.demos.episode import Episode

    return Episode.load(stored_episodes(demo_store)[0])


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


@pytest.fixture
def llm_env(monkeypatch, tmp_path):
    """No LLM variables from the developer's shell; the cache in a temporary directory; the test key set."""
    for var in ("HIWE_LLM_BASE_URL", "HIWE_LLM_MODEL", "HIWE_LLM_API_KEY", "OPENAI_API_KEY", "DEEPSEEK_API_KEY",
                "OPENAI_BASE_URL", "HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy",
                "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HIWE_LLM_CACHE_DIR", str(tmp_path / "llm-cache"))
    monkeypatch.setenv("HIWE_LLM_API_KEY", API_KEY)
    return tmp_path / "llm-cache"
