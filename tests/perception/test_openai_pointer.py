"""The ``openai`` pointer against a loopback server speaking ``/v1/chat/completions`` (the real client, the real
HTTP exchange; only the model is scripted)."""

import base64
import io

import numpy as np
import pytest

from hiwe.errors import ConfigError, PointingError, PointParseError
from hiwe.perception import POINTERS
from hiwe.types import CameraFrame

pytest.importorskip("openai")


def _frame(w=160, h=120) -> CameraFrame:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[20:40, 30:70] = (255, 0, 0)
    return CameraFrame("front", rgb, np.ones((h, w), np.float32), np.eye(3), np.eye(4))


def test_request_carries_the_base64_image_and_the_prompt(chat_server, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    p = POINTERS.make("openai", "qwen-vl", base_url=chat_server.url, max_retries=0, seed=3)
    frame = _frame()
    out = p.point(frame, "lift the red block")
    assert np.allclose(out.points["red block"], [[80, 60], [40, 30], [120, 90]])  # 0-1000 -> 160 x 120 pixels
    req = chat_server.requests[0]
    assert req["path"] == "/v1/chat/completions" and req["body"]["model"] == "qwen-vl" and req["body"]["seed"] == 3
    assert req["auth"] == "Bearer EMPTY"  # a local server needs no key; none is invented from elsewhere
    content = req["body"]["messages"][0]["content"]
    image = next(c for c in content if c["type"] == "image_url")["image_url"]["url"]
    text = next(c for c in content if c["type"] == "text")["text"]
    assert image.startswith("data:image/png;base64,")
    from PIL import Image

    sent = np.asarray(Image.open(io.BytesIO(base64.b64decode(image.split(",", 1)[1]))).convert("RGB"))
    assert np.array_equal(sent, frame.rgb)
    assert "lift the red block" in text and "0 to 1000" in text and "{object name: (x, y)" in text


def test_api_key_comes_from_the_environment(chat_server, monkeypatch):
    monkeypatch.setenv("MY_VLM_KEY", "sk-test-123")
    POINTERS.make("openai", "m", base_url=chat_server.url, api_key_env="MY_VLM_KEY", max_retries=0).point(_frame(), "x")
    assert chat_server.requests[0]["auth"] == "Bearer sk-test-123"
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    with pytest.raises(ConfigError, match="OPENAI_API_KEY"):
        POINTERS.make("openai", "gpt-4o")  # OpenAI's own endpoint and no key


def test_qwen25_coordinates_are_the_server_side_resized_pixels(chat_server):
    # A 160 x 120 image is resized by Qwen2.5-VL's processor to 168 x 112 (multiples of 28).
    chat_server.answer = '```json\n[{"point_2d": [84, 56], "label": "red block"}]\n```'
    p = POINTERS.make("openai", "Qwen2.5-VL", base_url=chat_server.url, coords="qwen2.5", max_retries=0)
    out = p.point(_frame(), "lift the red block")
    assert np.allclose(out.points["red block"], [[80, 60]])
    assert "168x112 image" in chat_server.requests[0]["body"]["messages"][0]["content"][1]["text"]


@pytest.mark.parametrize("answer, finish, match", [
    ("I see no block.", "stop", "no points in any known format"),
    ("", "length", "empty.*max_tokens"),
    ("{red block: (5000, 5000)}", "stop", "outside the 160x120 image"),
])
def test_bad_answers_are_parse_errors(chat_server, answer, finish, match):
    chat_server.answer, chat_server.finish_reason = answer, finish
    p = POINTERS.make("openai", "m", base_url=chat_server.url, max_retries=0)
    with pytest.raises(PointParseError, match=match):
        p.point(_frame(), "lift the red block")


def test_http_errors_are_pointing_errors(chat_server):
    chat_server.status = 500
    p = POINTERS.make("openai", "m", base_url=chat_server.url, max_retries=0)
    with pytest.raises(PointingError, match="HTTP 500") as e:
        p.point(_frame(), "lift the red block")
    assert not isinstance(e.value, PointParseError)


def test_unreachable_endpoint_is_a_pointing_error(chat_server):
    url = chat_server.url
    chat_server.close()  # nothing listens there any more (closing twice is harmless)
    p = POINTERS.make("openai", "m", base_url=url, max_retries=0, timeout_s=5)
    with pytest.raises(PointingError, match="cannot reach"):
        p.point(_frame(), "lift the red block")


def test_bad_options_are_config_errors(chat_server):
    with pytest.raises(ConfigError, match="coords"):
        POINTERS.make("openai", "m", base_url=chat_server.url, coords="inches")
    with pytest.raises(ConfigError, match="answer format"):
        POINTERS.make("openai", "m", base_url=chat_server.url, answer_format="llava")
