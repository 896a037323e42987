"""Task solvability and pipeline success per task: PRIVILEGED reference solutions in both grasp modes, then HiWE.

    python benchmarks/bench_tasks.py --tasks close_box,open_box,open_jar,open_wine,lamp_on --seeds 20 \\
        --pipeline-seeds 10 --write BENCHMARKS.md --key tasks_articulated

For every task: the task's scripted reference solution (privileged state, the agent's motion stack) on seeds
0..N-1 in each grasp mode (``friction``: physical grasps; ``attach``: RLBench's weld-on-close), and the HiWE pipeline
with its offline defaults (pointer ``oracle``, PRIVILEGED ground-truth masks; planner ``rules``, scripted, non-LLM;
HGM for ``grasp=`` waypoints) on seeds 0..M-1 in each pipeline grasp mode. Prints a table, optionally writes it as a
marked section of BENCHMARKS.md (``--key`` names the section, so that several task groups can keep their own) and
the per-episode records as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.env import TaskEnv  # noqa: E402
from hiwe.pipeline import AgentConfig, HiWEAgent, PointerConfig  # noqa: E402
from hiwe.sim.world import WorldConfig  # noqa: E402
from hiwe.tasks.reference import run_reference  # noqa: E402

DEFAULT_TASKS = ("close_box", "open_box", "open_jar", "open_wine", "lamp_on")


def _run_reference(task: str, mode: str, seeds: int, log) -> list[dict]:
    env = TaskEnv(task, WorldConfig(grasp_mode=mode))
    out = []
    try:
        for s in range(seeds):
            r = run_reference(env, s)
            r.pop("plan", None)
            out.append({"kind": "reference", **r})
            log(f"  reference {task} {mode} seed {s}: {'ok' if r['success'] else 'FAIL ' + r['reason'][:120]}")
    finally:
        env.close()
    return out


def _run_pipeline(task: str, mode: str, seeds: int, log) -> list[dict]:
    env = TaskEnv(task, WorldConfig(grasp_mode=mode))
    agent = HiWEAgent(AgentConfig(pointer=PointerConfig(backend="oracle")))  # the section's PRIVILEGED pointer
    out = []
    try:
        for s in range(seeds):
            t0 = time.perf_counter()
            res, _ = agent.run_episode(env, s)
            out.append({"kind": "pipeline", "task": task, "seed": s, "grasp_mode": mode, "success": res.success,
                        "failed_stage": res.failed_stage, "reason": res.failure_reason,
                        "wall_s": time.perf_counter() - t0, "sim_s": res.sim_time_s})
            log(f"  pipeline {task} {mode} seed {s}: {'ok' if res.success else 'FAIL ' + res.failure_reason[:120]}")
    finally:
        env.close()
    return out


def _rate(records: list[dict]) -> str:
    if not records:
        return "-"
    k = sum(bool(r["success"]) for r in records)
    return f"{k}/{len(records)} ({100.0 * k / len(records):.0f}%)"


def _failures(records: list[dict], limit: int = 2) -> str:
    bad = [r for r in records if not r["success"]]
    return "; ".join(f"seed {r['seed']} {r.get('grasp_mode', '')}: {r['reason'][:90]}" for r in bad[:limit])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default=",".join(DEFAULT_TASKS), help="comma list of registered task names")
    ap.add_argument("--seeds", type=int, default=20, help="reference-solution seeds per grasp mode")
    ap.add_argument("--modes", default="friction,attach", help="grasp modes of the reference runs")
    ap.add_argument("--pipeline-seeds", type=int, default=10, help="pipeline seeds per pipeline mode (0: skip)")
    ap.add_argument("--pipeline-modes", default="friction", help="grasp modes of the pipeline runs")
    ap.add_argument("--write", help="BENCHMARKS.md to update")
    ap.add_argument("--key", default="tasks_articulated", help="section key in BENCHMARKS.md")
    ap.add_argument("--title", default="Articulated tasks", help="section title")
    ap.add_argument("--json", help="also dump per-episode records here")
    ap.add_argument("-q", "--quiet", action="store_true", help="no per-episode lines")
    a = ap.parse_args()
    tasks = [t for t in a.tasks.split(",") if t]
    modes = [m for m in a.modes.split(",") if m]
    pmodes = [m for m in a.pipeline_modes.split(",") if m] if a.pipeline_seeds > 0 else []

    def log(msg: str) -> None:
        if not a.quiet:
            print(msg, flush=True)

    t_start = time.perf_counter()
    records: list[dict] = []
    rows = []
    for task in tasks:
        t0 = time.perf_counter()
        ref = {m: _run_reference(task, m, a.seeds, log) for m in modes}
        pipe = {m: _run_pipeline(task, m, a.pipeline_seeds, log) for m in pmodes}
        for rs in list(ref.values()) + list(pipe.values()):
            records += rs
        fails = _failures([r for rs in list(ref.values()) + list(pipe.values()) for r in rs])
        rows.append([task] + [_rate(ref[m]) for m in modes] + [_rate(pipe[m]) for m in pmodes]
                    + [f"{time.perf_counter() - t0:.0f}", fails or "-"])
        print(" | ".join(rows[-1][:-1]), flush=True)
    head = (["task"] + [f"reference, {m} ({a.seeds} seeds)" for m in modes]
            + [f"pipeline, {m} ({a.pipeline_seeds} seeds)" for m in pmodes] + ["wall s", "failures (first two)"])
    table = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]
    print("\n".join(table))
    cmd = (f"python benchmarks/bench_tasks.py --tasks {','.join(tasks)} --seeds {a.seeds} --modes {','.join(modes)} "
           f"--pipeline-seeds {a.pipeline_seeds} --pipeline-modes {a.pipeline_modes}")
    if a.write:
        cmd += f" --write {Path(a.write).name} --key {a.key}"
        if a.title != "Articulated tasks":
            cmd += f' --title "{a.title}"'
        body = "\n".join([
            f"## {a.title}: reference solutions and the pipeline (`benchmarks/bench_tasks.py`)",
            "",
            f"Command: `{cmd}` (commit {git_rev()}); {time.perf_counter() - t_start:.0f} s in all.",
            f"Machine: {machine()}.",
            "Reference = the task's PRIVILEGED scripted solution (true state) through the agent's motion stack; "
            "pipeline = HiWE with pointer `oracle` (PRIVILEGED ground-truth masks), planner `rules` (scripted, "
            "non-LLM) and HGM. Seeds 0..N-1; grasp mode `friction` = physical grasps, `attach` = RLBench's "
            "weld-on-close for graspable objects.",
            "",
            *table,
        ])
        write_section(a.write, a.key, body)
    if a.json:
        Path(a.json).write_text(json.dumps(records, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
