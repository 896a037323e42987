"""HiWE on robosuite's own tasks, judged by robosuite's own ``_check_success()``; optionally write BENCHMARKS.md.

    python benchmarks/bench_robosuite.py --episodes 50 --write BENCHMARKS.md
    python benchmarks/bench_robosuite.py --tasks Lift,Stack --episodes 50 --write BENCHMARKS.md

Pointer ``oracle`` (PRIVILEGED ground-truth masks), planner ``rules`` (scripted, non-LLM), seeds 0 .. N-1 per task.
Per-task results are kept as JSON in ``--results`` (default ``outputs/bench_robosuite``), so tasks can be run
separately (or in parallel processes) and the section is written from every task found there.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig
from hiwe.suites.robosuite_env import RobosuiteEnv  # noqa: E402
from hiwe.suites.robosuite_tasks import ROBOSUITE_TASKS  # noqa: E402
from hiwe.world.config import WorldModelConfig  # noqa: E402

TASKS = ("Lift", "Stack", "PickPlaceCan", "NutAssemblySquare", "Door")
#: Published robomimic results (Mandlekar et al., CoRL 2021, "What Matters in Learning from Offline Human
#: Demonstrations for Robot Manipulation"): BC-RNN trained on 200 proficient-human (PH) demonstrations, success rate
#: of the best checkpoint. A different method (learned from demonstrations) on the same robosuite tasks.
ROBOMIMIC_BC_RNN_PH = {
    "Lift": "~100%",
    "PickPlaceCan": "~100%",
    "NutAssemblySquare": "~84% (low-dim) / ~78% (image)",
}


def run_task(task: str, episodes: int, first_seed: int) -> dict:
    env = RobosuiteEnv(task)
    # robosuite's cell is not HiWE's: the PRIVILEGED simulator world (WorldModelConfig.check_suite)
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="oracle"), world=WorldModelConfig(backend="simulator")))
    records = []
    try:
        for seed in range(first_seed, first_seed + episodes):
            t0 = time.perf_counter()
            res, _ = agent.run_episode(env, seed)
            records.append({"seed": seed, "success": res.success, "failed_stage": res.failed_stage,
                            "reason": res.failure_reason[:300], "wall_s": round(time.perf_counter() - t0, 3),
                            "sim_s": round(res.sim_time_s, 3), "instruction": res.instruction})
            print(f"{task} seed {seed}: {'ok' if res.success else 'FAIL ' + (res.failed_stage or 'check')}"
                  f" ({records[-1]['wall_s']:.1f} s) {'' if res.success else res.failure_reason[:160]}", flush=True)
    finally:
        env.close()
    return {"task": task, "episodes": episodes, "first_seed": first_seed, "commit": git_rev(), "machine": machine(),
            "records": records}


def _why(records: list[dict]) -> str:
    fails = Counter((r["failed_stage"] or "task check") for r in records if not r["success"])
    return ", ".join(f"{k} {v}" for k, v in fails.most_common()) or "-"


def section(results: list[dict]) -> str:
    order = {t: i for i, t in enumerate(TASKS)}
    results = sorted(results, key=lambda r: order.get(r["task"], 99))
    commits = sorted({r["commit"] for r in results})
    lines = [
        "## HiWE on robosuite's own tasks (`benchmarks/bench_robosuite.py`)",
        "",
        "Command: `python benchmarks/bench_robosuite.py --episodes 50 --write BENCHMARKS.md` "
        f"(commit {', '.join(commits)}). Machine: {results[0]['machine']}.",
        "robosuite 1.5.2, Panda, default task options; success is robosuite's own `env._check_success()` only. "
        "Pointer `oracle` (PRIVILEGED ground-truth masks), planner `rules` (scripted, non-LLM), HGM grasps, IK + "
        "OMPL motion; the arm driven by the adapter's joint PD servos (`hiwe.suites.robosuite_env`). Seeds 0..N-1 "
        "per task; cameras front (agentview), side (sideview), wrist (eye-in-hand) at 256 x 256.",
        "",
        "| task | HiWE success (oracle, rules) | episodes | failures by stage | median wall s / episode | "
        "robomimic BC-RNN, 200 PH demos (different method) |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        rec = r["records"]
        n, k = len(rec), sum(x["success"] for x in rec)
        walls = sorted(x["wall_s"] for x in rec)
        med = walls[len(walls) // 2] if walls else float("nan")
        lines.append(f"| {r['task']} | {k}/{n} ({100 * k / max(n, 1):.0f}%) | {n} | {_why(rec)} | {med:.1f} | "
                     f"{ROBOMIMIC_BC_RNN_PH.get(r['task'], 'not reported')} |")
    lines += [
        "",
        "The robomimic column is **a different method on the same tasks**: behaviour cloning (BC-RNN) trained on "
        "200 proficient-human demonstrations per task, as published (Mandlekar et al., CoRL 2021), not re-run "
        "here; robomimic reports no Stack or Door results. HiWE's figures use privileged ground-truth pointing "
        "and a scripted planner, so they measure the lifting, grasping and motion stack on robosuite, not "
        "PointVLM or an LLM.",
    ]
    no_skill = [r["task"] for r in results if r["records"] and all(x["failed_stage"] == "plan" for x in r["records"])]
    if no_skill:
        lines.append(f"- {', '.join(no_skill)}: the rules planner has no skill for these instructions yet (a nut onto "
                     "a peg; a latched door pulled open along its arc), so every episode stops at the plan stage; "
                     "these are not failures of perception or motion.")
    for r in results:
        fails = [x for x in r["records"] if not x["success"]]
        if fails:
            reasons = Counter(x["reason"].split(":")[0] or "task check" for x in fails)
            lines.append(f"- {r['task']} failures: " + "; ".join(f"{k} x{v}" for k, v in reasons.most_common(4))
                         + f" (first: seed {fails[0]['seed']}: {fails[0]['reason'][:200]})")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--results", default="outputs/bench_robosuite", help="per-task JSON results directory")
    ap.add_argument("--report-only", action="store_true", help="only (re)write the section from --results")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'robosuite')")
    a = ap.parse_args()
    out = Path(a.results)
    out.mkdir(parents=True, exist_ok=True)
    if not a.report_only:
        for task in a.tasks.split(","):
            if task not in ROBOSUITE_TASKS:
                ap.error(f"unknown task {task!r}; valid: {', '.join(TASKS)}")
            res = run_task(task, a.episodes, a.first_seed)
            (out / f"{task}.json").write_text(json.dumps(res, indent=1))
    results = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    body = section(results)
    print(body)
    if a.write:
        write_section(a.write, "robosuite", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
