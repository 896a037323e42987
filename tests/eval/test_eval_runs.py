"""The evaluation harness on real episodes: 1 vs 2 workers, resume after SIGKILL, failures recorded, Ray.

Small matrices (one task x 2 seed groups x 2 episodes) keep this under about a minute on 2 cores.
"""

from __future__ import annotations

import collections
import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hiwe.eval.config import EvalConfig
from hiwe.eval.presets import PRESETS, Preset
from hiwe.eval.runner import run_eval
from hiwe.eval.store import read_records

TASK = "pick_and_lift"
MATRIX = ["--tasks", TASK, "--seeds", "2", "--episodes", "2"]


def _cfg(out: Path, **kw) -> EvalConfig:
    return EvalConfig(tasks=(TASK,), seeds=2, episodes=2, output_dir=str(out), artefacts="none", **kw)


def _outcomes(records: list[dict]) -> dict:
    """What must not depend on workers or interruptions: per key, the outcome, failed stage, instruction, sim time."""
    return {r["key"]: (r["outcome"], r["failed_stage"], r["instruction"], r["sim_time_s"]) for r in records}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict:
    """An uninterrupted run on one worker process."""
    run = run_eval(_cfg(tmp_path_factory.mktemp("ref"), workers=1), progress=False)
    assert len(run.records) == 4 and run.ran == 4 and run.workers == 1
    return _outcomes(run.records)


def test_reference_run_is_sane(reference):
    assert len(reference) == 4
    assert sum(o[0] == "success" for o in reference.values()) >= 3, reference
    seeds = sorted(int(k.split("/")[2]) * 10_000 + int(k.split("/")[3]) for k in reference)
    assert seeds == [0, 1, 10_000, 10_001]


def test_an_episode_replays_from_its_seed_alone(reference):
    from hiwe.env import TaskEnv
    from hiwe.pipeline import HiWEAgent

    key = next(k for k in reference if k.endswith("/1/1"))  # seed group 1, episode 1 -> seed 10001
    env = TaskEnv(TASK)
    try:
        res, _ = HiWEAgent().run_episode(env, 10_001)  # a fresh environment, as `hiwe run --seed 10001` makes
    finally:
        env.close()
    outcome = "success" if res.success else "failure"
    assert (outcome, res.failed_stage, res.instruction, round(res.sim_time_s, 4)) == reference[key]


def test_two_workers_give_the_same_results_as_one(reference, tmp_path):
    run = run_eval(_cfg(tmp_path, workers=2), progress=False)
    assert run.workers == 2
    assert len({r["worker"] for r in run.records}) == 2  # both workers ran episodes
    assert _outcomes(run.records) == reference
    again = run_eval(_cfg(tmp_path, workers=2), progress=False)  # everything stored: nothing reruns
    assert again.ran == 0 and _outcomes(again.records) == reference
    assert len(read_records(tmp_path)) == 4


