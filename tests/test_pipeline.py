"""End to end: the default pipeline (the lite pointer, the rules planner, the sensor-only world) on three tasks
(seeds 0..9: 10, 10 and 9 successes at c2cfd4c), and bad input ending cleanly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hiwe.cli import main
from hiwe.env import TaskEnv
from hiwe.errors import Failure, UnknownNameError
from hiwe.perception import POINTERS
from hiwe.perception.parse import format_object_points, parse_object_points
from hiwe.pipeline import AgentConfig, HiWEAgent, PlannerConfig, PointerConfig
from hiwe.planning import base as planning_base
from hiwe.planning.base import Planner, register_planner
from hiwe.planning.protocol import parse_plan
from hiwe.types import ObjectPoints2D, Plan


@pytest.fixture(scope="module")
def envs():
    e = {t: TaskEnv(t) for t in ("pick_and_lift", "put_block", "push_block")}
    yield e
    for env in e.values():
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("task", ["pick_and_lift", "put_block", "push_block"])
def test_pipeline_succeeds_on_at_least_8_of_10_fixed_seeds(envs, task):
    agent = HiWEAgent()
    results = [agent.run_episode(envs[task], seed)[0] for seed in range(10)]
    n = sum(r.success for r in results)
    failures = [(r.seed, r.failed_stage, r.failure_reason) for r in results if not r.success]
    assert n >= 8, f"{task}: {n}/10 succeeded; failures: {failures}"
    for r in results:
        assert set(r.timings_s) >= {"observe", "point", "lift", "plan", "grasp", "motion_plan", "motion_execute"}
        if r.success:
            assert r.failed_stage is None and r.failure_reason == ""


class _FixedTextPlanner(Planner):
    """Test planner: returns a fixed plan text through the shared parser."""

    text = ""

    def plan(self, scene, *, rng=None) -> Plan:
        return parse_plan(self.text, scene.workspace)


@pytest.fixture
def fixed_planner(monkeypatch):
    monkeypatch.setattr(planning_base.PLANNERS, "_targets", dict(planning_base.PLANNERS._targets))

    def make(text: str) -> str:
        cls = type("P", (_FixedTextPlanner,), {"text": text})
        register_planner("fixed-text")(cls)
        return "fixed-text"

    return make


def test_out_of_workspace_waypoint_ends_the_episode_at_the_plan_stage(envs, fixed_planner):
    name = fixed_planner("open\nmove 0.40 0.00 0.90 approach=down yaw=0\n")
    res, _ = HiWEAgent(AgentConfig(planner=PlannerConfig(backend=name))).run_episode(envs["pick_and_lift"], 0)
    assert not res.success and res.failed_stage == "plan"
    assert res.failure == Failure("plan", "OutOfWorkspaceError", res.failure.message) and "z" in res.failure.message
    assert res.failure_reason == f"OutOfWorkspaceError: {res.failure.message}"  # the stored form


def test_unreachable_target_ends_the_episode_at_the_motion_stage(envs, fixed_planner):
    # Inside the workspace box but beyond the Panda's reach with the fingers pointing down.
    name = fixed_planner("move 0.75 0.45 0.02 approach=down yaw=0\n")
    res, _ = HiWEAgent(AgentConfig(planner=PlannerConfig(backend=name))).run_episode(envs["pick_and_lift"], 0)
    assert not res.success and res.failed_stage == "motion"
    assert res.failure.stage == "motion" and res.failure.error_type == "IKError"


class _SkyPointer:
    """Test pointer: points at the top-left of the image, where the front camera sees no surface (NaN depth)."""

    name = "sky"

    def point(self, frame, instruction):
        uv = np.array([[10, 40], [30, 50], [50, 60]])
        assert np.isnan(frame.depth[uv[:, 1], uv[:, 0]]).all()
        text = format_object_points({"red block": uv})
        return ObjectPoints2D(frame.name, parse_object_points(text, frame.size), text)


def test_object_with_no_valid_depth_ends_the_episode_at_the_lift_stage(envs, monkeypatch):
    monkeypatch.setattr(POINTERS, "_targets", {**POINTERS._targets, "sky": _SkyPointer})
    res, _ = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="sky"))).run_episode(envs["pick_and_lift"], 0)
    assert not res.success and res.failed_stage == "lift"
    assert res.failure.error_type == "LiftingError" and "red block" in res.failure.message


def test_unknown_backends_list_the_valid_names():
    with pytest.raises(UnknownNameError, match="rules"):
        HiWEAgent(AgentConfig(planner=PlannerConfig(backend="gpt-9")))
    with pytest.raises(UnknownNameError, match="oracle"):
        HiWEAgent(AgentConfig(pointer=PointerConfig(backend="pointvlm-13b")))


@pytest.mark.slow
def test_cli_run_saves_result_video_and_points_picture(tmp_path, capsys):
    rc = main(["run", "--task", "pick_and_lift", "--seed", "0", "--output_dir", str(tmp_path)])
    out = capsys.readouterr().out
    d = tmp_path / "pick_and_lift_seed0"
    record = json.loads((d / "result.json").read_text())
    assert rc == 0 and record["success"] is True and "outcome: SUCCESS" in out
    assert "motion_execute" in out and record["config"]["planner"]["backend"] == "rules"
    assert (d / "episode.mp4").stat().st_size > 10_000 and (d / "points.png").stat().st_size > 1_000


def test_cli_unknown_task_lists_valid_names(tmp_path, capsys):
    rc = main(["run", "--task", "nope", "--output_dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "pick_and_lift" in err and "unknown task 'nope'" in err


def test_cli_user_instruction_overrides_the_task(tmp_path, capsys, fixed_planner):
    name = fixed_planner("open\n")
    # The default lite pointer reads the instruction: one about nothing it knows ends at the point stage, typed.
    main(["run", "--task", "pick_and_lift", "--planner.backend", name, "--instruction", "do a little dance",
          "--video", "False", "--output_dir", str(tmp_path / "lite")])
    record = json.loads((tmp_path / "lite" / "pick_and_lift_seed0" / "result.json").read_text())
    assert record["failed_stage"] == "point" and "names nothing it knows" in record["failure_reason"]
    # The PRIVILEGED oracle points at the task's objects whatever it is told; the plan runs, the task check says no.
    main(["run", "--task", "pick_and_lift", "--planner.backend", name, "--instruction", "do a little dance",
          "--pointer.backend", "oracle", "--video", "False", "--output_dir", str(tmp_path)])
    record = json.loads((tmp_path / "pick_and_lift_seed0" / "result.json").read_text())
    assert record["instruction"] == "do a little dance" and record["success"] is False
    assert record["failed_stage"] is None and record["failure_reason"].startswith("task check failed: ")
    assert record["error_type"] == "task_check" and record["info"]["predicates"]  # the task's named checks
    assert not all(record["info"]["predicates"].values())
