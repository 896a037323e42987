"""Demonstration collection and keyframe-policy training on this CPU: demonstrations per hour, dataset size per
episode in each format, training steps per second.

    python benchmarks/bench_demos.py --tasks pick_and_lift put_block --episodes 3 --steps 30 --write BENCHMARKS.md

For each source (the agent with its offline default stages; the PRIVILEGED reference solutions) and task, collects
``--episodes`` demonstrations at 10 fps, 4 cameras at ``--image_size`` (``hiwe collect``, one process) and reports
demonstrations per hour of wall time (failed attempts included in the time), frames per episode, and the bytes per
episode of the store and of each format. Then trains the default keyframe policy (res 64, width 128, 4 layers)
for ``--steps`` steps of ``--batch`` and reports steps per second (batch rendering, augmentation, forward and
backward). Writes section ``demos`` of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.bc.train import TrainBCConfig, train_bc  # noqa: E402
from hiwe.demos.collect import CollectConfig, collect, stored_episodes  # noqa: E402
from hiwe.demos.export import export_store  # noqa: E402


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["pick_and_lift", "put_block"])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--image_size", type=int, default=128)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--write", default="")
    args = ap.parse_args()
    rows, train_rows = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for source in ("hiwe", "reference"):
            root = Path(tmp) / source
            for task in args.tasks:
                t0 = time.perf_counter()
                r = collect(CollectConfig(task=task, episodes=args.episodes, source=source, image_size=args.image_size,
                                          formats=(), output_dir=str(root), progress=False))
                wall = time.perf_counter() - t0
                eps = stored_episodes(root, task)
                frames = sum(int(json.loads((d / "episode.json").read_text())["frames"]) for d in eps)
                store = sum(_size(d) for d in eps) / max(len(eps), 1)
                rows.append({"source": source, "task": task, "demos": r["episodes"], "attempts": r["attempts"],
                             "per_hour": r["episodes"] / wall * 3600, "frames": frames / max(len(eps), 1),
                             "store_mb": store / 2**20})
            t0 = time.perf_counter()
            export_store(root, ("lerobot", "rlbench", "robomimic"))
            export_s = time.perf_counter() - t0
            n = len(stored_episodes(root))
            sizes = {f: _size(root / f) / n / 2**20 for f in ("lerobot", "rlbench", "robomimic")}
            rows.append({"source": source, "export": sizes, "export_s": export_s / n})
            rep = train_bc(TrainBCConfig(data=(str(root),), output_dir=str(Path(tmp) / f"bc_{source}"),
                                         steps=args.steps, batch=args.batch, progress=False, save_every=10_000,
                                         eval_every=10_000))
            train_rows.append((source, rep))
    cmd = " ".join(["python benchmarks/bench_demos.py", *sys.argv[1:]])
    lines = [f"Command: `{cmd}` (commit {git_rev()}). Machine: {machine()}.", "",
             f"Collection at 10 fps, 4 cameras at {args.image_size} x {args.image_size} (RGB + depth), one process; "
             "the time includes failed attempts. `hiwe` = the agent with the offline default stages (lite pointer, "
             "rules planner: scripted; sensor-only world); `reference` = the PRIVILEGED scripted solutions.", "",
             "| source | task | demonstrations / attempts | demonstrations per hour | frames per episode | store MB "
             "per episode |", "|---|---|---|---|---|---|"]
    for r in rows:
        if "task" in r:
            lines.append(f"| {r['source']} | {r['task']} | {r['demos']} / {r['attempts']} | {r['per_hour']:.0f} | "
                         f"{r['frames']:.0f} | {r['store_mb']:.2f} |")
    lines += ["", "Dataset size per episode (MB) and export time per episode (s):", "",
              "| source | LeRobot v3 | RLBench layout | robomimic HDF5 | export s / episode |", "|---|---|---|---|---|"]
    for r in rows:
        if "export" in r:
            e = r["export"]
            lines.append(f"| {r['source']} | {e['lerobot']:.2f} | {e['rlbench']:.2f} | {e['robomimic']:.2f} | "
                         f"{r['export_s']:.2f} |")
    lines += ["", f"Keyframe policy training (res 64, width 128, 4 layers, batch {args.batch}, {args.steps} steps; "
              "scene augmentation and view rendering included):", "",
              "| data | parameters | training samples | steps per second | loss first -> last |",
              "|---|---|---|---|---|"]
    for source, rep in train_rows:
        lines.append(f"| {source} demonstrations | {rep['parameters']:,} | {rep['train_samples']} | "
                     f"{rep['steps_per_s']:.2f} | {rep['loss_first']:.2f} -> {rep['loss_last']:.2f} |")
    body = "\n".join(lines)
    print(body)
    if args.write:
        write_section(args.write, "demos", "## Demonstrations and keyframe-policy training\n\n" + body)


if __name__ == "__main__":
    main()
