"""Issue 11's table: the 14 tasks with the PRIVILEGED simulator world, the sensor-only world and the sensor world
under each simulated sensor fault, in the paper's Table 1 layout; plus the world model's cost per observation.

    python benchmarks/bench_world.py --seeds 3 --episodes 10 --workers 2 --write BENCHMARKS.md
    python benchmarks/bench_world.py --variants "sensor-only world" --seeds 3 --episodes 10   # one row

Runs (or resumes) ``hiwe eval --preset world`` with the offline default pointer ``oracle`` (PRIVILEGED ground
truth) and planner ``rules`` (scripted, non-LLM), then writes the section ``world`` of BENCHMARKS.md: a row per
variant (mean ± sample std over seed groups), each fault's change per task against the sensor-only row, the
failure stages, and the world-model build time measured on this machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.cli import main as hiwe_main  # noqa: E402
from hiwe.eval.store import latest_by_key, read_records, results_path  # noqa: E402
from hiwe.eval.summary import summarize  # noqa: E402

SENSOR_ROW = "sensor-only world"


def build_times(n: int = 5) -> dict[str, float]:
    """Median seconds per observation of 4 x 256^2 frames over ``n`` task scenes, after one warm-up: ``observe``
    (the simulator renders the frames), ``build`` (the sensor world model alone: self-filter render, fusion, plane
    fit, segmentation), ``describe`` (everything the sensor world does with an observation: depth check, extrinsic
    check, lifting, the world model, the collision grid) on exact frames, and ``describe_faulty`` on frames with
    depth noise k = 0.003 and a 5 mm / 0.5 deg calibration error (denoising and pose refinement then work)."""
    import numpy as np

    from hiwe.env import TaskEnv
    from hiwe.outcome import EpisodeArtefacts
    from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig
    from hiwe.sim.sensors import SensorConfig
    from hiwe.world.stage import without_segmentation

    times: dict[str, list[float]] = {"observe": [], "build": [], "describe": [], "describe_faulty": []}
    oracle = PointerConfig(backend="oracle")  # every row of the section points with the PRIVILEGED oracle
    clean = HiWEAgent(AgentConfig(pointer=oracle))
    faulty = HiWEAgent(AgentConfig(pointer=oracle, sensors=SensorConfig(depth_noise_k=0.003, extrinsic_mm=5.0,
                                                                        extrinsic_deg=0.5)))
    for k, task in enumerate(["put_block", "play_jenga", "put_knife", "sort_mustard", "take_umbrella"][:n]):
        env = TaskEnv(task)
        ins = env.reset(k)
        t = time.perf_counter()
        env.world.observe(ins)
        times["observe"].append(time.perf_counter() - t)
        for key, agent in (("describe", clean), ("describe_faulty", faulty)):
            obs, _ = agent.world_stage.observe(env.world, ins, k)
            views = agent._point_views(agent._make_pointer(env), obs, ins, EpisodeArtefacts())
            agent.world_stage.describe(env.world, obs, views, obstacles=True, seed=k)  # warm-up (GL, renderer)
            t = time.perf_counter()
            scene, _, _ = agent.world_stage.describe(env.world, obs, views, obstacles=True, seed=k)
            times[key].append(time.perf_counter() - t)
            if key == "describe":
                model, sensed = agent.world_stage._model, without_segmentation(obs)
                seeds = {o.name: o.points for o in scene.objects}
                t = time.perf_counter()
                model.build(sensed, seeds, np.random.default_rng(0))
                times["build"].append(time.perf_counter() - t)
        env.close()
    return {key: statistics.median(v) for key, v in times.items()}


def check_rates(n: int = 2000, seed: int = 0) -> tuple[float, float, int]:
    """Collision checks per second (``is_valid`` of one arm configuration) against the perceived world of a Put_block
    scene and against the PRIVILEGED MuJoCo copy of the same scene, on the same ``n`` random configurations within
    the joint limits (single thread, after a warm-up); and how many of them the two checkers agree on."""
    import numpy as np

    from hiwe.env import TaskEnv
    from hiwe.motion.plan_executor import SimulatorScene
    from hiwe.outcome import EpisodeArtefacts
    from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig

    env = TaskEnv("put_block")
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="oracle")))
    ins = env.reset(seed)
    obs, _ = agent.world_stage.observe(env.world, ins, seed)
    views = agent._point_views(agent._make_pointer(env), obs, ins, EpisodeArtefacts())
    _, _, motion = agent.world_stage.describe(env.world, obs, views, obstacles=True, seed=seed)
    m = env.world.model
    lo, hi = (np.array([m.jnt_range[m.actuator_trnid[a, 0]][i] for a in env.world.arm_act]) for i in (0, 1))
    qs = np.random.default_rng(seed).uniform(lo, hi, size=(n, 7))
    rates, verdicts = [], []
    for checker in (motion.checker(env.world, linear=False), SimulatorScene().checker(env.world, linear=False)):
        for q in qs[:50]:
            checker.is_valid(q)
        t = time.perf_counter()
        verdicts.append([checker.is_valid(q) for q in qs])
        rates.append(n / (time.perf_counter() - t))
    env.close()
    return rates[0], rates[1], int(sum(a == b for a, b in zip(*verdicts)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--variants", nargs="*", help="rows of the preset to run (default: all)")
    ap.add_argument("--output", default="outputs/world")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'world')")
    ap.add_argument("--report-only", action="store_true", help="summarise OUTPUT without running episodes")
    a = ap.parse_args()
    t0 = time.perf_counter()
    cmd = ["eval", "--preset", "world", "--pointer.backend", "oracle", "--seeds", str(a.seeds), "--episodes",
           str(a.episodes), "--workers",
           str(a.workers), "--output_dir", a.output, "--artefacts", "none"]
    if a.variants:
        cmd += ["--variants", *a.variants]
    if not a.report_only:
        rc = hiwe_main(cmd)
        if rc not in (0, 1):
            return rc
    wall = time.perf_counter() - t0
    s = summarize(list(latest_by_key(read_records(results_path(a.output))).values()))
    tasks = sorted(s.tasks)
    by_label = {label: h for h, label in s.variants}
    lines = [
        "## The world model: simulator (PRIVILEGED) vs sensor-only, and sensor faults (`benchmarks/bench_world.py`)",
        "",
        f"Command: `python benchmarks/bench_world.py --seeds {a.seeds} --episodes {a.episodes} --workers {a.workers}"
        + (f" --variants {' '.join(repr(v) for v in a.variants)}" if a.variants else "")
        + f" --write BENCHMARKS.md` (runs `hiwe eval --preset world`; commit {git_rev()}). Machine: {machine()}.",
        "Pointer `oracle` (PRIVILEGED ground-truth masks) and planner `rules` (scripted) in every row; the rows differ "
        "only in where obstacles, the robot-free cloud and the collision world come from (`--world.backend`) and in "
        "the simulated sensor faults (`--sensors.*`). Success %, mean ± sample std over seed groups; friction grasps.",
        "",
        "| world | " + " | ".join(tasks) + " | task average | episodes |",
        "|---" * (len(tasks) + 3) + "|",
    ]
    for h, label in s.variants:
        cells = [s.cells[(h, t)].text() if (h, t) in s.cells else "-" for t in tasks]
        n = sum(s.cells[(h, t)].n_episodes for t in tasks if (h, t) in s.cells)
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {s.average[h].text()} | {n} |")
    if SENSOR_ROW in by_label:
        ref = by_label[SENSOR_ROW]
        lines += ["", "Change against the sensor-only row, percentage points per task:", "",
                  "| fault | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
        for h, label in s.variants:
            if label.startswith("sensor: "):
                d = [f"{s.cells[(h, t)].mean - s.cells[(ref, t)].mean:+.1f}" if (h, t) in s.cells and (ref, t)
                     in s.cells else "-" for t in tasks]
                lines.append(f"| {label[len('sensor: '):]} | " + " | ".join(d) + " |")
    lines += ["", "Failures by stage (episodes, all tasks):", "", "| world | " + " | ".join(s.categories()) + " |",
              "|---" * (len(s.categories()) + 1) + "|"]
    for h, label in s.variants:
        tot = {k: sum(s.failures.get((h, t), {}).get(k, 0) for t in tasks) for k in s.categories()}
        lines.append(f"| {label} | " + " | ".join(str(tot[k]) for k in s.categories()) + " |")
    bt = build_times()
    lines += ["", "Per observation of 4 x 256^2 frames (median of 5 task scenes after a warm-up): world-model build "
              f"(self-filter render, fusion, plane fit, segmentation) {bt['build']:.3f} s (goal <= 0.3 s); everything "
              f"the sensor world does with an observation (depth-noise and calibration checks, lifting, the world "
              f"model, the collision grid) {bt['describe']:.3f} s on exact frames and {bt['describe_faulty']:.3f} s "
              f"on frames with depth noise k = 0.003 and a 5 mm / 0.5 deg calibration error (denoised, poses "
              f"refined); the simulator's observation itself {bt['observe']:.3f} s."]
    perceived, mujoco_rate, agree = check_rates()
    lines += [f"Collision checks per second (one arm configuration, in one process; 2,000 random configurations "
              f"within the joint limits in a Put_block scene): perceived world {perceived:,.0f}/s, PRIVILEGED MuJoCo "
              f"copy of the true scene {mujoco_rate:,.0f}/s (ratio {perceived / mujoco_rate:.2f}, one run); "
              f"the two agree on {agree} of 2,000 configurations."]
    records = list(latest_by_key(read_records(results_path(a.output))).values())
    walls = {}
    for r in records:
        walls.setdefault(r["config_hash"], []).append(float(r["wall_s"]))
    lines += ["", "Episode wall time (s; median, 90th percentile) per row, 2 workers sharing 2 cores:", "",
              "| world | median | p90 |", "|---|---|---|"]
    for h, label in s.variants:
        w = sorted(walls.get(h, []))
        if w:
            lines.append(f"| {label} | {statistics.median(w):.2f} | {w[int(0.9 * (len(w) - 1))]:.2f} |")
    if not a.report_only:
        lines.append(f"Wall time of the runs: {wall / 60:.1f} min.")
    body = "\n".join(lines)
    print(body)
    if a.write:
        write_section(a.write, "world", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
