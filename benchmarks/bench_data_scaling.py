"""The data-scaling study (``hiwe train data-scaling``), its table, slopes and plot written into BENCHMARKS.md.

    python benchmarks/bench_data_scaling.py --tasks pick_and_lift put_block push_block --sizes 5 10 20 \\
        --steps 500 --eval_episodes 10 --output_dir outputs/data_scaling --write BENCHMARKS.md

Runs (or resumes) the study with these options, then writes section ``data_scaling`` of BENCHMARKS.md: the success
table per source and size, the fitted slopes beside the paper's, the seeds, the collection and training figures
and the wall time, and copies the plot to ``docs/figures/data_scaling.png``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.bc.study import DataScalingConfig, run_study  # noqa: E402

FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "data_scaling.png"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["pick_and_lift", "put_block", "push_block"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[5, 10, 20, 50])
    ap.add_argument("--sources", nargs="+", default=["hiwe", "reference"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--eval_episodes", type=int, default=20)
    ap.add_argument("--output_dir", default="outputs/data_scaling")
    ap.add_argument("--write", default="")
    args = ap.parse_args()
    cfg = DataScalingConfig(tasks=tuple(args.tasks), sizes=tuple(args.sizes), sources=tuple(args.sources),
                            steps=args.steps, eval_episodes=args.eval_episodes, output_dir=args.output_dir,
                            progress=False)
    t0 = time.perf_counter()
    summary = run_study(cfg)
    wall = time.perf_counter() - t0
    md = (Path(args.output_dir) / "scaling.md").read_text().strip()
    meta = summary["meta"]
    coll = "; ".join(f"{k}: {v['episodes']} from {v['attempts']} attempts" for k, v in meta["collection"].items())
    train = "; ".join(f"{k} {v['wall_s']:.0f} s ({v['train_samples']} samples)" for k, v in meta["training"].items()
                      if v.get("wall_s") is not None)
    cmd = " ".join(["python benchmarks/bench_data_scaling.py", *sys.argv[1:]])
    last = cfg.eval_seed_start + cfg.eval_episodes - 1
    body = "\n".join([
        "## Data scaling: a keyframe policy trained on N demonstrations per task", "",
        f"Command: `{cmd}` (runs `hiwe train data-scaling`; commit {git_rev()}). Machine: {machine()}.", "",
        f"One multi-task keyframe policy (`hiwe.bc`, CPU-sized RVT-2-like, this project's code) per source and size, "
        f"trained {cfg.steps} steps of batch {cfg.batch} on the first N demonstrations per task (seeds from 0, in "
        f"order), each evaluated on the same held-out seeds {cfg.eval_seed_start}..{last} "
        f"of every task ({cfg.eval_episodes} episodes per task, at most {cfg.max_keyframes} keyframes). Sources: "
        "`hiwe` = the agent's own successful rollouts (lite pointer, rules planner: scripted, sensor-only world); "
        "`reference` = the PRIVILEGED scripted solutions, standing in for RLBench's scripted demonstrations. The "
        "policy's motions are collision-checked against the simulator's scene (PRIVILEGED, as RLBench's planner "
        "is for RVT-2). Success % per task; the slope is a least-squares line of the task-average success (%) "
        "against N, beside the paper's (RVT-2 in RLBench: 0.543 for HiWE's, 0.156 for RLBench's).", "",
        md, "", f"Collection: {coll}.", f"Training: {train}.",
        f"Wall time of this run of the command: {wall / 60:.1f} min (steps already done by an earlier run are not "
        "repeated or counted).", "", "![data scaling](docs/figures/data_scaling.png)"])
    print(body)
    if args.write:
        FIGURE.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(Path(args.output_dir) / "scaling.png", FIGURE)
        write_section(args.write, "data_scaling", body)


if __name__ == "__main__":
    main()
