"""Evaluation throughput: episodes per hour with 1 worker and with 2 workers, same matrix, in one run.

    python benchmarks/bench_eval.py --episodes 4 --seeds 2 --write BENCHMARKS.md

Each measurement is a whole ``run_eval`` into a fresh store (worker start-up and environment builds included), local
backend, default thread split (``threads_per_worker = cores // workers``). Runs alternate 1, 2, 1, 2, ... for
``--repeats`` rounds so that load from other processes falls on both; the CPU time that other processes used during
each run is measured from /proc/stat and reported beside it. A round in which other processes used more than 5% of
the machine during either run is marked contended; the headline is the median speedup of the uncontended rounds.
The runs' outcomes are compared (they must match: results depend on seeds only).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.eval.config import EvalConfig  # noqa: E402
from hiwe.eval.runner import run_eval  # noqa: E402
from hiwe.perception.config import PointerConfig  # noqa: E402


def _busy_cpu_s() -> float:
    """CPU seconds all processes spent busy since boot (/proc/stat, user + nice + system + irq + softirq + steal)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq, steal = (int(x) for x in fields[:8])
    return (user + nice + system + irq + softirq + steal) / os.sysconf("SC_CLK_TCK")


def _own_cpu_s() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def measure(workers: int, tasks: tuple[str, ...], seeds: int, episodes: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_eval_") as d:
        cfg = EvalConfig(tasks=tasks, seeds=seeds, episodes=episodes, workers=workers, output_dir=d, artefacts="none",
                         pointer=PointerConfig(backend="oracle"))
        load0, busy0, own0 = os.getloadavg()[0], _busy_cpu_s(), _own_cpu_s()
        t0 = time.perf_counter()
        run = run_eval(cfg, progress=False, log=lambda s: None)
        wall = time.perf_counter() - t0
        busy, own = _busy_cpu_s() - busy0, _own_cpu_s() - own0
    n = len(run.records)
    return {
        "workers": workers, "episodes": n, "wall_s": wall, "eph": n / wall * 3600,
        "success": sum(r["success"] for r in run.records), "load1": load0,
        "others_cpu_s": max(0.0, busy - own), "own_cpu_s": own,
        "outcomes": {r["key"]: (r["outcome"], r["failed_stage"], r["sim_time_s"]) for r in run.records},
        "episode_wall_median": sorted(r["wall_s"] for r in run.records)[n // 2],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="pick_and_lift,put_block,push_block")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=1, help="rounds of (1 worker, 2 workers)")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'eval_throughput')")
    a = ap.parse_args()
    tasks = tuple(a.tasks.split(","))
    rows = []
    for r in range(a.repeats):
        for w in (1, 2):
            m = measure(w, tasks, a.seeds, a.episodes)
            rows.append(m)
            print(f"round {r + 1}, {w} worker(s): {m['episodes']} episodes in {m['wall_s']:.1f} s = "
                  f"{m['eph']:.0f} episodes/h; success {m['success']}/{m['episodes']}; load1 before {m['load1']:.2f}; "
                  f"other processes' CPU during the run {m['others_cpu_s']:.1f} s", flush=True)
    one = [m for m in rows if m["workers"] == 1]
    two = [m for m in rows if m["workers"] == 2]
    same = all(m["outcomes"] == one[0]["outcomes"] for m in rows)
    cores = os.cpu_count() or 1
    for m in rows:  # contended: other processes used more than 5% of the machine during the run
        m["contended"] = m["others_cpu_s"] > 0.05 * m["wall_s"] * cores
    rounds = [(o, t) for o, t in zip(one, two)]
    clean = [t["eph"] / o["eph"] for o, t in rounds if not (o["contended"] or t["contended"])]
    eph1 = sum(m["episodes"] for m in one) / sum(m["wall_s"] for m in one) * 3600
    eph2 = sum(m["episodes"] for m in two) / sum(m["wall_s"] for m in two) * 3600
    all_rounds = eph2 / eph1
    headline = float(np.median(clean)) if clean else all_rounds
    print(f"all rounds: 1 worker {eph1:.0f} episodes/h, 2 workers {eph2:.0f} episodes/h = {all_rounds:.2f}x; "
          f"uncontended rounds: {len(clean)} of {len(rounds)}, speedups {[round(x, 2) for x in clean]}; "
          f"headline {headline:.2f}x (target >= 1.7x); outcomes identical across runs: {same}")
    if a.write:
        cmd = (f"python benchmarks/bench_eval.py --tasks {a.tasks} --seeds {a.seeds} --episodes {a.episodes} "
               f"--repeats {a.repeats} --write BENCHMARKS.md")
        lines = [
            "## Evaluation throughput (`benchmarks/bench_eval.py`)",
            "",
            f"Command: `{cmd}` (commit {git_rev()}).",
            f"Machine: {machine()}.",
            f"Matrix: {len(tasks)} tasks ({', '.join(tasks)}) x {a.seeds} seed groups x {a.episodes} episodes = "
            f"{one[0]['episodes']} episodes per run; pointer `oracle` (PRIVILEGED), planner `rules`; local backend "
            "(spawned worker processes), threads per worker = cores // workers; each run from a fresh store, worker "
            "start-up and environment builds included; runs alternate 1 and 2 workers.",
            "",
            "| round | workers | wall s | episodes/h | median episode wall s | success | load1 before | "
            "other processes' CPU s during the run |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for i, m in enumerate(rows):
            lines.append(f"| {i // 2 + 1} | {m['workers']} | {m['wall_s']:.1f} | {m['eph']:.0f} | "
                         f"{m['episode_wall_median']:.2f} | {m['success']}/{m['episodes']} | {m['load1']:.2f} | "
                         f"{m['others_cpu_s']:.1f}{' (contended)' if m['contended'] else ''} |")
        if clean:
            verdict = (f"**2 workers vs 1 on an otherwise idle machine: {headline:.2f}x** (median over the "
                       f"{len(clean)} uncontended round(s), {', '.join(f'{x:.2f}x' for x in clean)}; target >= 1.7x). ")
        else:
            verdict = (f"**Every round was contended** (other processes > 5% of the machine): {headline:.2f}x over "
                       "all rounds, which understates the idle-machine figure; rerun when the machine is idle. ")
        lines += [
            "",
            verdict + f"All rounds together: {eph2:.0f} vs {eph1:.0f} episodes per hour = {all_rounds:.2f}x. A round "
            "counts as contended when other processes used more than 5% of the machine's CPU during either of its "
            f"runs. Outcomes (per episode: outcome, failed stage, simulated time) identical in every run: {same}.",
        ]
        write_section(a.write, "eval_throughput", "\n".join(lines))
        print(f"wrote section eval_throughput of {a.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
