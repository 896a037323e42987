"""Planner ``openai``: the 3DLLM planner on any OpenAI-compatible chat-completions endpoint.

Through the official ``openai`` client (``pip install 'hiwe[llm]'``)::

    # DeepSeek R1, the paper's planner (reasoning in message.reasoning_content; temperature is ignored there)
    export DEEPSEEK_API_KEY=...
    hiwe run --planner.backend openai --planner.openai.base_url https://api.deepseek.com \\
        --planner.openai.model deepseek-reasoner
    # the same with DeepSeek's JSON mode (blank answers are asked again)
    ...  --planner.openai.response_format json_object
    # vLLM (reasoning in message.reasoning with --reasoning-parser; structured output from the plan schema)
    hiwe run --planner.backend openai --planner.openai.base_url http://localhost:8000/v1 \\
        --planner.openai.model Qwen/Qwen3-8B --planner.openai.response_format json_schema
    # Ollama (any API key)
    hiwe run --planner.backend openai --planner.openai.base_url http://localhost:11434/v1 \\
        --planner.openai.model qwen3:8b

Where the options come from: ``base_url`` = the option, else ``$HIWE_LLM_BASE_URL``, else ``$OPENAI_BASE_URL``;
``model`` = the option, else ``$HIWE_LLM_MODEL``. The API key is read from the environment only, never from a config
file: ``$<api_key_env>`` when that option names a variable, else ``$HIWE_LLM_API_KEY``, else the provider's own
variable — ``$DEEPSEEK_API_KEY`` for a ``*.deepseek.com`` endpoint, ``$OPENAI_API_KEY`` for any other — else the
placeholder ``EMPTY`` (local vLLM / Ollama servers take any key). A key is sent only as the ``Authorization``
header; it never appears in messages, errors, traces, results or the cache.

Failures: every request has the ``timeout_s`` limit. The client's own retries are off (``max_retries=0``): this
module retries, explicitly, on HTTP 408, 409, 429 and 5xx, connection errors and timeouts — ``max_retries`` more
tries, waiting ``retry_backoff_s * 2**k`` seconds (at most 30 s) or the server's ``Retry-After`` (at most 60 s)
before try k + 1 — and then raises :class:`~hiwe.errors.LLMTimeoutError` or :class:`~hiwe.errors.LLMEndpointError`.
Other HTTP errors (400, 401, 404, ...) raise :class:`~hiwe.errors.LLMEndpointError` at once, with the server's message.
Blank and truncated answers and rejected plans are :class:`~hiwe.planning.llm.LLMPlanner`'s plan-level retries.
"""

from __future__ import annotations

import os
import time
from typing import Any
from urllib.parse import urlsplit

from hiwe.config import with_options
from hiwe.deps import require
from hiwe.errors import ConfigError, LLMEndpointError, LLMTimeoutError
from hiwe.planning.base import register_planner
from hiwe.planning.config import OpenAIPlannerConfig
from hiwe.planning.llm import Completion, LLMPlanner

#: HTTP statuses that are tried again (as the openai client itself does).
RETRY_STATUSES = frozenset({408, 409, 429})
#: Longest wait between tries, seconds (own backoff; a server's Retry-After is honoured up to 60 s).
MAX_BACKOFF_S = 30.0
MAX_RETRY_AFTER_S = 60.0

_PLACEHOLDER_KEY = "EMPTY"


def _import_openai():
    return require("openai", extra="llm")


def resolve_api_key(base_url: str, api_key_env: str | None) -> tuple[str, str]:
    """``(key, where it came from)`` for ``base_url`` (see the module docstring for the order).

    Raises:
        ConfigError: ``api_key_env`` names a variable that is not set.
    """
    if api_key_env:
        key = os.environ.get(api_key_env, "")
        if not key:
            raise ConfigError(f"planner 'openai': --planner.openai.api_key_env names ${api_key_env}, which is not set")
        return key, f"${api_key_env}"
    host = (urlsplit(base_url).hostname or "").lower()
    provider = "DEEPSEEK_API_KEY" if host == "deepseek.com" or host.endswith(".deepseek.com") else "OPENAI_API_KEY"
    for var in ("HIWE_LLM_API_KEY", provider):
        if os.environ.get(var):
            return os.environ[var], f"${var}"
    return _PLACEHOLDER_KEY, "none (placeholder)"


