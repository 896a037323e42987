"""With the sensor-only world, no code path outside the pointer and the task's success check reads the simulator's
segmentation, object poses or contacts: episodes run with those accessors made to raise.

The pointer here answers with pixels the test computed beforehand from the ground-truth masks (the test may read
ground truth; the agent may not), so the episode itself needs no segmentation at all: the world renders none.
The same guard stops the PRIVILEGED simulator world at once (the control that shows the guard bites).
"""

from __future__ import annotations

import dataclasses
import importlib

import pytest

from hiwe.env import TaskEnv
from hiwe.perception import POINTERS
from hiwe.perception.config import PointerConfig
from hiwe.perception.oracle import OraclePointer
from hiwe.pipeline import AgentConfig, HiWEAgent
from hiwe.world.config import WorldModelConfig

#: what the agent must not touch: simulator state accessors, the scene-copy collision checker, segmentation.
GUARDED = [("hiwe.sim.robot_world.RobotWorld", "body_pos"), ("hiwe.sim.robot_world.RobotWorld", "entity_bodies"),
           ("hiwe.tasks.base.Task", "pose_of"), ("hiwe.tasks.base.Task", "yaw_of"), ("hiwe.tasks.base.Task", "is_held"),
           ("hiwe.motion.collision.CollisionChecker", "__init__"), ("hiwe.geometry.lifting", "obstacle_points"),
           ("hiwe.types.CameraFrame", "mask")]


class GroundTruthRead(AssertionError):
    pass


def _forbidden(*_a, **_k):
    raise GroundTruthRead("a stage read the simulator's ground truth")


class _Replay:
    """A pointer that answers with precomputed points, reading nothing of the frame."""

    name = "replay"
    answers: dict = {}

    def point(self, frame, instruction):
        return self.answers[frame.name]


def _guarded_agent(env: TaskEnv, seeds, backend: str, monkeypatch) -> tuple[HiWEAgent, dict]:
    answers = {}
    for seed in seeds:  # ground truth, read by the test only: the oracle's answer on each episode's scene
        ins = env.reset(seed)
        answers[seed] = OraclePointer(env.task.relevant_objects).point(env.world.observe(ins).cameras["front"], ins)
    monkeypatch.setattr(POINTERS, "_targets", {**POINTERS._targets, "replay": _Replay})
    monkeypatch.setattr(env.world, "config", dataclasses.replace(env.world.config, segmentation=False))
    originals = {}
    for path, attr in GUARDED:
        mod, _, cls = path.rpartition(".")
        owner = getattr(importlib.import_module(mod), cls) if cls[0].isupper() else importlib.import_module(path)
        originals[(owner, attr)] = vars(owner)[attr]  # the raw descriptor (staticmethods stay static)

    def guard(on: bool) -> None:
        for (owner, attr), orig in originals.items():
            setattr(owner, attr, _forbidden if on else orig)

    evaluate, reset = TaskEnv.evaluate, TaskEnv.reset

    def guarded_reset(self, seed):  # the simulator sets its scene up (it may read its own state)
        guard(False)
        out = reset(self, seed)
        guard(True)
        return out

    def judged(self):  # the task's success check may read ground truth
        guard(False)
        try:
            return evaluate(self)
        finally:
            guard(True)

    monkeypatch.setattr(TaskEnv, "reset", guarded_reset)
    monkeypatch.setattr(TaskEnv, "evaluate", judged)
    monkeypatch.setattr(TaskEnv, "close", lambda self, close=TaskEnv.close: (guard(False), close(self)))
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="replay"), world=WorldModelConfig(backend=backend)))
    return agent, answers


@pytest.mark.parametrize("task", ["pick_and_lift", "put_block"])
def test_sensor_world_episodes_never_read_ground_truth(task, monkeypatch):
    env = TaskEnv(task)
    try:
        agent, answers = _guarded_agent(env, (0, 1), "sensor", monkeypatch)
        ok = 0
        for seed, answer in answers.items():
            _Replay.answers = {"front": answer}
            res, art = agent.run_episode(env, seed)
            assert all(f.segmentation is None for f in art.observation.cameras.values())
            ok += res.success
        assert ok >= 1  # the sensor-only agent still does the task
    finally:
        env.close()


def test_the_guard_stops_the_privileged_simulator_world(monkeypatch):
    env = TaskEnv("pick_and_lift")
    try:
        agent, answers = _guarded_agent(env, (0,), "simulator", monkeypatch)
        _Replay.answers = {"front": answers[0]}
        with pytest.raises(GroundTruthRead):
            agent.run_episode(env, 0)
    finally:
        env.close()


def test_the_default_agent_reads_no_ground_truth_at_all(monkeypatch):
    """The offline default (lite pointer, rules planner, sensor-only world): nothing but the task's success check
    reads the simulator's state, the pointer included; the renderer makes no segmentation."""
    env = TaskEnv("put_block")
    try:
        _guarded_agent(env, (), "sensor", monkeypatch)  # installs the guards; its replay agent is not used
        agent = HiWEAgent()
        assert agent.config.pointer.backend == "lite" and agent.config.world.backend == "sensor"
        ok = 0
        for seed in (0, 1):
            res, art = agent.run_episode(env, seed)
            assert all(f.segmentation is None for f in art.observation.cameras.values())
            ok += res.success
        assert ok >= 1, res.failure_reason
    finally:
        env.close()
