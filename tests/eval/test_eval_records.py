"""Work items, records and typed failures without simulation: the JSON a store line holds, failures' stored form,
the one artefact writer."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from hiwe.artefacts import RESULT_FILE, VIDEO_FILE, write_episode_artefacts
from hiwe.errors import (
    ConfigError,
    Failure,
    IKError,
    OutOfWorkspaceError,
    failure_from_exception,
    task_check_failure,
)
from hiwe.eval.backends import BACKENDS, InlineBackend, make_backend
from hiwe.eval.records import EpisodeItem, EpisodeRecord
from hiwe.eval.store import ResultStore, read_records
from hiwe.eval.worker import error_record
from hiwe.outcome import EpisodeArtefacts

#: the keys (in order) of every record stored before records became dataclasses
STORED_KEYS = ["key", "variant", "config_hash", "task", "seed", "episode", "episode_seed", "config", "outcome",
               "success", "failed_stage", "failure_reason", "instruction", "timings_s", "wall_s", "sim_time_s", "info",
               "artefacts", "worker", "finished", "hiwe_version"]


def _item(**kw) -> EpisodeItem:
    return EpisodeItem(**({"key": "h/put_block/1/2", "variant": "HiWE", "config_hash": "h", "agent": {"a": 1},
                           "task": "put_block", "seed": 1, "episode": 2, "episode_seed": 10_002} | kw))


def test_failures_of_exceptions_name_their_stage_and_type():
    f = failure_from_exception(OutOfWorkspaceError("waypoint 2 z = 0.9 is above the workspace"))
    assert f == Failure("plan", "OutOfWorkspaceError", "waypoint 2 z = 0.9 is above the workspace")
    assert f.failed_stage == "plan" and f.reason == "OutOfWorkspaceError: waypoint 2 z = 0.9 is above the workspace"
    assert failure_from_exception(IKError("x")).stage == "motion"
    assert failure_from_exception(ConfigError("x")).stage == "config"
    assert failure_from_exception(ZeroDivisionError("division by zero")) == Failure(
        "error", "ZeroDivisionError", "division by zero")
    t = task_check_failure("block not lifted")
    assert t.stage == "task_check" and t.failed_stage is None and t.reason == "task check failed: block not lifted"


def test_error_records_keep_the_stored_keys_and_round_trip(tmp_path):
    crash = error_record(_item(), Failure("crash", "ProcessExpired", "worker process h:1 died (exit code 3)"),
                         wall_s=1.23456, worker="h:1")
    assert crash.outcome == "error" and crash.failed_stage == "crash"
    assert crash.failure_reason == "worker process h:1 died (exit code 3)" and crash.wall_s == 1.2346
    assert list(crash.to_json()) == STORED_KEYS + ["error_type"]  # no traceback key when there is none
    assert crash.error_type == "ProcessExpired"
    assert crash.config == {"agent": {"a": 1}, "world": {"grasp_mode": "friction"}, "task": "put_block",
                            "suite": "hiwe", "seed": 1, "episode": 2, "episode_seed": 10_002}
    typed = error_record(_item(key="k2"), failure_from_exception(IKError("unreachable")), tb="Traceback ...")
    assert typed.outcome == "failure" and typed.failed_stage == "motion"
    assert list(typed.to_json()) == STORED_KEYS + ["traceback", "error_type"] and typed.error_type == "IKError"
    with ResultStore(tmp_path) as st:
        st.append(crash)
        st.append(typed)
        assert st.records["k2"]["failure_reason"] == "IKError: unreachable"
    back = [EpisodeRecord.from_json(r) for r in read_records(tmp_path)]
    assert back == [crash, typed]
    older = {k: v for k, v in crash.to_json().items() if k != "error_type"}  # a line stored before error_type
    assert EpisodeRecord.from_json(older).error_type == ""


def test_inline_backend_skips_what_it_is_told_and_unknown_backends_are_refused():
    class Cfg:
        backend, imports = "inline", ()

    backend = make_backend(Cfg(), 3)
    assert isinstance(backend, InlineBackend) and backend.workers == 1
    assert list(backend.run([_item(), _item(key="k2")], lambda it: True)) == []
    Cfg.backend = "threads"
    with pytest.raises(ConfigError, match="inline"):
        make_backend(Cfg(), 3)
    assert set(BACKENDS) == {"inline", "local", "ray"}


def test_the_artefact_writer_writes_what_it_is_given(tmp_path):
    frames = [np.full((48, 64, 3), i * 20, np.uint8) for i in range(6)]
    paths = write_episode_artefacts(tmp_path / "ep", None, record={"task": "t", "success": False},
                                    video_frames=frames)
    assert paths == {"video": str(tmp_path / "ep" / VIDEO_FILE)}
    assert (tmp_path / "ep" / VIDEO_FILE).stat().st_size > 0
    assert json.loads((tmp_path / "ep" / RESULT_FILE).read_text()) == {"task": "t", "success": False,
                                                                      "artefacts": paths}
    assert write_episode_artefacts(tmp_path / "none", EpisodeArtefacts()) == {}
    assert not (tmp_path / "none" / RESULT_FILE).exists()


def test_the_points_picture_comes_from_the_pointed_camera(tmp_path):
    from hiwe.types import CameraFrame, ObjectPoints2D, Observation

    rgb = np.zeros((60, 80, 3), np.uint8)
    frame = CameraFrame(name="front", rgb=rgb, depth=np.ones((60, 80), np.float32), K=np.eye(3),
                        T_world_camera=np.eye(4))
    pointed = ObjectPoints2D("front", {"block": np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 10.0]])}, "raw")
    obs = Observation(cameras={"front": frame}, instruction="lift the block", gripper_open=True,
                      tcp_position=np.zeros(3), joint_positions=np.zeros(7))
    art = EpisodeArtefacts(observation=obs, pointed=pointed)
    paths = write_episode_artefacts(tmp_path, art)
    img = Image.open(paths["points_picture"])
    assert img.format == "PNG" and np.asarray(img).std() > 0  # the points are drawn on the black image
    assert write_episode_artefacts(tmp_path / "p", art, points=False) == {}
