"""VoxPoser episodes whose value-map program comes over HTTP from the loopback chat server; the map planner."""

from __future__ import annotations

import json

import numpy as np
import pytest
from episodes import run
from llm_server import ok

from hiwe.baselines.voxposer import SYSTEM_PROMPT, MapPlanner, VoxelGrid, VoxPoserAgent
from hiwe.errors import ProgramRuntimeError
from hiwe.pipeline import AgentConfig, make_agent
from hiwe.planning.config import OpenAIPlannerConfig, PlannerConfig
from hiwe.types import GripperCommand, Workspace

pytest.importorskip("openai")

def pick_program(name: str) -> str:
    """A VoxPoser-style program that moves above ``name``, grasps it and lifts it 15 cm."""
    return f"""block = detect({name!r})
i, j, k = block['position']
top = block['aabb'][1][2]
rotation_map = get_empty_rotation_map()
rotation_map[:, :, :] = grasp_yaw({name!r})
above = get_empty_affordance_map()
above[i, j, top + cm2index(8, 'z')] = 1
gripper_map = get_empty_gripper_map()
gripper_map[i, j, top + cm2index(8, 'z')] = 1
execute(above, rotation_map=rotation_map, gripper_map=gripper_map)
grasp = get_empty_affordance_map()
grasp[i, j, k] = 1
gripper_map = get_empty_gripper_map()
gripper_map[i, j, k] = 0
execute(grasp, rotation_map=rotation_map, gripper_map=gripper_map)
lift = get_empty_affordance_map()
lift[i, j, k + cm2index(15, 'z')] = 1
execute(lift)
"""


#: Put, in the style of the prompt's first example: pick, then carry above the target and release.
PUT = "```python\n" + pick_program("block") + """target = detect('target')
ti, tj, tk = target['position']
h = target['aabb'][1][2] + (k - block['aabb'][0][2]) + cm2index(2, 'z')
carry = get_empty_affordance_map()
carry[ti, tj, h + cm2index(8, 'z')] = 1
execute(carry)
drop = get_empty_affordance_map()
drop[ti, tj, h] = 1
gripper_map = get_empty_gripper_map()
gripper_map[ti, tj, h] = 1
execute(drop, gripper_map=gripper_map)
```"""

#: Pick and lift the red block.
LIFT = "```python\n" + pick_program("red block") + "```"

#: The prompt's push example, for the push task's names.
PUSH = "```python\n" + SYSTEM_PROMPT.split("# Query: slide the cube onto the goal patch.\n")[1].replace(
    "'cube'", "'block'").replace("'goal patch'", "'target'") + "```"


def voxposer_config(server, **kw) -> AgentConfig:
    return AgentConfig(policy="voxposer", planner=PlannerConfig(backend="openai", openai=OpenAIPlannerConfig(
        model="deepseek-chat", base_url=server.base_url, retry_backoff_s=0.01, **kw)))


@pytest.mark.slow
@pytest.mark.parametrize(("task", "answer"), [("put_block", PUT), ("pick_and_lift", LIFT),
                                                    ("push_block", PUSH)])
def test_voxposer_completes_a_task_with_a_served_program(task, answer, chat_server):
    chat_server.default = lambda body: ok(answer)
    agent = make_agent(voxposer_config(chat_server))
    assert isinstance(agent, VoxPoserAgent)
    res, art = run(agent, task, 0)
    assert res.success, res.failure_reason
    sent = chat_server.requests[0]["body"]["messages"]
    assert sent[0]["content"] == SYSTEM_PROMPT and "# Query: " in sent[1]["content"]
    assert res.info["policy"] == "voxposer" and res.info["answers"] == [answer]
    assert art.plan is not None and GripperCommand.CLOSE in art.plan.steps
    json.dumps(res.info)


def _planner() -> MapPlanner:
    grid = VoxelGrid.of(Workspace())
    return MapPlanner(grid, grid.center(np.array([5, 30, 10])), Workspace())


def test_a_path_through_free_space_is_one_straight_move_to_the_exact_affordance():
    mp = _planner()
    aff = np.zeros(mp.grid.shape)
    aff[30, 30, 10] = 1.0
    aff[31, 30, 10] = 1.0  # two best voxels: the waypoint is their centre
    mp.execute(aff)
    assert len(mp.lines) == 1 and not mp.lines[0].endswith("linear")
    np.testing.assert_allclose(mp.tcp, mp.grid.center(np.array([30.5, 30, 10])))


def test_the_avoidance_map_bends_the_path_around_a_wall():
    mp = _planner()
    aff = np.zeros(mp.grid.shape)
    aff[30, 30, 10] = 1.0
    avoid = np.zeros(mp.grid.shape)
    avoid[17:19, 20:41, :] = 1.0  # a wall across the straight line, open beyond y = 41 (and below y = 20)
    mp.execute(aff, avoidance_map=avoid)
    assert len(mp.lines) >= 2  # a corner around the wall
    ys = [float(line.split()[2]) for line in mp.lines]
    y_wall = (mp.grid.center(np.array([0, 20, 0]))[1], mp.grid.center(np.array([0, 40, 0]))[1])
    assert any(y < y_wall[0] or y > y_wall[1] for y in ys[:-1])


def test_gripper_and_rotation_maps_act_where_the_path_reaches_them():
    mp = _planner()
    aff, grip, rot = np.zeros(mp.grid.shape), np.full(mp.grid.shape, np.nan), np.full(mp.grid.shape, np.nan)
    aff[20, 30, 5] = 1.0
    grip[20, 30, 5] = 0.0
    rot[:] = 30.0
    mp.execute(aff, rotation_map=rot, gripper_map=grip)
    assert mp.lines[-1] == "close" and "yaw=30.0" in mp.lines[0] and not mp.gripper_open


def test_bad_maps_are_typed_errors():
    mp = _planner()
    with pytest.raises(ProgramRuntimeError, match="no positive voxel"):
        mp.execute(np.zeros(mp.grid.shape))
    with pytest.raises(ProgramRuntimeError, match="must be a map of shape"):
        mp.execute(np.zeros((3, 3, 3)))
    aff, tilt = np.zeros(mp.grid.shape), np.full(mp.grid.shape, 90.0)
    aff[20, 30, 5] = 1.0
    with pytest.raises(ProgramRuntimeError, match="tilt must be"):
        mp.execute(aff, tilt_map=tilt)


@pytest.mark.slow
def test_a_hostile_map_program_is_refused_and_nothing_runs(chat_server, tmp_path):
    marker = tmp_path / "marker"
    walk = f"f = detect.__class__\nopen('{marker}', 'w')"
    chat_server.script = [ok(walk), ok(PUT)]
    res, _ = run(make_agent(voxposer_config(chat_server)), "put_block", 0)
    assert res.success, res.failure_reason
    assert not marker.exists()
    assert res.info["attempt_errors"][0].startswith("ProgramRefusedError: line 1")
