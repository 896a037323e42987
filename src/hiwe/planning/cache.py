"""The language-model response cache: evaluation reruns replay the same answers, for free.

An entry is keyed by the sha256 of a canonical JSON of the request: the backend, the model, the messages, the
generation parameters (temperature, token limit, response format, seed, ...) and a repeat counter (the how-many-th
identical request this is within one plan, so that a retry of a blank answer asks again instead of replaying it).
The endpoint URL is not part of the key; API keys never reach this module: a request holds no credentials, and
:meth:`ResponseCache.put` refuses an entry whose text contains the key of the current environment.

Layout: ``<dir>/<key[:2]>/<key>.json``, each file ``{"key", "request", "response", "created"}``, written atomically
(temporary file + rename), so concurrent evaluation workers can share one directory.

Directory: the ``cache_dir`` option, else ``$HIWE_LLM_CACHE_DIR``, else ``$XDG_CACHE_HOME/hiwe/llm``, else
``~/.cache/hiwe/llm``.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

#: Environment variables whose values are secrets: an entry containing one of them is never written.
SECRET_ENV_VARS = ("HIWE_LLM_API_KEY", "OPENAI_API_KEY", "DEEPSEEK_API_KEY")


def default_cache_dir() -> Path:
    """``$HIWE_LLM_CACHE_DIR``, else ``$XDG_CACHE_HOME/hiwe/llm``, else ``~/.cache/hiwe/llm``."""
    if os.environ.get("HIWE_LLM_CACHE_DIR"):
        return Path(os.environ["HIWE_LLM_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "hiwe" / "llm"


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace, UTF-8 kept: the same data always gives the same text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def request_key(request: dict[str, Any]) -> str:
    """The sha256 hex digest of the request's canonical JSON."""
    return hashlib.sha256(canonical_json(request).encode("utf-8")).hexdigest()


class ResponseCache:
    """Answers on disk, keyed by request.

    Args:
        directory: where entries go (created on first write); None = :func:`default_cache_dir`.
        secrets: extra strings that must never be written (the backend passes the API key it uses).
    """

    def __init__(self, directory: str | Path | None = None, *, secrets: tuple[str, ...] = ()) -> None:
        self.directory = Path(directory).expanduser() if directory else default_cache_dir()
        self._secrets = tuple(s for s in secrets if s)

    def path(self, key: str) -> Path:
        """The file of entry ``key``."""
        return self.directory / key[:2] / f"{key}.json"

    def get(self, request: dict[str, Any]) -> dict[str, Any] | None:
        """The stored response of ``request``, or None (also for an unreadable entry, which is then ignored)."""
        p = self.path(request_key(request))
        try:
            entry = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(entry, dict) or not isinstance(entry.get("response"), dict):
            return None
        return entry["response"]

    def put(self, request: dict[str, Any], response: dict[str, Any]) -> Path:
        """Store ``response`` for ``request``; returns the file.

        Raises:
            ValueError: the entry would contain an API key (from the environment or ``secrets``); nothing is written.
        """
        key = request_key(request)
        text = json.dumps({"key": key, "request": request, "response": response, "created": time.time()},
                          indent=1, ensure_ascii=False, allow_nan=False)
        secrets = self._secrets + tuple(os.environ.get(v, "") for v in SECRET_ENV_VARS)
        if any(s and len(s) >= 8 and s in text for s in secrets):
            raise ValueError("refusing to cache a language-model entry that contains an API key")
        p = self.path(key)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return p

    def __len__(self) -> int:
        return sum(1 for _ in self.directory.glob("*/*.json")) if self.directory.exists() else 0
