"""Speed of the motion stage: IK, collision checks, planning around a wall, linear moves, physics and execution.

    python benchmarks/bench_motion.py [--n-ik 100] [--n-plan 20] [--json out.json]

Scene: the table world with a 30 x 2 x 30 cm wall at x = 0.45 between two top-down TCP poses 10 cm above the
table at y = -0.2 and y = +0.2 (the straight joint segment between them is blocked, so RRTConnect plans).
Figures are medians over seeded repetitions on this machine; wall-clock, single thread.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

from _report import machine  # noqa: E402
from hiwe.errors import IKError  # noqa: E402
from hiwe.geometry.rotations import gripper_rotation, pose  # noqa: E402
from hiwe.motion.collision import CollisionChecker  # noqa: E402
from hiwe.motion.executor import execute_trajectory  # noqa: E402
from hiwe.motion.ik import fk, pose_error, solve_ik  # noqa: E402
from hiwe.motion.planner import plan_joint_path, plan_linear_path  # noqa: E402
from hiwe.sim.world import HOME_Q, World, WorldBuilder  # noqa: E402

POSE_A = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, -0.2, 0.10])
POSE_B = pose(gripper_rotation([0, 0, -1], 0.0), [0.45, 0.2, 0.10])


def wall_world() -> World:
    b = WorldBuilder()
    body = b.add_body("wall", pos=[0.45, 0.0, 0.15])
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.15, 0.01, 0.15], rgba=[0.5, 0.5, 0.8, 1])
    return b.build()


def bench_ik(world: World, n: int) -> dict:
    m = world.model
    lo, hi = world.joint_limits.T
    gen = np.random.default_rng(0)
    d = mujoco.MjData(m)
    times, ok = [], 0
    for _ in range(n):
        target = fk(m, gen.uniform(lo, hi), data=d)
        t = time.perf_counter()
        try:
            q = solve_ik(m, target, HOME_Q, data=d)
            dp, dr = pose_error(fk(m, q, data=d), target)
            ok += dp < 1e-3 and dr < 1.0
        except IKError:
            pass  # counted as a miss
        times.append(time.perf_counter() - t)
    # A typical pipeline call: a top-down pose over the table from HOME, with the 180-degree flip.
    t_td = []
    for x, y in gen.uniform([0.3, -0.3], [0.65, 0.3], size=(20, 2)):
        target = pose(gripper_rotation([0, 0, -1], float(gen.uniform(-90, 90))), [x, y, 0.05])
        t = time.perf_counter()
        solve_ik(m, target, HOME_Q, data=d, allow_flip=True)
        t_td.append(time.perf_counter() - t)
    return {
        "ik_random_median_ms": 1e3 * float(np.median(times)),
        "ik_random_p90_ms": 1e3 * float(np.percentile(times, 90)),
        "ik_random_success": ok / n,
        "ik_topdown_flip_median_ms": 1e3 * float(np.median(t_td)),
    }


def bench_checks(world: World) -> dict:
    c = CollisionChecker(world)
    lo, hi = world.joint_limits.T
    gen = np.random.default_rng(0)
    out = {}
    q_a = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    for name, qs in (("uniform", gen.uniform(lo, hi, size=(20000, 7))),
                     ("near_task", q_a + gen.normal(0.0, 0.3, size=(20000, 7)))):
        t = time.perf_counter()
        valid = sum(c.is_valid(q) for q in qs)
        out[f"checks_per_s_{name}"] = len(qs) / (time.perf_counter() - t)
        out[f"valid_fraction_{name}"] = valid / len(qs)
    return out


def bench_plan(world: World, n: int) -> dict:
    c = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=c.is_valid)
    out = {}
    for simplify in ("rope", "max"):
        times, checks, lengths = [], [], []
        for seed in range(n):
            n0 = c.n_checks
            t = time.perf_counter()
            traj = plan_joint_path(c, qa, qb, seed=seed, simplify=simplify)
            times.append(time.perf_counter() - t)
            assert traj.planner == "rrtconnect"
            checks.append(c.n_checks - n0)
            lengths.append(float(np.sum(np.linalg.norm(np.diff(traj.q, axis=0), axis=1))))
        out[f"plan_wall_{simplify}_median_ms"] = 1e3 * float(np.median(times))
        out[f"plan_wall_{simplify}_p90_ms"] = 1e3 * float(np.percentile(times, 90))
        out[f"plan_wall_{simplify}_median_checks"] = float(np.median(checks))
        out[f"plan_wall_{simplify}_median_length_rad"] = float(np.median(lengths))
    t = time.perf_counter()
    traj = plan_joint_path(c, HOME_Q, qa)
    out["plan_straight_ms"] = 1e3 * (time.perf_counter() - t)
    assert traj.planner == "linear-joint"
    q_hi = solve_ik(world.model, pose(POSE_A[:3, :3], POSE_A[:3, 3] + [0, 0, 0.1]), qa)
    t = time.perf_counter()
    traj = plan_linear_path(world.model, c, q_hi, POSE_A)
    out["plan_linear_10cm_ms"] = 1e3 * (time.perf_counter() - t)
    return out


def bench_physics(world: World) -> dict:
    world.reset_robot(HOME_Q)
    t = time.perf_counter()
    world.step(5000)
    raw = 5000 / (time.perf_counter() - t)
    c = CollisionChecker(world)
    qa = solve_ik(world.model, POSE_A, HOME_Q, is_valid=c.is_valid)
    qb = solve_ik(world.model, POSE_B, HOME_Q, is_valid=c.is_valid)
    world.reset_robot(qa)
    traj = plan_joint_path(CollisionChecker(world), qa, qb, seed=0)
    t = time.perf_counter()
    sim = execute_trajectory(world, traj)
    wall = time.perf_counter() - t
    return {
        "physics_steps_per_s": raw,
        "physics_x_realtime": raw * world.model.opt.timestep,
        "execute_wall_rrt_sim_s": sim,
        "execute_x_realtime": sim / wall,
        "execute_final_error_rad": float(np.max(np.abs(world.q - qb))),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-ik", type=int, default=100)
    ap.add_argument("--n-plan", type=int, default=20)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    world = wall_world()
    res: dict = {"machine": machine()}
    res.update(bench_ik(world, a.n_ik))
    res.update(bench_checks(world))
    res.update(bench_plan(world, a.n_plan))
    res.update(bench_physics(world))
    print(f"# motion benchmark: {res['machine']}")
    for k, v in res.items():
        if k != "machine":
            print(f"{k:40s} {v:12.4g}" if isinstance(v, float) else f"{k:40s} {v}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
