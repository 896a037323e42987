"""Registry-parametrised task checks: build, seeded reset, rendering, no interpenetration, do-nothing fails."""

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import UnknownNameError
from hiwe.outcome import Evaluation
from hiwe.tasks import TASKS


@pytest.fixture(scope="module", params=TASKS.names())
def env(request):
    e = TaskEnv(request.param)
    yield e
    e.close()


def _object_state(env):
    return np.concatenate([env.world.data.qpos.copy(), env.world.data.mocap_pos.ravel().copy()])


def test_same_seed_same_state_different_seeds_differ(env):
    i0 = env.reset(3)
    s0 = _object_state(env)
    i1 = env.reset(3)
    assert i0 == i1
    assert np.array_equal(s0, _object_state(env))
    env.reset(4)
    assert not np.allclose(s0, _object_state(env))


def _instantiates(instruction, templates):
    """True when ``instruction`` is one of ``templates`` with any ``{color}`` filled by an RLBench colour name."""
    import re

    from hiwe.tasks.colors import COLORS

    colour = "(?:" + "|".join(COLORS) + ")"
    return any(re.fullmatch(re.escape(t).replace(re.escape("{color}"), colour), instruction) for t in templates)


def test_instructions_come_from_the_task(env):
    seen = {env.reset(s) for s in range(12)}
    assert all(_instantiates(i, env.task.instructions) for i in seen), seen
    assert len(seen) >= 2


def test_all_cameras_render_and_show_the_relevant_objects(env):
    env.reset(0)
    obs = env.world.observe("x")
    assert set(obs.cameras) == {"front", "left_shoulder", "right_shoulder", "wrist"}
    for f in obs.cameras.values():
        assert f.rgb.shape == (256, 256, 3) and f.depth.dtype == np.float32
        assert np.isfinite(f.depth).mean() > 0.3
    front = obs.cameras["front"]
    for seed in range(10):
        env.reset(seed)
        front = env.world.render("front")
        for name in env.task.relevant_objects:
            m = front.mask(name)
            assert m.sum() > 20, f"seed {seed}: {name} not visible in the front camera"
            border = m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any()
            assert not border, f"seed {seed}: {name} is cut by the front image's border"


def test_nothing_interpenetrates_at_reset(env):
    for seed in range(5):
        env.reset(seed)
        d = env.world.data
        depths = [-d.contact[i].dist for i in range(d.ncon)]
        assert max(depths, default=0.0) < 2e-3, f"seed {seed}: penetration {max(depths) * 1000:.1f} mm"


def test_a_do_nothing_episode_fails(env):
    env.reset(0)
    env.world.step(500)
    ev = env.evaluate()
    assert isinstance(ev, Evaluation) and ev.success is False and ev.reason
    assert not all(ev.predicates.values()) and ev.info["reason"] == ev.reason


def test_unknown_task_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as e:
        TaskEnv("fly_to_the_moon")
    assert "pick_and_lift" in str(e.value) and "put_block" in str(e.value)


@pytest.mark.parametrize("mode", ["friction", "attach"])
@pytest.mark.parametrize("task", TASKS.names())
def test_the_privileged_reference_solution_succeeds(task, mode):
    from hiwe.sim.world import WorldConfig
    from hiwe.tasks.reference import run_reference

    env = TaskEnv(task, WorldConfig(grasp_mode=mode))
    try:
        results = [run_reference(env, seed) for seed in (0, 1)]
    finally:
        env.close()
    for r in results:
        assert r["success"], f"{task} ({mode}) seed {r['seed']}: {r['failed_stage']} {r['reason']}"
        assert r["grasp_mode"] == mode


def test_attach_mode_welds_a_graspable_object_and_releases_it_on_open():
    from hiwe.motion.plan_executor import execute_plan
    from hiwe.sim.world import WorldConfig

    env = TaskEnv("pick_and_lift", WorldConfig(grasp_mode="attach"))
    try:
        env.reset(0)
        w = env.world
        plan = env.task.reference_plan(w)
        execute_plan(w, plan, rng=np.random.default_rng(0))
        assert w.attached == "red block"
        tcp = w.tcp_pose()
        rel = np.linalg.inv(tcp) @ np.r_[env.task.pose_of(w, "red block")[0], 1.0]
        w.step(500)  # held still: the weld keeps the block's pose in the hand
        rel2 = np.linalg.inv(w.tcp_pose()) @ np.r_[env.task.pose_of(w, "red block")[0], 1.0]
        assert np.linalg.norm(rel2 - rel) < 2e-3
        w.set_gripper(True)
        w.step(500)
        assert w.attached is None and env.task.pose_of(w, "red block")[0][2] < 0.03  # it fell back to the table
    finally:
        env.close()


def test_attach_mode_never_welds_a_non_graspable_object():
    from hiwe.sim.world import WorldConfig

    env = TaskEnv("push_block", WorldConfig(grasp_mode="attach"))
    try:
        env.reset(0)
        assert env.world.graspable == [] and env.world.model.neq == 0
    finally:
        env.close()


def test_push_block_fails_when_the_block_was_lifted_on_the_way():
    env = TaskEnv("push_block")
    try:
        env.reset(0)
        w, task = env.world, env.task
        target = task.pose_of(w, "target")[0]
        qadr = w.model.jnt_qposadr[w.model.body("obj/block/0").jntadr[0]]
        w.data.qpos[qadr + 2] += 0.03  # carried 3 cm up for a moment (as a pick-and-place would) ...
        w.step(1)
        w.data.qpos[qadr:qadr + 3] = [target[0], target[1], task.BLOCK / 2 + 0.001]  # ... then set on the target
        w.data.qvel[:] = 0
        w.step(300)
        ev = env.evaluate()
        assert ev.predicates["on_target"] and ev.predicates["resting"] and ev.predicates["released"]
        assert not ev.predicates["never_lifted"] and not ev.success and "lifted" in ev.reason
        env.reset(0)  # a new episode forgets it; a block never lifted passes the check
        env.world.step(300)
        assert env.evaluate().predicates["never_lifted"]
    finally:
        env.close()


def test_hiwe_tasks_lists_instructions_and_renders_a_picture_per_task(tmp_path, capsys):
    from PIL import Image

    from hiwe.cli import main

    assert main(["tasks", "--render", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for name in TASKS.names():
        assert name in out and TASKS.get(name).instructions[0] in out
        img = np.asarray(Image.open(tmp_path / f"{name}.png"))
        assert img.shape == (256, 256, 3) and img.std() > 10
