"""Mechanisms of the articulated tasks: box lid hinge limits, the wine cap's thread, the lamp's spring button, the
jar's free lid; and that the rules skills pick these tasks' instructions."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from hiwe.env import TaskEnv
from hiwe.sim.world import WorldConfig
from hiwe.tasks.articulated import set_joint_q
from hiwe.tasks.colors import COLORS


@pytest.fixture(scope="module")
def wine():
    e = TaskEnv("open_wine")
    yield e
    e.close()


@pytest.fixture(scope="module")
def lamp():
    e = TaskEnv("lamp_on")
    yield e
    e.close()


@pytest.mark.parametrize("task, start_deg", [("close_box", 150.0), ("open_box", 0.0)])
def test_box_lid_hinge_has_rlbenchs_limits_and_rests_where_the_task_starts(task, start_deg):
    env = TaskEnv(task, WorldConfig(grasp_mode="attach"))
    try:
        env.reset(0)
        m, w = env.world.model, env.world
        j = m.joint("obj/box lid/hinge")
        assert m.jnt_type[j.id] == mujoco.mjtJoint.mjJNT_HINGE
        assert np.allclose(m.jnt_range[j.id], [-0.2531, 2.3649])
        assert "box lid" not in w.graspable  # friction only, as in RLBench
        w.step(500)  # gravity holds it at its limit
        assert env.evaluate().extras["lid_open_deg"] == pytest.approx(start_deg, abs=0.5)
        # the shut lid lies level on the box's rim, 0.155 m up
        set_joint_q(w, "obj/box lid/hinge", -0.2531)
        mujoco.mj_forward(m, w.data)
        assert w.data.geom_xpos[m.geom("obj/box lid/geom").id][2] == pytest.approx(0.155, abs=1e-3)
    finally:
        env.close()


def _turn_cap(env, torque: float, steps: int) -> None:
    """Twist the cap about z for ``steps`` physics steps, then stop it (neck and cap at rest)."""
    w = env.world
    m = w.model
    cap = m.body("obj/wine cap/0").id
    w.data.xfrc_applied[cap] = [0.0, 0.0, 0.0, 0.0, 0.0, torque]
    w.step(steps)
    w.data.xfrc_applied[cap] = 0.0
    for j in ("obj/wine bottle/neck", "obj/wine cap/free"):
        dof = m.joint(j).dofadr[0]
        w.data.qvel[dof : dof + (6 if j.endswith("free") else 1)] = 0.0


def test_wine_cap_is_held_by_its_thread_until_turned_150_degrees(wine):
    w = wine.world
    wine.reset(0)
    cap = w.model.body("obj/wine cap/0").id
    z0 = w.data.xpos[cap][2]
    # pulled up with 20 N (300 times its weight) while on the thread: it stays
    w.data.xfrc_applied[cap] = [0.0, 0.0, 20.0, 0.0, 0.0, 0.0]
    w.step(250)
    assert w.data.xpos[cap][2] - z0 < 0.002 and not wine.task.released
    w.data.xfrc_applied[cap] = 0.0
    # clockwise (tightening) does not turn it
    _turn_cap(wine, -0.02, 300)
    assert wine.task.turn(w) < np.deg2rad(2.0)
    # turned anticlockwise to ~140 degrees: still held
    while wine.task.turn(w) < np.deg2rad(140.0):
        _turn_cap(wine, 0.01, 5)
    w.step(200)
    assert not wine.task.released
    # past 150 degrees the thread lets go and the cap can be lifted off
    while not wine.task.released:
        _turn_cap(wine, 0.01, 5)
    assert wine.task.turn(w) > np.deg2rad(150.0)
    w.data.xfrc_applied[cap] = [0.0, 0.0, 0.2, 0.0, 0.0, 0.0]
    w.step(250)
    w.data.xfrc_applied[cap] = 0.0
    ev = wine.evaluate()
    assert ev.predicates == {"unscrewed": True, "lifted": True} and ev.extras["lifted_m"] >= 0.016 and ev.success


def _press(env, force: float, steps: int = 400) -> None:
    w = env.world
    plate = w.model.body("obj/button/0").id
    w.data.xfrc_applied[plate] = [0.0, 0.0, -force, 0.0, 0.0, 0.0]
    w.step(steps)
    w.data.xfrc_applied[plate] = 0.0


def test_lamp_button_is_a_250_N_per_m_spring_and_lights_the_lamp_at_25_mm(lamp):
    w = lamp.world
    lamp.reset(0)
    task = lamp.task
    bulb = w.model.geom("obj/lamp/bulb").id
    off = w.model.geom_rgba[bulb].copy()
    k = w.model.jnt_stiffness[w.model.joint("obj/button/slide").id]
    assert k == 250.0
    assert task.press_depth(w) == pytest.approx(0.0, abs=5e-4)  # preloaded against its upper stop
    # 5 N: 5 / 250 = 20 mm less the 4 mm preload (and the 10 g plate's weight), 16 mm: the light stays off
    _press(lamp, 5.0)
    assert task.press_depth(w) == pytest.approx(0.016, abs=1.5e-3)
    assert not task.light_on and np.allclose(w.model.geom_rgba[bulb], off)
    assert not lamp.evaluate().success
    # 7.5 N: pressed beyond 25 mm: the bulb lights, and stays lit once the button springs back
    _press(lamp, 7.5)
    assert task.press_depth(w) >= 0.025 and task.light_on
    w.step(500)
    assert task.press_depth(w) < 1e-3
    assert lamp.evaluate().success and not np.allclose(w.model.geom_rgba[bulb], off)
    # a new episode switches it off again
    lamp.reset(1)
    assert not task.light_on and np.allclose(w.model.geom_rgba[bulb], off)


def test_jar_lid_is_free_graspable_and_counts_once_lifted_15_mm():
    env = TaskEnv("open_jar", WorldConfig(grasp_mode="attach"))
    try:
        instruction = env.reset(2)
        w = env.world
        assert env.task.color in instruction and "jar lid" in w.graspable
        jar = w.model.geom("obj/jar/body").id
        assert np.allclose(w.model.geom_rgba[jar][:3], COLORS[env.task.color])
        j = w.model.body("obj/jar lid/0").jntadr[0]
        assert w.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
        assert not env.evaluate().success
        w.data.qpos[w.model.jnt_qposadr[j] + 2] += 0.016
        assert env.evaluate().success
    finally:
        env.close()


@pytest.mark.parametrize("task, skill", [("close_box", "close_box"), ("open_box", "open_box"),
                                         ("open_jar", "open_jar"), ("open_wine", "open_wine"),
                                         ("lamp_on", "lamp_on")])
def test_the_rules_planner_takes_each_instruction_to_its_skill(task, skill):
    from hiwe.geometry.lifting import lift_scene
    from hiwe.perception.oracle import OraclePointer
    from hiwe.planning.rules import RulesPlanner

    env = TaskEnv(task, WorldConfig(cameras=("front",)))
    try:
        env.reset(0)
        obs = env.world.observe("")
        pointed = OraclePointer(env.task.relevant_objects).point(obs.cameras["front"], "")
        planner = RulesPlanner()
        scene0 = lift_scene(obs, pointed)
        for instruction in env.task.instructions:
            scene = replace(scene0, instruction=instruction.format(color="red"))
            text = planner.plan_text(scene)
            assert text.startswith(f"# rules planner: skill {skill}\n"), (instruction, text[:80])
            planner.plan(scene)  # parses and validates
    finally:
        env.close()


def test_linear_moves_may_touch_articulated_parts_but_not_static_ones():
    """CollisionChecker(ignore_movable=True) drops bodies under hinge / slide joints (a lid) as it drops free ones;
    the static box stays an obstacle."""
    from hiwe.geometry.rotations import gripper_rotation, pose
    from hiwe.motion.collision import CollisionChecker
    from hiwe.motion.ik import solve_ik

    env = TaskEnv("open_box", WorldConfig(cameras=("front",)))
    try:
        env.reset(0)
        w = env.world
        hinge, e, u0 = env.task.hinge_frame(w)
        down = gripper_rotation(np.array([0.0, 0.0, -1.0]), 0.0)
        in_lid = solve_ik(w.model, pose(down, hinge + 0.15 * u0 + [0.0, 0.0, 0.02]), w.q, rng=0, allow_flip=True)
        in_wall = solve_ik(w.model, pose(down, hinge + [0.0, 0.0, -0.03]), w.q, rng=0, allow_flip=True)
        strict, lenient = CollisionChecker(w), CollisionChecker(w, ignore_movable=True)
        assert any("box lid" in a + b for a, b, _ in strict.collisions(in_lid))
        assert lenient.is_valid(in_lid)
        assert not strict.is_valid(in_wall) and not lenient.is_valid(in_wall)
    finally:
        env.close()
