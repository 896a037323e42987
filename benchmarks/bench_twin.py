"""The paper's four real-cell tasks on the cell's MuJoCo twin, beside the paper's real-arm table.

    python benchmarks/bench_twin.py --groups 3 --episodes 10 --write BENCHMARKS.md

Runs ``hiwe real twin`` (each episode: the dry run of ``hiwe real run`` on the twin's camera frame, executed by the
twin, judged by the task's check; resumable in ``--output_dir``) with the pointer and planner given (default: the
PRIVILEGED oracle on the twin's masks and the scripted rules planner at the Piper's heights) and writes section
``real_twin`` of BENCHMARKS.md: success per task (mean +- std over the trial groups), failure stages, simulated and
wall time per episode.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.cli import main as hiwe  # noqa: E402
from hiwe.real.twin_eval import RESULTS_FILE, read_results, summarize, table  # noqa: E402
from hiwe.real.twin_tasks import TWIN_TASKS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--groups", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--pointer", default="oracle")
    ap.add_argument("--output_dir", default=None, help="results (resumable; default outputs/bench_twin/<section>)")
    ap.add_argument("--write", default="")
    ap.add_argument("--section", default="real_twin", help="the BENCHMARKS.md section written")
    ap.add_argument("--extra", nargs=argparse.REMAINDER, default=[],
                    help="more hiwe real twin options (an ablation: --extra --hgm False)")
    args = ap.parse_args()
    args.output_dir = args.output_dir or f"outputs/bench_twin/{args.section}"
    t0 = time.perf_counter()
    rc = hiwe(["real", "twin", "--groups", str(args.groups), "--episodes", str(args.episodes), "--output_dir",
               args.output_dir, "--pointer.backend", args.pointer, *args.extra])
    if rc != 0:
        raise SystemExit(rc)
    wall = time.perf_counter() - t0
    results = [r for r in read_results(Path(args.output_dir) / RESULTS_FILE) if r["task"] in TWIN_TASKS]
    summary = summarize(results, args.groups)
    label = json.loads((Path(args.output_dir) / "summary.json").read_text())["label"]  # what hiwe real twin ran
    sim = np.array([r.get("sim_s", np.nan) for r in results], dtype=float)
    ep_wall = np.array([r.get("wall_s", np.nan) for r in results], dtype=float)
    contacts = sum(1 for r in results if r.get("arm_contacts"))
    body = "\n".join([
        "## The real cell's four tasks on its MuJoCo twin (`benchmarks/bench_twin.py`, `hiwe real twin`)"
        + (f": {' '.join(args.extra)}" if args.extra else ""),
        "",
        f"Command: `python benchmarks/bench_twin.py --groups {args.groups} --episodes {args.episodes} --pointer "
        f"{args.pointer} --write BENCHMARKS.md"
        + (f" --section {args.section} --extra {' '.join(args.extra)}" if args.extra else "")
        + f"` (commit {git_rev()}). Machine: {machine()}.",
        f"{len(results)} episodes ({args.groups} trial groups x {args.episodes} episodes per task, seeds 1000 g + e, "
        "object poses drawn per seed). Each episode is `hiwe real run`'s dry run on the twin's 640 x 480 camera "
        "frame: pointer, lifting, the sensor-only world (the Piper's own model removes the arm from the depth cloud; "
        "the table plane; the obstacle points), the rules planner at the Piper's heights, HGM on the arm-free cloud "
        "(unless `--hgm False`), the Piper's IK and every command through the safety guard; the twin executes the "
        "command stream (a kinematic arm, a gripper that holds what both fingers touch, objects under MuJoCo "
        "physics) and the task's check judges the settled scene.",
        "",
        table(summary, label),
        "",
        f"Per episode: median {np.nanmedian(sim):.1f} simulated s, median {np.nanmedian(ep_wall):.1f} wall s; "
        f"whole run {wall / 60:.1f} min (resumed episodes not included). Episodes where an arm link (not a finger) "
        f"touched the scene: {contacts} of {len(results)} (recorded, not a failure; the path check keeps the links "
        "1 cm from the cloud the camera saw before the motion, not from objects moved since, nor the palm).",
    ])
    print(body)
    if args.write:
        write_section(args.write, args.section, body)


if __name__ == "__main__":
    main()
