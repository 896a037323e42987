"""The baselines in the evaluation harness: ``--method``, the ``baselines`` preset and its labelled rows."""

from __future__ import annotations

import pytest
from llm_server import ok
from test_cap import PUT as CAP_PUT
from test_voxposer import PUT as VOXPOSER_PUT

from hiwe.baselines import cap, voxposer
from hiwe.cli import main
from hiwe.errors import ConfigError
from hiwe.eval.config import EvalConfig
from hiwe.eval.presets import resolve_variants
from hiwe.eval.store import read_records
from hiwe.pipeline import METHODS
from hiwe.planning.config import OpenAIPlannerConfig, PlannerConfig

pytest.importorskip("openai")


def test_every_method_is_registered_and_loads():
    assert set(METHODS.names()) == {"hiwe", "bc", "cap", "voxposer", "robopoint"}
    for name in METHODS.names():
        assert METHODS.get(name).__name__.endswith("Agent")


def test_baselines_preset_labels_each_rows_privileged_inputs():
    cfg = EvalConfig(preset="baselines", planner=PlannerConfig(
        backend="openai", openai=OpenAIPlannerConfig(model="m", base_url="http://127.0.0.1:9")))
    labels = [v.name for v in resolve_variants(cfg)]
    assert [v.agent.policy for v in resolve_variants(cfg)] == ["hiwe", "cap", "voxposer"]
    assert labels[1].startswith("CaP: openai planner writing programs over simulator object states (PRIVILEGED) [")
    assert labels[2].startswith("VoxPoser: openai planner composing value maps over simulator segmentation "
                                "(PRIVILEGED) [")
    assert labels[1].endswith("[planner.openai.model=m, planner.openai.base_url=http://127.0.0.1:9]")
    assert labels[0].startswith("HiWE: lite pointer + openai planner")


def test_baselines_preset_without_a_language_model_is_refused_before_anything_runs():
    with pytest.raises(ConfigError, match="writes programs with a language model"):
        resolve_variants(EvalConfig(preset="baselines"))


@pytest.mark.slow
def test_one_command_runs_every_row_on_the_same_seeds_and_stores_the_answers(chat_server, tmp_path, capsys):
    def answer(body):
        system = body["messages"][0]["content"]
        if system == cap.SYSTEM_PROMPT:
            return ok(CAP_PUT)
        if system == voxposer.SYSTEM_PROMPT:
            return ok(VOXPOSER_PUT)
        return ok("I cannot plan this.")  # the HiWE row: an unparseable plan, reported, not guessed

    chat_server.default = answer
    out = tmp_path / "run"
    rc = main(["eval", "--preset", "baselines", "--tasks", "put_block", "--episodes", "1", "--backend", "inline",
               "--planner.backend", "openai", "--planner.openai.model", "deepseek-chat",
               "--planner.openai.base_url", chat_server.base_url, "--planner.openai.retry_backoff_s", "0.01",
               "--planner.openai.plan_retries", "0", "--output_dir", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows: dict[str, list[dict]] = {}
    for r in read_records(out):
        rows.setdefault(r["variant"].split(":")[0], []).append(r)
    assert set(rows) == {"HiWE", "CaP", "VoxPoser"}
    seeds = {name: sorted((r["seed"], r["episode_seed"]) for r in rs) for name, rs in rows.items()}
    assert seeds["HiWE"] == seeds["CaP"] == seeds["VoxPoser"] and len(seeds["CaP"]) == 3  # the same episodes
    assert all(r["success"] for r in rows["CaP"] + rows["VoxPoser"])
    assert all(r["info"]["answers"] == [CAP_PUT] for r in rows["CaP"])
    assert all(r["info"]["policy"] == "voxposer" and r["info"]["programs"] for r in rows["VoxPoser"])
    assert all(not r["success"] and r["failed_stage"] == "plan" for r in rows["HiWE"])
    report = (out / "report" / "report.md").read_text()
    assert "simulator object states (PRIVILEGED)" in report and "simulator segmentation (PRIVILEGED)" in report


def test_method_is_the_policy_option_and_unknown_methods_are_refused():
    from hiwe.cli import parse_command

    assert parse_command(["eval", "--method", "voxposer"])[1].policy == "voxposer"
    assert parse_command(["run", "--method=robopoint"])[1].policy == "robopoint"
    with pytest.raises(ConfigError, match="--method: invalid choice .scaling-up.; valid: hiwe, bc, cap"):
        parse_command(["eval", "--method", "scaling-up"])
