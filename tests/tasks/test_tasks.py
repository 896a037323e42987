"""Registry-parametrised task checks: build, seeded reset, rendering, no interpenetration, do-nothing fails."""

import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.errors import UnknownNameError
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


def test_instructions_come_from_the_task(env):
    seen = {env.reset(s) for s in range(12)}
    assert seen <= set(env.task.instructions) and len(seen) >= 2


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
    assert ev["success"] is False and ev["reason"]


def test_unknown_task_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as e:
        TaskEnv("fly_to_the_moon")
    assert "pick_and_lift" in str(e.value) and "put_block" in str(e.value)
