"""Helpers of the language-model planner tests: a loopback chat-completions server, scripted replies, scenes.

The ``chat_server`` fixture (conftest.py) starts a real ``http.server.ThreadingHTTPServer`` on 127.0.0.1
(port 0) in a thread; it speaks ``POST /v1/chat/completions`` and answers from a script (one item per request, in
order; then the ``default`` responder). Every request is recorded (path, headers, JSON body). Teardown wakes any
sleeping handler, shuts the server down and joins its thread. Nothing leaves the loopback interface.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler
from typing import Any

import numpy as np

from hiwe.geometry.camera import project
from hiwe.types import SceneObject

API_KEY = "sk-loopback-test-0123456789abcdef"


def completion(content: str | None = "", *, reasoning_content: str | None = None, reasoning: str | None = None,
               finish_reason: str = "stop", model: str = "test-model") -> dict[str, Any]:
    """A chat.completion JSON body."""
    msg: dict[str, Any] = {"role": "assistant", "content": content}
    if reasoning_content is not None:
        msg["reasoning_content"] = reasoning_content
    if reasoning is not None:
        msg["reasoning"] = reasoning
    return {"id": "chatcmpl-test", "object": "chat.completion", "created": 1, "model": model,
            "choices": [{"index": 0, "message": msg, "finish_reason": finish_reason}],
            "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15}}


@dataclass
class Reply:
    """One scripted answer: a status, a JSON body, headers, and how long to wait before answering (seconds)."""

    body: dict[str, Any]
    status: int = 200
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0


def ok(content: str | None = "", **kw: Any) -> Reply:
    return Reply(completion(content, **kw))


def error(status: int, message: str = "scripted error", **headers: str) -> Reply:
    return Reply({"error": {"message": message, "type": "test", "code": status}}, status=status,
                 headers={k.replace("_", "-"): v for k, v in headers.items()})


class ChatServer:
    """The scripted server's state (see the module docstring)."""

    def __init__(self) -> None:
        self.script: list[Reply] = []
        self.default: Callable[[dict[str, Any]], Reply] | None = None
        self.requests: list[dict[str, Any]] = []
        self.wake = threading.Event()
        self.lock = threading.Lock()
        self.url = ""

    @property
    def base_url(self) -> str:
        return self.url + "/v1"

    def next_reply(self, body: dict[str, Any]) -> Reply:
        with self.lock:
            if self.script:
                return self.script.pop(0)
        if self.default is not None:
            return self.default(body)
        return error(500, "the test script is exhausted")

    @property
    def bodies(self) -> list[dict[str, Any]]:
        return [r["body"] for r in self.requests]


def handler(state: ChatServer):
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"
        disable_nagle_algorithm = True  # headers and body go in separate writes: no 40 ms delayed-ACK stall

        def log_message(self, *args: Any) -> None:  # quiet
            pass

        def do_POST(self) -> None:  # noqa: N802 (http.server's name)
            n = int(self.headers.get("Content-Length", 0))
            raw = self.rfile.read(n)
            body = json.loads(raw)
            with state.lock:
                state.requests.append({"path": self.path, "headers": {k.lower(): v for k, v in self.headers.items()},
                                       "body": body, "raw": raw.decode()})
            if self.path != "/v1/chat/completions":
                reply = error(404, f"no route {self.path}")
            else:
                reply = state.next_reply(body)
            if reply.delay_s and state.wake.wait(reply.delay_s):
                return  # teardown: drop the request
            data = json.dumps(reply.body).encode()
            try:
                self.send_response(reply.status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for k, v in reply.headers.items():
                    self.send_header(k, v)
                self.end_headers()
                self.wfile.write(data)
            except (BrokenPipeError, ConnectionResetError):  # the client gave up (timeout test)
                pass

    return Handler


def cube(name: str, xy: tuple[float, float], size: float = 0.05) -> SceneObject:
    g = np.linspace(-size / 2, size / 2, 3)
    top = [(xy[0] + a, xy[1] + b, size) for a in g for b in g]
    side = [(xy[0] + size / 2, xy[1] + b, z) for b in g for z in (0.01, size / 2)]
    p = np.array(top + side)
    lo, hi = p.min(axis=0), p.max(axis=0)
    return SceneObject(name=name, points=p, center=(lo + hi) / 2, extent=hi - lo)


#: A valid plan for ``block_scene`` (text form).
GOOD_PLAN = """open
move 0.400 -0.150 0.150 approach=down yaw=0
move 0.400 -0.150 0.025 approach=down yaw=0 linear grasp="red block"
close
move 0.400 -0.150 0.200 linear
move 0.450 0.150 0.200
move 0.450 0.150 0.040 linear
open
move 0.450 0.150 0.150 linear
"""


def to_pixels(plan_text: str, scene) -> str:
    """The plan with each move's x y replaced by the pixel where the camera sees the surface under it."""
    pts = np.concatenate([np.asarray(o.points) for o in scene.objects])
    out = []
    for line in plan_text.splitlines():
        m = re.match(r"move (\S+) (\S+) (\S+)(.*)", line)
        if not m:
            out.append(line)
            continue
        x, y, z = (float(m.group(i)) for i in (1, 2, 3))
        near = pts[np.linalg.norm(pts[:, :2] - [x, y], axis=1) <= 0.02]
        s = float(near[:, 2].max()) if len(near) else 0.0
        u, v = project(np.array([[x, y, s]]), scene.view.K, scene.view.T_world_camera)[0][0]
        out.append(f"move {u:.2f} {v:.2f} {z:.3f}{m.group(4)}")
    return "\n".join(out) + "\n"
