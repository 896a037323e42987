"""The CaP baseline on a local transformers model (the ``hf`` planner backend), as on an endpoint: a tiny model
scripted to write a program (tests/llm/test_llm_hf.py's construction) drives a put_block episode."""

from __future__ import annotations

import pytest
from episodes import run

from hiwe.pipeline import AgentConfig, make_agent
from hiwe.planning.config import HFPlannerConfig, PlannerConfig

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

#: One token each, no token twice (and no newline: the chat prompt ends with one): pick("block");place_on('target').
PROGRAM = ["pick", '("', "block", '")', ";", "place", "_on", "('", "target", "')"]


@pytest.mark.slow
def test_cap_runs_on_a_local_model(tmp_path):
    from test_llm_hf import _tokenizer_dir, scripted_model

    tok = transformers.AutoTokenizer.from_pretrained(_tokenizer_dir(), local_files_only=True)
    model = scripted_model(tok, PROGRAM, tmp_path / "cap-model")
    cfg = AgentConfig(policy="cap", planner=PlannerConfig(backend="hf", hf=HFPlannerConfig(
        model=model, cache=False, max_tokens=32)))
    res, _ = run(make_agent(cfg), "put_block", 0)
    assert res.success, res.failure_reason
    assert res.info["programs"] == ['pick("block");place_on(\'target\')'] and res.info["planner"] == "hf"
