"""Point-accuracy benchmark figures: the PRIVILEGED oracle's ceiling and a chance floor on the generated referring
set (held-out test split), its generation speed, and the ``qwen`` backend's per-sample cost on a tiny random model.

    MUJOCO_GL=egl .venv/bin/python benchmarks/bench_point_eval.py [--scenes 20] [--runs 3] [--write BENCHMARKS.md]

- Oracle: as ``hiwe point-eval --pointer.backend oracle`` (told each sample's target; points from its
  ground-truth mask).
- Chance floor: 5 points drawn uniformly over the image (seeded); its score is about the mean target-mask area.
- Tiny Qwen2.5-VL (random weights, 19.6 M parameters, the real offline Qwen tokenizer): the whole ``qwen`` code
  path (PIL preprocessing, generate, parse) on the CPU. Its answers are gibberish, so it scores 0 with every
  answer a PointParseError: a latency and plumbing figure, not a model's accuracy.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.perception.benchmark import ChancePointer, format_table, run_benchmark, summarize  # noqa: E402
from hiwe.perception.cli import ORACLE_COLUMN  # noqa: E402
from hiwe.perception.refer import generate  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20, help="scenes per task per run")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--tasks", default="", help="comma list of tasks (default: every registered task)")
    ap.add_argument("--qwen-samples", type=int, default=30, help="samples for the tiny-Qwen latency figure")
    ap.add_argument("--write", help="write the figures into this BENCHMARKS.md")
    args = ap.parse_args()

    # 1. The oracle ceiling and the chance floor, scored on the same generated samples in one pass.
    from hiwe.perception import POINTERS
    from hiwe.tasks import TASKS

    oracles: dict = {}

    def oracle_for(s):  # PRIVILEGED, as in hiwe point-eval: told the target, points from its mask
        if s.target not in oracles:
            oracles[s.target] = POINTERS.make("oracle", (s.target,), n_points=5)
        return oracles[s.target]

    tasks = [t for t in args.tasks.split(",") if t] or TASKS.names()
    chance = ChancePointer()
    t0 = time.perf_counter()
    scores = run_benchmark({ORACLE_COLUMN: oracle_for, "chance": lambda s: chance},
                           lambda r: generate(tasks, "test", r, args.scenes), runs=args.runs)
    t_pass = time.perf_counter() - t0
    n_samples = sum(len(run) for run in scores[ORACLE_COLUMN])
    n_scenes = args.scenes * len(tasks) * args.runs
    sums = {ORACLE_COLUMN: summarize(scores[ORACLE_COLUMN]),
            "random points (chance floor)": summarize(scores["chance"])}
    table = format_table(sums)
    print(table)

    # 3. The qwen backend on a tiny random Qwen2.5-VL, CPU.
    qwen_line = "not measured (vlm extra not installed)"
    try:
        from hiwe.perception.tiny import save_tiny_qwen

        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            ptr = POINTERS.make("qwen", str(save_tiny_qwen("qwen2_5_vl", Path(d) / "tiny")), max_new_tokens=32,
                                device="cpu")
            t_load = time.perf_counter() - t0
            import itertools

            q = run_benchmark({"qwen": lambda s: ptr},
                              lambda r: itertools.islice(generate(["put_block"], "test", r, args.scenes),
                                                         args.qwen_samples), runs=1)["qwen"][0]
        secs = np.array([s.seconds for s in q])
        import torch

        p90 = np.percentile(secs, 90) * 1000
        qwen_line = (f"{np.median(secs) * 1000:.0f} ms median per sample (p90 {p90:.0f} ms) over {len(q)} samples, "
                     f"32 new tokens, torch {torch.__version__} on {torch.get_num_threads()} threads; "
                     f"{sum(s.error is not None for s in q)}/{len(q)} answers unparseable (random weights), "
                     f"accuracy {100 * np.mean([s.accuracy for s in q]):.1f}%; build + load {t_load:.1f} s")
    except ImportError as e:
        qwen_line = f"not measured ({e})"
    print("tiny qwen2.5-vl:", qwen_line)

    if args.write:
        body = "\n".join([
            "## Point accuracy (`benchmarks/bench_point_eval.py`, `hiwe point-eval`)",
            "",
            f"Command: `python benchmarks/bench_point_eval.py --scenes {args.scenes} --runs {args.runs}"
            f"{' --tasks ' + args.tasks if args.tasks else ''} --write BENCHMARKS.md` (commit {git_rev()}). "
            f"Machine: {machine()}.",
            f"Equivalent CLI for the oracle: `hiwe point-eval --pointer.backend oracle --scenes {args.scenes} --runs "
            f"{args.runs}{' --tasks ' + args.tasks.replace(',', ' ') if args.tasks else ''}`.",
            "",
            "Metric: % of predicted points inside the target mask (points outside the image and failed answers "
            f"are misses), mean ± sample std over {args.runs} runs; each run has its own scenes. Data: the "
            f"generated referring set, held-out test split (unseen seeds and phrasings), front camera 256 x 256, "
            f"tasks {', '.join(tasks)}, {args.scenes} scenes per task per run.",
            "",
            table,
            "",
            f"- {n_samples} samples from {n_scenes} scenes ({args.runs} runs) generated and scored in {t_pass:.0f} s "
            f"({n_samples / t_pass:.0f} samples/s: reset, one render with segmentation, expressions; the oracle "
            f"takes {sums[ORACLE_COLUMN]['all'].seconds_per_sample * 1000:.1f} ms per sample).",
            "- The oracle is PRIVILEGED (ground-truth masks): the ceiling of the metric on this set, not a "
            "perception result. The chance floor (5 uniform random points) is about the mean mask area fraction.",
            f"- `qwen` backend, tiny random Qwen2.5-VL (code path only, not a model): {qwen_line}.",
            "- No real VLM weights can be downloaded on this machine: PointVLM / Qwen-VL / GPT-4o figures are for "
            "users who have them (`hiwe point-eval --pointer.backend qwen --pointer.qwen.model DIR`, "
            "`--pointer.backend openai --pointer.openai.model NAME --pointer.openai.base_url URL`; "
            "`--dataset roborefit|where2place --path DIR` for the public sets).",
            f"- Python {platform.python_version()}.",
        ])
        write_section(args.write, "point_eval", body)
        print(f"wrote {args.write}")


if __name__ == "__main__":
    main()