def test_inline_backend_matches(reference, tmp_path):
    run = run_eval(dataclasses.replace(_cfg(tmp_path, backend="inline"), seeds=1, episodes=1), progress=False)
    assert run.ran == 1 and _outcomes(run.records) == {k: v for k, v in reference.items() if k.endswith("/0/0")}
    assert run.records[0]["worker"].endswith(f":{os.getpid()}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_resume_after_sigkill_loses_and_repeats_nothing(reference, tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hiwe.cli", "eval", *MATRIX, "--workers", "1", "--artefacts", "none",
           "--output_dir", str(out)]
    env = os.environ | {"MUJOCO_GL": "egl"}
    log = open(tmp_path / "first.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
    results = out / "results.jsonl"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if results.exists() and results.read_bytes().count(b"\n") >= 1:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed: " + (tmp_path / "first.log").read_text()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        first = read_records(out)
        assert 1 <= len(first) < 4, "killed mid-run"
        # the orphaned worker notices its parent is gone and exits by itself
        worker_pid = int(first[0]["worker"].rsplit(":", 1)[1])
        t0 = time.monotonic()
        while _pid_alive(worker_pid) and time.monotonic() - t0 < 30:
            time.sleep(0.1)
        assert not _pid_alive(worker_pid), "the worker outlived its killed parent"
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # anything left of the killed run
        except ProcessLookupError:
            pass
        log.close()
    second = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0, second.stderr[-3000:]
    assert f"{len(first)} already stored, {4 - len(first)} to run" in second.stderr
    lines = read_records(out)
    counts = collections.Counter(r["key"] for r in lines)
    assert len(lines) == 4 and set(counts.values()) == {1}, counts  # no lost and no duplicated episode
    assert [r["key"] for r in lines[: len(first)]] == [r["key"] for r in first]  # finished ones kept as they were
    assert _outcomes(lines) == reference
    assert "task average" in second.stdout and (out / "report" / "report.md").exists()


FAULTY = '''
import os
import time

from hiwe.perception import POINTERS


class _Base:
    def __init__(self):
        pass


@POINTERS.register("eval-test-buggy")
class Buggy(_Base):
    name = "eval-test-buggy"

    def point(self, frame, instruction):
        return 1 / 0


@POINTERS.register("eval-test-crashy")
class Crashy(_Base):
    name = "eval-test-crashy"

    def point(self, frame, instruction):
        os._exit(3)


@POINTERS.register("eval-test-misconfigured")
class Misconfigured(_Base):
    name = "eval-test-misconfigured"

    def __init__(self, **options):
        from hiwe.errors import ConfigError

        raise ConfigError("eval-test-misconfigured needs a model directory")


@POINTERS.register("eval-test-sleepy")
class Sleepy(_Base):
    name = "eval-test-sleepy"

    def point(self, frame, instruction):
        time.sleep(600)
'''


def test_exceptions_crashes_and_timeouts_are_recorded_and_the_run_goes_on(tmp_path, monkeypatch):
    mod = "hiwe_eval_test_faulty_pointers"
    (tmp_path / f"{mod}.py").write_text(textwrap.dedent(FAULTY))
    monkeypatch.syspath_prepend(str(tmp_path))  # spawned workers inherit sys.path
    __import__(mod)  # registered here too: the parent checks backend names before running
    monkeypatch.setattr(PRESETS, "_targets", dict(PRESETS._targets))
    rows = (("sleepy", {"pointer.backend": "eval-test-sleepy"}), ("buggy", {"pointer.backend": "eval-test-buggy"}),
            ("crashy", {"pointer.backend": "eval-test-crashy"}),
            ("misconfigured", {"pointer.backend": "eval-test-misconfigured"}), ("oracle", {}))
    PRESETS.add("eval-test-faults", Preset("eval-test-faults", "faulty pointers", (TASK,), rows))
    cfg = dataclasses.replace(_cfg(tmp_path, workers=2, timeout_s=25.0, imports=(mod,)), seeds=1, episodes=1,
                              preset="eval-test-faults")
    t0 = time.monotonic()
    run = run_eval(cfg, progress=False)
    by = {r["variant"]: r for r in run.records}
    assert set(by) == {"sleepy", "buggy", "crashy", "oracle"}
    assert by["buggy"]["outcome"] == "error" and by["buggy"]["failed_stage"] == "error"
    assert by["buggy"]["error_type"] == "ZeroDivisionError" and "1 / 0" in by["buggy"]["traceback"]
    assert by["crashy"]["outcome"] == "error" and by["crashy"]["failed_stage"] == "crash"
    assert "exit code 3" in by["crashy"]["failure_reason"]
    assert by["sleepy"]["failed_stage"] == "timeout" and by["sleepy"]["wall_s"] >= 25.0
    assert by["sleepy"]["error_type"] == "TimeoutError" and "error_type" not in by["oracle"]
    assert by["oracle"]["outcome"] == "success"  # the run went on after the bug, the crash and the timeout
    # a configuration error is not an episode outcome: nothing stored, the variant reported, its episodes skipped
    assert "misconfigured" not in by and "needs a model directory" in run.config_errors["misconfigured"]
    assert time.monotonic() - t0 < 120
    # errors are not rerun by default; --retry_errors reruns exactly them
    assert run_eval(cfg, progress=False).ran == 0
    retry = run_eval(dataclasses.replace(cfg, retry_errors=True, variants=("buggy", "oracle")), progress=False)
    assert retry.ran == 1 and {r["variant"] for r in retry.records} == {"buggy", "oracle"}


def test_ray_backend_on_a_local_instance(reference, tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'hiwe[eval]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        run = run_eval(_cfg(tmp_path, backend="ray", workers=2), progress=False)
        assert run.workers == 2 and run.ran == 4
        assert _outcomes(run.records) == reference
        assert ray.is_initialized()  # the runner leaves a Ray instance it did not start
    finally:
        ray.shutdown()
