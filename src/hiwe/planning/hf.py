"""Planner ``hf``: the 3DLLM planner on a local transformers causal language model.

Any chat-templated model directory works (Qwen3, DeepSeek-R1-Distill, Llama, ...): the tokenizer's chat template
turns the messages into the prompt (``apply_chat_template(..., add_generation_prompt=True)``), ``generate`` writes
the answer, the new tokens are decoded without special tokens and parsed like any other answer (a ``<think>`` block
is reasoning). Files are read with ``local_files_only=True``: nothing is downloaded. Needs torch and transformers
(``pip install 'hiwe[vlm]'``)::

    hiwe run --planner.backend hf --planner.hf.model /models/Qwen3-8B --planner.hf.device cuda

Greedy decoding unless ``temperature`` > 0 (then sampling, seeded from the episode). ``finish_reason`` is
``"length"`` when ``max_tokens`` new tokens were written without an end-of-sequence token. The model is loaded on
the first plan, not at construction. The cache key names the directory and a fingerprint of its config and weight
files (sizes and modification times), so a retrained model in the same directory is not confused with the old one.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from hiwe.config import with_options
from hiwe.deps import require
from hiwe.errors import ConfigError, LLMError
from hiwe.planning.base import register_planner
from hiwe.planning.config import HFPlannerConfig
from hiwe.planning.llm import Completion, LLMPlanner


def _import_torch_transformers():
    return require("torch", extra="vlm"), require("transformers", extra="vlm")


def model_fingerprint(directory: Path) -> str:
    """sha256 over the names, sizes and modification times of the directory's config and weight files."""
    h = hashlib.sha256()
    for p in sorted(directory.iterdir()):
        if p.is_file() and (p.suffix in (".json", ".safetensors", ".bin", ".model", ".jinja", ".txt")):
            st = p.stat()
            h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


@register_planner("hf")
class HFPlanner(LLMPlanner):
    """The 3DLLM planner on a local transformers causal LM.

    Args:
        config: the backend's options (:class:`hiwe.planning.config.HFPlannerConfig`: the model directory with
            ``config.json``, weights and a tokenizer with a chat template, default ``$HIWE_LLM_MODEL``; the torch
            device; and the options of every LLM planner).
        **options: fields of the config to change (``HFPlanner(model=DIR)``).
    """

    def __init__(self, config: HFPlannerConfig | None = None, **options: Any) -> None:
        config = with_options(config or HFPlannerConfig(), options, what="planner 'hf'")
        model, device, response_format = config.model, config.device, config.response_format
        path = model or os.environ.get("HIWE_LLM_MODEL", "")
        if not path:
            raise ConfigError("planner 'hf' needs a model directory: --planner.hf.model DIR (or $HIWE_LLM_MODEL)")
        self.path = Path(path).expanduser().resolve()
        if not (self.path / "config.json").is_file():
            raise ConfigError(f"planner 'hf': {self.path} is not a model directory (no config.json); give the "
                              f"directory of a downloaded chat model (nothing is downloaded here)")
        if response_format in ("json_object", "json_schema"):
            raise ConfigError(f"planner 'hf' has no server-side {response_format}; use response_format=json "
                              f"(the JSON form asked in the prompt) or text")
        _import_torch_transformers()
        self.device = device
        self._tok = None
        self._lm = None
        super().__init__(config)

    @property
    def model_name(self) -> str:
        return str(self.path)

    def _cache_identity(self) -> dict[str, Any]:
        return {"backend": self.name, "model": str(self.path), "fingerprint": model_fingerprint(self.path)}

    def load(self) -> None:
        """Load the tokenizer and the model (once)."""
        if self._lm is not None:
            return
        _torch, transformers = _import_torch_transformers()
        tok = transformers.AutoTokenizer.from_pretrained(self.path, local_files_only=True)
        if not getattr(tok, "chat_template", None):
            raise ConfigError(f"planner 'hf': the tokenizer in {self.path} has no chat template")
        lm = transformers.AutoModelForCausalLM.from_pretrained(self.path, local_files_only=True)
        lm.to(self.device).eval()
        self._tok, self._lm = tok, lm

    def _eos_ids(self) -> list[int]:
        ids: list[int] = []
        for v in (getattr(self._lm.generation_config, "eos_token_id", None), self._tok.eos_token_id):
            for i in (v if isinstance(v, (list, tuple)) else [v]):
                if isinstance(i, int) and i not in ids:
                    ids.append(i)
        return ids

    def _generate(self, messages: list[dict[str, str]], params: dict[str, Any]) -> Completion:
        torch, _ = _import_torch_transformers()
        self.load()
        tok, lm = self._tok, self._lm
        enc = tok.apply_chat_template(messages, add_generation_prompt=True, return_tensors="pt", return_dict=True)
        enc = {k: v.to(self.device) for k, v in enc.items()}
        n_prompt = int(enc["input_ids"].shape[1])
        limit = int(params["max_tokens"])
        eos = self._eos_ids()
        kw: dict[str, Any] = {"max_new_tokens": limit, "eos_token_id": eos or None,
                              "pad_token_id": tok.pad_token_id if tok.pad_token_id is not None else (eos or [0])[0]}
        temp = params.get("temperature")
        if temp:
            kw.update(do_sample=True, temperature=float(temp))
            if params.get("seed") is not None:
                torch.manual_seed(int(params["seed"]))
        else:
            kw.update(do_sample=False, temperature=None, top_p=None, top_k=None)
        try:
            with torch.no_grad():
                out = lm.generate(**enc, **kw)
        except RuntimeError as e:  # e.g. out of memory on the device: a backend failure, typed
            raise LLMError(f"planner 'hf' ({self.path} on {self.device}): generate failed: {e}") from e
        new = out[0, n_prompt:].tolist()
        stopped = bool(eos) and any(t in eos for t in new)
        finish = "stop" if stopped or len(new) < limit else "length"
        text = tok.decode(new, skip_special_tokens=True)
        return Completion(content=text, finish_reason=finish, model=str(self.path),
                          usage={"prompt_tokens": n_prompt, "completion_tokens": len(new)})


__all__ = ["HFPlanner", "model_fingerprint"]