@register_planner("openai")
class OpenAIPlanner(LLMPlanner):
    """The 3DLLM planner on an OpenAI-compatible chat endpoint (DeepSeek, vLLM, Ollama, OpenAI, ...).

    Args:
        config: the backend's options (:class:`hiwe.planning.config.OpenAIPlannerConfig`: model, endpoint, key
            variable, request timeout and retries, and the options of every LLM planner).
        **options: fields of the config to change (``OpenAIPlanner(model="m", base_url=URL)``).
    """

    def __init__(self, config: OpenAIPlannerConfig | None = None, **options: Any) -> None:
        config = with_options(config or OpenAIPlannerConfig(), options, what="planner 'openai'")
        model, base_url, api_key_env = config.model, config.base_url, config.api_key_env
        timeout_s, max_retries, retry_backoff_s = config.timeout_s, config.max_retries, config.retry_backoff_s
        openai = _import_openai()
        self._model = model or os.environ.get("HIWE_LLM_MODEL", "")
        if not self._model:
            raise ConfigError("planner 'openai' needs a model: --planner.openai.model NAME (or $HIWE_LLM_MODEL), e.g. "
                              "deepseek-reasoner")
        url = base_url or os.environ.get("HIWE_LLM_BASE_URL") or os.environ.get("OPENAI_BASE_URL") or ""
        if not url:
            raise ConfigError("planner 'openai' needs an endpoint: --planner.openai.base_url URL "
                              "(or $HIWE_LLM_BASE_URL), e.g. https://api.deepseek.com, "
                              "http://localhost:8000/v1 (vLLM), http://localhost:11434/v1 (Ollama)")
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise ConfigError(f"planner 'openai': base_url must be an http(s) URL, got {url!r}")
        if parts.username or parts.password:
            raise ConfigError("planner 'openai': put no credentials in base_url; set the key in the environment")
        if not timeout_s > 0 or int(max_retries) < 0 or retry_backoff_s < 0:
            raise ConfigError(f"planner 'openai': need timeout_s > 0, max_retries >= 0, retry_backoff_s >= 0 "
                              f"(got {timeout_s}, {max_retries}, {retry_backoff_s})")
        self.base_url = url.rstrip("/")
        self.timeout_s = float(timeout_s)
        self.max_retries = int(max_retries)
        self.retry_backoff_s = float(retry_backoff_s)
        key, self.api_key_source = resolve_api_key(self.base_url, api_key_env)
        self._key = key
        self._openai = openai
        # The client's own retries are off: _generate retries, so that the policy is this module's and tested.
        self._client = openai.OpenAI(base_url=self.base_url, api_key=key, timeout=self.timeout_s, max_retries=0)
        super().__init__(config)

    def __repr__(self) -> str:  # never the key
        return f"OpenAIPlanner(model={self._model!r}, base_url={self.base_url!r}, key from {self.api_key_source})"

    @property
    def model_name(self) -> str:
        return self._model

    def _secrets(self) -> tuple[str, ...]:
        return () if self._key == _PLACEHOLDER_KEY else (self._key,)

    def request(self, messages: list[dict[str, str]], params: dict[str, Any]) -> dict[str, Any]:
        """The keyword arguments of ``chat.completions.create`` (no credentials in them)."""
        req: dict[str, Any] = {"model": self._model, "messages": [{"role": m["role"], "content": m["content"]}
                                                                   for m in messages],
                               "max_tokens": int(params["max_tokens"])}
        if params.get("temperature") is not None:
            req["temperature"] = params["temperature"]
        if params.get("seed") is not None:
            req["seed"] = params["seed"]
        if params.get("response_format") is not None:
            req["response_format"] = params["response_format"]
        return req

    def _scrub(self, text: str) -> str:
        return text.replace(self._key, "***") if self._key and self._key != _PLACEHOLDER_KEY else text

    def _wait(self, k: int, err: Exception | None) -> float:
        """Seconds to wait before try k + 2 (k = 0 for the wait after the first try)."""
        wait = min(self.retry_backoff_s * (2 ** k), MAX_BACKOFF_S)
        response = getattr(err, "response", None)
        headers = getattr(response, "headers", None) or {}
        try:
            if headers.get("retry-after-ms") is not None:
                wait = min(float(headers["retry-after-ms"]) / 1000.0, MAX_RETRY_AFTER_S)
            elif headers.get("retry-after") is not None:
                wait = min(float(headers["retry-after"]), MAX_RETRY_AFTER_S)
        except (TypeError, ValueError):  # an HTTP date or garbage: keep the own backoff
            pass
        return max(wait, 0.0)

    def _generate(self, messages: list[dict[str, str]], params: dict[str, Any]) -> Completion:
        openai = self._openai
        req = self.request(messages, params)
        where = f"{self.base_url} (model {self._model})"
        tries = 1 + self.max_retries
        last: Exception | None = None
        for k in range(tries):
            if k:
                time.sleep(self._wait(k - 1, last))
            try:
                resp = self._client.chat.completions.create(**req)
            except openai.APITimeoutError as e:
                last = e
                continue
            except openai.APIStatusError as e:
                status = int(getattr(e, "status_code", 0) or 0)
                if status in RETRY_STATUSES or status >= 500:
                    last = e
                    continue
                hint = {401: "; check the API key (its environment variable: see --planner.openai.api_key_env)",
                        403: "; the key may not be allowed this model",
                        404: "; check --planner.openai.base_url (often ends in /v1) and --planner.openai.model",
                        }.get(status, "")
                raise LLMEndpointError(f"{where}: HTTP {status}: {self._scrub(_short(e))}{hint}") from None
            except openai.APIConnectionError as e:
                last = e
                continue
            except openai.APIError as e:  # e.g. a response that is not a chat completion
                raise LLMEndpointError(f"{where}: {self._scrub(_short(e))}") from None
            return self._completion(resp, where)
        if isinstance(last, openai.APITimeoutError):
            raise LLMTimeoutError(f"{where}: no answer within {self.timeout_s:g} s in {tries} tr"
                                  f"{'ies' if tries != 1 else 'y'}; raise --planner.openai.timeout_s or check the "
                                  "server")
        status = getattr(last, "status_code", None)
        what = f"HTTP {status}: {self._scrub(_short(last))}" if status else f"connection failed: {_short(last)}"
        raise LLMEndpointError(f"{where}: {what} (in each of {tries} tr{'ies' if tries != 1 else 'y'}); "
                               f"raise --planner.openai.max_retries or check the server")

    def _completion(self, resp: Any, where: str) -> Completion:
        choices = getattr(resp, "choices", None) or []
        if not choices:
            raise LLMEndpointError(f"{where}: the response has no choices")
        ch = choices[0]
        msg = ch.message
        extra = getattr(msg, "model_extra", None) or {}
        reasoning = (getattr(msg, "reasoning_content", None) or extra.get("reasoning_content")
                     or getattr(msg, "reasoning", None) or extra.get("reasoning") or "")
        usage = getattr(resp, "usage", None)
        counts = {}
        if usage is not None:
            for k in ("prompt_tokens", "completion_tokens", "total_tokens"):
                v = getattr(usage, k, None)
                if isinstance(v, int):
                    counts[k] = v
        return Completion(content=msg.content or "", reasoning=str(reasoning),
                          finish_reason=str(ch.finish_reason or "stop"), model=str(getattr(resp, "model", "") or ""),
                          usage=counts)


def _short(e: Exception | None, n: int = 300) -> str:
    s = " ".join(str(e).split())
    return s if len(s) <= n else s[: n - 3] + "..."


__all__ = ["OpenAIPlanner", "RETRY_STATUSES", "resolve_api_key"]
