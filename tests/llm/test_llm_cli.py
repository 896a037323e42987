"""``hiwe plan``: the prompt, the raw answer, the reasoning and the parsed plan, for any registered task."""

from __future__ import annotations

import json

import pytest
from llm_server import API_KEY, ok

from hiwe.cli import main
from hiwe.tasks import TASKS

pytest.importorskip("openai")

SIMPLE = "PLAN:\nopen\nmove 0.400 0.000 0.300 approach=down yaw=0\n"


def openai_flags(server, *extra: str) -> list[str]:
    return ["--planner.backend", "openai", "--planner.openai.base_url", server.base_url, "--planner.openai.model",
            "test-model", "--planner.openai.retry_backoff_s", "0.01", *extra]


@pytest.mark.parametrize("task", TASKS.names())
def test_plan_command_prints_prompt_answer_reasoning_and_plan(chat_server, capsys, task):
    chat_server.default = lambda body: ok(SIMPLE, reasoning_content="Go above the table first.")
    rc = main(["plan", "--task", task, "--seed", "0", *openai_flags(chat_server)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert f"task {task}  seed 0" in out and "model test-model" in out
    for header in ("=== system prompt", "=== user prompt", "=== attempt 1 of at most 3", "--- reasoning",
                   "--- raw answer", "=== parsed plan: 2 steps, 1 waypoints"):
        assert header in out
    assert "Go above the table first." in out and "move 0.400 0.000 0.300 approach=down yaw=0.000" in out
    assert "Instruction: " in out and API_KEY not in out


def test_plan_command_shows_rejections_and_writes_json(chat_server, capsys, tmp_path):
    chat_server.script = [ok("PLAN:\nrotate 90"), ok(SIMPLE)]
    path = tmp_path / "pick_and_lift_seed0" / "plan.json"
    rc = main(["plan", "--task", "pick_and_lift", *openai_flags(chat_server, "--system_prompt", "False",
                                                                 "--output_dir", str(tmp_path))])
    out = capsys.readouterr().out
    assert rc == 0
    assert "--- rejected: UnknownCommandError: step 1 (line 2: 'rotate 90')" in out
    assert "=== attempt 2 of at most 3" in out and "not shown: --system_prompt False" in out
    rec = json.loads(path.read_text())
    assert [a["error"].split(":")[0] for a in rec["attempts"]] == ["UnknownCommandError", ""]
    assert rec["plan"]["steps"][0] == {"gripper": "open"}
    assert rec["config"]["planner"]["openai"]["model"] == "test-model"
    assert API_KEY not in path.read_text()


def test_plan_command_without_a_plan_exits_1(chat_server, capsys):
    chat_server.default = lambda body: ok("PLAN:\nmove 0.4 0.0 0.95\n")
    rc = main(["plan", "--task", "pick_and_lift", *openai_flags(chat_server, "--planner.openai.plan_retries", "1")])
    out = capsys.readouterr().out
    assert rc == 1 and "=== no plan" in out and "OutOfWorkspaceError" in out


def test_plan_command_with_the_rules_planner(capsys):
    rc = main(["plan", "--task", "pick_and_lift", "--seed", "0"])
    out = capsys.readouterr().out
    assert rc == 0 and "planner rules: not a language model" in out and "grasp=\"red block\"" in out


def test_plan_command_bad_option(capsys):
    rc = main(["plan", "--task", "pick_and_lift", "--planner.openai.model", "x"])  # the backend is rules
    assert rc == 2 and "--planner.openai.model is set, but --planner.backend is 'rules'" in capsys.readouterr().err
    rc = main(["plan", "--task", "pick_and_lift", "--planner.model", "x"])  # no such option
    assert rc == 2 and "unrecognized arguments: --planner.model x" in capsys.readouterr().err


def test_plan_command_gives_the_planner_the_scene_hiwe_run_gives_it():
    from hiwe.commands.plan import _Capture
    from hiwe.planning.rules import RulesPlanner

    assert _Capture(RulesPlanner()).reads_image is True  # rules skills correct points by the camera view
