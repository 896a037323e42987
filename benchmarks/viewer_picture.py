"""The README's picture of a recording in the Rerun viewer: the web viewer, served by ``rerun --serve-web``, loaded in
headless chromium (software WebGL) and captured after it has read the recording.

    python benchmarks/viewer_picture.py outputs/put_block_seed0/episode.rrd docs/figures/rerun_viewer.png

Needs Debian's chromium (``make testdeps``) and the ``viz`` extra. It talks to chromium over the DevTools protocol
with the standard library only (a minimal WebSocket client), so nothing else is installed. Everything is local
(127.0.0.1); rerun's usage analytics are switched off for the run.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path


class DevTools:
    """A minimal client of one chromium page's DevTools WebSocket (text frames, no extensions)."""

    def __init__(self, ws_url: str) -> None:
        u = urllib.parse.urlparse(ws_url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=60)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise ConnectionError(f"DevTools handshake refused: {head[:80]!r}")
        self.next_id = 0

    def _send(self, text: str) -> None:
        data, mask = text.encode(), os.urandom(4)
        n = len(data)
        header = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
                                  if n < 65536 else bytes([0x80 | 127]) + struct.pack(">Q", n))
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _exact(self, n: int) -> bytes:
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError("DevTools connection closed")
            out += chunk
        return out

    def _recv(self) -> str:
        message = b""
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            message += self._exact(n)
            if b0 & 0x80:
                return message.decode()

    def call(self, method: str, **params) -> dict:
        """Send one command and return its result (events before it are skipped)."""
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recording")
    ap.add_argument("output")
    ap.add_argument("--size", default="1600,900")
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer load and lay out")
    args = ap.parse_args()
    rerun = Path(sys.executable).parent / "rerun"
    chromium = shutil.which("chromium")
    if not rerun.is_file() or chromium is None:
        raise SystemExit("needs the rerun viewer (pip install 'hiwe[viz]') and chromium (make testdeps)")
    env = dict(os.environ, RERUN_ANALYTICS="false")
    subprocess.run([str(rerun), "analytics", "disable"], env=env, capture_output=True)
    procs = []
    with tempfile.TemporaryDirectory() as profile:
        try:
            procs.append(subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", "9091", "--port", "9878",
                                           args.recording], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, start_new_session=True))
            procs.append(subprocess.Popen([chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                                           "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                                           f"--window-size={args.size}", "--remote-debugging-port=9223",
                                           f"--user-data-dir={profile}", "about:blank"],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                          start_new_session=True))
            time.sleep(5)
            viewer = ("http://127.0.0.1:9091/?renderer=webgl&url="
                      + urllib.parse.quote("rerun+http://127.0.0.1:9878/relay", safe=""))
            req = urllib.request.Request("http://127.0.0.1:9223/json/new?" + urllib.parse.quote(viewer, safe=""),
                                         method="PUT")
            page = json.loads(urllib.request.urlopen(req, timeout=30).read())
            tools = DevTools(page["webSocketDebuggerUrl"])
            time.sleep(args.wait)
            shot = tools.call("Page.captureScreenshot", format="png")
            Path(args.output).parent.mkdir(parents=True, exist_ok=True)
            Path(args.output).write_bytes(base64.b64decode(shot["data"]))
            print(f"wrote {args.output}")
        finally:
            for p in procs:  # the whole process group: the rerun script execs its viewer binary as a child
                os.killpg(p.pid, signal.SIGTERM)
                p.wait(timeout=10)


if __name__ == "__main__":
    main()
