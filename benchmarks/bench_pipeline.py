"""Time each HiWE stage over N episodes (no video) and report success; optionally write BENCHMARKS.md.

    python benchmarks/bench_pipeline.py --episodes 20 --write BENCHMARKS.md

Episodes cycle through the tasks (pick_and_lift, put_block, push_block) with seeds 0, 1, 2, ...; pointer
``oracle`` (PRIVILEGED ground truth) and planner ``rules`` (scripted, non-LLM), the offline defaults.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.env import TaskEnv  # noqa: E402
from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig  # noqa: E402

TASKS = ("pick_and_lift", "put_block", "push_block")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'pipeline')")
    ap.add_argument("--json", help="also dump per-episode records here")
    a = ap.parse_args()
    tasks = a.tasks.split(",")
    envs = {t: TaskEnv(t) for t in tasks}
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="oracle")))  # the section's PRIVILEGED pointer
    records = []
    for i in range(a.episodes):
        task = tasks[i % len(tasks)]
        seed = i // len(tasks)
        t0 = time.perf_counter()
        res, _ = agent.run_episode(envs[task], seed)
        wall = time.perf_counter() - t0
        records.append({"task": task, "seed": seed, "success": res.success, "wall_s": wall,
                        "timings": res.timings_s, "sim_s": res.sim_time_s, "failed_stage": res.failed_stage,
                        "reason": res.failure_reason, "segments": res.info.get("segments", []),
                        "grasps": len(res.info.get("grasps") or [])})
        print(f"[{i + 1}/{a.episodes}] {task} seed {seed}: {'ok' if res.success else 'FAIL'} "
              f"{wall:.2f} s  {res.failure_reason[:100]}", flush=True)
    for e in envs.values():
        e.close()

    def med(xs):
        return float(np.median(xs)) if len(xs) else float("nan")

    walls = [r["wall_s"] for r in records]
    stage = {k: [r["timings"].get(k, 0.0) for r in records] for k in
             ("observe", "point", "lift", "plan", "grasp", "motion_plan", "motion_execute", "evaluate")}
    seg_plan = [s["plan_s"] for r in records for s in r["segments"] if "plan_s" in s]
    exec_wall = sum(s["exec_wall_s"] for r in records for s in r["segments"] if "exec_wall_s" in s)
    exec_sim = sum(s["exec_sim_s"] for r in records for s in r["segments"] if "exec_sim_s" in s)
    rt_factor = exec_sim / exec_wall if exec_wall else float("nan")
    grasp_eps = [r["timings"]["grasp"] for r in records if r["grasps"]]  # pushes have no grasp
    rows = [
        ("whole episode, no video (median wall)", med(walls), "<= 8 s"),
        ("observe 4 cameras (RGB + depth + segmentation)", med(stage["observe"]), "<= 0.5 s"),
        ("HGM: cloud fusion + grasp (per episode with a grasp)", med(grasp_eps), "<= 0.5 s"),
        ("motion planning per segment (IK + path)", med(seg_plan), "<= 0.2 s"),
    ]
    lines = [
        "## Pipeline stage timings (`benchmarks/bench_pipeline.py`)",
        "",
        f"Command: `python benchmarks/bench_pipeline.py --episodes {a.episodes} --write BENCHMARKS.md` "
        f"(commit {git_rev()}).",
        f"Machine: {machine()}.",
        "Pointer `oracle` (PRIVILEGED ground-truth masks), planner `rules` (scripted, non-LLM); "
        f"tasks {', '.join(tasks)} in turn, seeds 0..{(a.episodes - 1) // len(tasks)}; no video.",
        "",
        "| measure | median | target |",
        "|---|---|---|",
    ]
    lines += [f"| {n} | {v:.3f} s | {t} |" for n, v, t in rows]
    lines.append(f"| physics while executing, simulated / wall | {rt_factor:.1f}x real time | >= 5x |")
    lines += ["", "| stage | median s | p90 s |", "|---|---|---|"]
    for k, v in stage.items():
        lines.append(f"| {k} | {med(v):.3f} | {float(np.percentile(v, 90)):.3f} |")
    n_ok = sum(r["success"] for r in records)
    lines += ["", f"Success in these episodes: {n_ok}/{len(records)}."]
    for t in tasks:
        rs = [r for r in records if r["task"] == t]
        lines.append(f"- {t}: {sum(r['success'] for r in rs)}/{len(rs)}")
    body = "\n".join(lines)
    print(body)
    if a.json:
        Path(a.json).write_text(json.dumps(records, indent=1))
    if a.write:
        write_section(a.write, "pipeline", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
