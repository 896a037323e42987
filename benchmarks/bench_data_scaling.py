"""The data-scaling study (``hiwe train data-scaling``), its table, slopes and plot written into BENCHMARKS.md.

    python benchmarks/bench_data_scaling.py --tasks pick_and_lift put_block push_block --sizes 5 10 20 \\
        --steps 500 --eval_episodes 10 --output_dir outputs/data_scaling --write BENCHMARKS.md

Runs (or resumes) the study with these options, then writes section ``data_scaling`` of BENCHMARKS.md: the success
table per source and size, the fitted slopes beside the paper's, the seeds, the wall time of each phase (summed
from the study's own records, so a resumed run reports the whole study), and what the issue asks of collection
and training: demonstrations per hour (failed attempts' time included), frames and store size per episode, the
size per episode of each export format (``--export_episodes`` episodes per source exported to a temporary
directory), and training steps per second. Copies the plot to ``docs/figures/data_scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.bc.study import DataScalingConfig, run_study  # noqa: E402
from hiwe.demos.collect import read_attempts, stored_episodes  # noqa: E402
from hiwe.demos.episode import Episode  # noqa: E402
from hiwe.demos.export import EXPORTERS  # noqa: E402

FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "data_scaling.png"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["pick_and_lift", "put_block", "push_block"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[5, 10, 20, 50])
    ap.add_argument("--sources", nargs="+", default=["hiwe", "reference"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--eval_episodes", type=int, default=20)
    ap.add_argument("--output_dir", default="outputs/data_scaling")
    ap.add_argument("--export_episodes", type=int, default=2)
    ap.add_argument("--write", default="")
    args = ap.parse_args()
    cfg = DataScalingConfig(tasks=tuple(args.tasks), sizes=tuple(args.sizes), sources=tuple(args.sources),
                            steps=args.steps, eval_episodes=args.eval_episodes, output_dir=args.output_dir,
                            progress=False)
    t0 = time.perf_counter()
    summary = run_study(cfg)
    wall = time.perf_counter() - t0
    out = Path(args.output_dir)
    md = (out / "scaling.md").read_text().strip()
    meta = summary["meta"]
    cmd = " ".join(["python benchmarks/bench_data_scaling.py", *sys.argv[1:]])
    last = cfg.eval_seed_start + cfg.eval_episodes - 1
    coll_rows, coll_s = [], 0.0
    for source in cfg.sources:
        root = out / "demos" / source
        for task in cfg.tasks:
            att = [a for a in read_attempts(root) if a["task"] == task and a.get("wall_s")]
            eps = stored_episodes(root, task)
            task_s = sum(a["wall_s"] for a in att)
            coll_s += task_s
            frames = np.mean([json.loads((d / "episode.json").read_text())["frames"] for d in eps])
            mb = np.mean([sum(f.stat().st_size for f in d.iterdir()) for d in eps]) / 2**20
            coll_rows.append(f"| {source} | {task} | {sum(a['success'] for a in att)} / {len(att)} | "
                             f"{sum(a['success'] for a in att) / task_s * 3600:.0f} | {frames:.0f} | {mb:.2f} |")
    fmt_rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for source in cfg.sources:
            dirs = stored_episodes(out / "demos" / source)[: args.export_episodes]
            cells = []
            for name in ("lerobot", "rlbench", "robomimic"):
                t0 = time.perf_counter()
                dest = Path(tmp) / source / name
                EXPORTERS.get(name)((Episode.load(d) for d in dirs), dest, suite="hiwe")
                size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file()) / len(dirs) / 2**20
                cells.append(f"{size:.2f} MB, {(time.perf_counter() - t0) / len(dirs):.1f} s")
            fmt_rows.append(f"| {source} | " + " | ".join(cells) + " |")
    train_rows, train_s = [], 0.0
    for key in meta["training"]:
        rep = json.loads((out / "policies" / key / "report.json").read_text())
        train_s += rep["wall_s"]
        train_rows.append(f"| {key} | {rep['train_demos']} | {rep['train_samples']} | {rep['steps']} | "
                          f"{rep['steps_per_s']:.2f} | {rep['loss_first']:.1f} -> {rep['loss_last']:.1f} |")
    eval_s = sum(json.loads(x)["wall_s"] for f in (out / "eval").glob("*.jsonl") for x in f.read_text().splitlines())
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
        md, "", "![data scaling](docs/figures/data_scaling.png)", "",
        f"Wall time of the study (from its records): collection {coll_s / 60:.1f} min, training {train_s / 60:.1f} "
        f"min, evaluation {eval_s / 60:.1f} min; this invocation {wall / 60:.1f} min (finished steps are not "
        "repeated).", "",
        f"Collection (`hiwe collect`, one process, 10 fps, 4 cameras at {cfg.image_size} x {cfg.image_size} RGB-D; "
        "the time of failed attempts included):", "",
        "| source | task | successes / attempts | demonstrations per hour | frames per episode | store MB / episode |",
        "|---|---|---|---|---|---|", *coll_rows, "",
        f"Export per episode ({args.export_episodes} episodes per source; size and time):", "",
        "| source | LeRobot v3 | RLBench layout | robomimic HDF5 |", "|---|---|---|---|", *fmt_rows, "",
        "Training (`hiwe train bc`, res 64, width 128, 4 layers; scene augmentation and view rendering included):", "",
        "| policy | demos / task | samples | steps | steps per second | loss first -> last (mean of last 20) |",
        "|---|---|---|---|---|---|", *train_rows])
    print(body)
    if args.write:
        FIGURE.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "scaling.png", FIGURE)
        write_section(args.write, "data_scaling", body)


if __name__ == "__main__":
    main()
