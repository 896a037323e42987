"""``hiwe collect``: an interrupted collection resumes without losing or duplicating an episode; failed and
crashing episodes are counted and reported, never written; a store recorded otherwise is refused; the command's
exports and exit status."""

from __future__ import annotations

import json
import shutil

import pytest

from hiwe.cli import main
from hiwe.demos import collect as collect_mod
from hiwe.demos.collect import CollectConfig, collect, episode_dir, read_attempts, stored_episodes
from hiwe.demos.episode import Episode
from hiwe.errors import ConfigError

CAMS = ("front", "wrist")



@pytest.fixture
def episode(demo_episode):
    """The recorded episode of the session's demo store (tests/conftest.py)."""
    return demo_episode


def _cfg(root, **kw) -> CollectConfig:
    base = dict(task="pick_and_lift", source="reference", image_size=32, cameras=CAMS, formats=(),
                output_dir=str(root), progress=False)
    return CollectConfig(**(base | kw))


@pytest.fixture
def fake_runner(monkeypatch, episode):
    """_Runner whose episodes are the recorded one under each seed: seeds in ``fail`` fail, in ``crash`` raise."""
    calls: list[int] = []
    plan = {"fail": set(), "crash": set()}

    class Fake:
        def __init__(self, cfg):
            self.cfg = cfg

        def run(self, seed):
            calls.append(seed)
            if seed in plan["crash"]:
                raise RuntimeError("a bug in the episode")
            if seed in plan["fail"]:
                return {"success": False, "failed_stage": "grasp", "reason": "no grasp", "instruction": "x"}, None
            ep = Episode(**{**episode.__dict__, "seed": seed})
            return {"success": True, "failed_stage": None, "reason": "", "instruction": ep.instruction}, ep

        def close(self):
            pass

    monkeypatch.setattr(collect_mod, "_Runner", Fake)
    return calls, plan


def test_a_killed_collection_resumes_without_losing_or_duplicating(tmp_path, fake_runner):
    calls, _ = fake_runner
    root = tmp_path / "store"
    assert collect(_cfg(root, episodes=2))["episodes"] == 2
    # killed twice over: after seed 1's episode was renamed into place but before its attempt line, and while
    # writing seed 2's episode (a half-written temporary directory), and mid-line in the attempts file
    lines = (root / "attempts.jsonl").read_text().splitlines()
    (root / "attempts.jsonl").write_text(lines[0] + "\n" + '{"task": "pick_and_lift", "se')
    half = episode_dir(root, "pick_and_lift", 2).with_name(".tmp-00002")
    shutil.copytree(episode_dir(root, "pick_and_lift", 1), half)
    calls.clear()
    report = collect(_cfg(root, episodes=4))
    assert calls == [2, 3]  # seeds 0 and 1 are not run again
    assert report["episodes"] == 4 and report["attempts"] == 4
    seeds = [a["seed"] for a in read_attempts(root)]
    assert sorted(seeds) == [0, 1, 2, 3] and len(seeds) == 4
    assert [int(d.name[5:]) for d in stored_episodes(root)] == [0, 1, 2, 3]
    assert not list((root / "episodes" / "pick_and_lift").glob(".tmp-*"))
    assert next(a for a in read_attempts(root) if a["seed"] == 1).get("recovered") is True
    calls.clear()
    assert collect(_cfg(root, episodes=4))["episodes"] == 4 and calls == []  # complete: nothing runs


def test_failures_and_crashes_are_counted_and_never_written(tmp_path, fake_runner):
    calls, plan = fake_runner
    plan["fail"], plan["crash"] = {0, 2}, {1}
    root = tmp_path / "store"
    report = collect(_cfg(root, episodes=2, max_attempts=10))
    assert calls == [0, 1, 2, 3, 4]
    assert report["episodes"] == 2 and report["failed"] == 3 and report["failures_by_stage"] == {"grasp": 2,
                                                                                                "error": 1}
    assert [int(d.name[5:]) for d in stored_episodes(root)] == [3, 4]
    crash = next(a for a in read_attempts(root) if a["seed"] == 1)
    assert crash["reason"] == "RuntimeError: a bug in the episode" and "Traceback" in crash["traceback"]
    # the attempt limit stops a task that keeps failing; the command says so with exit status 1
    plan["fail"] = set(range(100))
    report = collect(_cfg(tmp_path / "other", episodes=2, max_attempts=3))
    assert (report["episodes"], report["attempts"], report["complete"]) == (0, 3, False)
    assert main(["collect", "--task", "pick_and_lift", "--source", "reference", "--episodes", "1", "--max_attempts",
                 "1", "--cameras", "front", "wrist", "--image_size", "32", "--formats", "--output_dir",
                 str(tmp_path / "cli")]) == 1


def test_a_store_recorded_otherwise_and_bad_options_are_refused(tmp_path, fake_runner):
    root = tmp_path / "store"
    collect(_cfg(root, episodes=1))
    with pytest.raises(ConfigError, match="other settings.*fps"):
        collect(_cfg(root, episodes=2, fps=20.0))
    with pytest.raises(ConfigError, match="--formats mp4: unknown"):
        _cfg(root, formats=("mp4",))
    with pytest.raises(ConfigError, match="--episodes must be >= 1"):
        _cfg(root, episodes=0)
    assert main(["collect", "--episodes", "0"]) == 2


def test_the_command_exports_every_format_from_the_store(tmp_path, fake_runner, capsys):
    root = tmp_path / "store"
    rc = main(["collect", "--task", "pick_and_lift", "--source", "reference", "--episodes", "2", "--cameras", "front",
               "wrist", "--image_size", "32", "--formats", "lerobot", "rlbench", "robomimic", "--output_dir", str(root),
               "--progress", "False"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "2/2 demonstrations from 2 attempts" in out
    assert json.loads((root / "lerobot" / "meta" / "info.json").read_text())["total_episodes"] == 2
    assert len(list((root / "rlbench" / "pick_and_lift" / "all_variations" / "episodes").iterdir())) == 2
    assert (root / "robomimic" / "pick_and_lift.hdf5").is_file()
    report = json.loads((root / "report.json").read_text())
    assert report["formats"]["lerobot"] == str(root / "lerobot") and report["complete"]
