"""The paper's Table 1 in structure: all 14 tasks, 3 seed groups x N episodes, beside the paper's HiWE row.

    python benchmarks/bench_table1.py --episodes 10 --workers 2 --output outputs/table1 --ceiling --write BENCHMARKS.md

Runs (or, when OUTPUT/results.jsonl already holds them, resumes) ``hiwe eval --tasks all --seeds 3 --episodes N``
with the offline default — the lite pointer (trained here on the task scenes), the rules planner (scripted,
non-LLM), the sensor-only world — in MuJoCo re-creations of the tasks; with ``--ceiling`` also the same run with the
PRIVILEGED oracle pointer (ground-truth masks) into OUTPUT_oracle, as the row beside it; then writes the section
``table1`` of BENCHMARKS.md. The paper's
row is HiWE with a fine-tuned PointVLM and DeepSeek R1 in RLBench (CoppeliaSim): a different system in a
different simulator, shown for the layout, not as a like-for-like comparison.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.cli import main as hiwe_main  # noqa: E402
from hiwe.eval.store import latest_by_key, read_records, results_path  # noqa: E402
from hiwe.eval.summary import summarize  # noqa: E402

#: The paper's Table 1, row "HiWE (Ours)": task -> (mean, std) success in percent over 3 seeds.
PAPER_HIWE = {
    "put_block": (93.33, 4.16), "play_jenga": (82.00, 10.39), "open_jar": (84.00, 6.00),
    "close_box": (48.67, 12.06), "open_box": (34.67, 16.77), "pickup_cup": (88.67, 3.06),
    "push_block": (23.33, 10.07), "take_umbrella": (64.67, 15.01), "sort_mustard": (73.67, 15.50),
    "open_wine": (45.33, 11.02), "lamp_on": (72.67, 14.05), "put_knife": (60.00, 14.00),
    "pick_and_lift": (87.33, 10.26), "insert_block": (36.67, 5.03),
}
ORDER = list(PAPER_HIWE)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--output", default="outputs/table1")
    ap.add_argument("--report-only", action="store_true", help="summarise OUTPUT without running episodes")
    ap.add_argument("--ceiling", action="store_true", help="also run the PRIVILEGED oracle pointer (OUTPUT_oracle)")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'table1')")
    a = ap.parse_args()
    runs = [(a.output, [])] + ([(a.output + "_oracle", ["--pointer.backend", "oracle"])] if a.ceiling else [])
    walls = []
    for out, extra in runs:
        t0 = time.perf_counter()
        if not a.report_only:
            rc = hiwe_main(["eval", "--tasks", "all", "--seeds", str(a.seeds), "--episodes", str(a.episodes),
                            "--workers", str(a.workers), "--output_dir", out, *extra])
            if rc not in (0, 1):
                return rc
        walls.append(time.perf_counter() - t0)
    summaries = [summarize(list(latest_by_key(read_records(results_path(out))).values())) for out, _ in runs]
    s = summaries[0]
    (h, label), = s.variants[:1]
    ours = {t: s.cells[(h, t)] for t in s.tasks}
    missing = [t for t in ORDER if t not in ours]
    head = "| method | " + " | ".join(ORDER) + " | task average |"
    sep = "|---" * (len(ORDER) + 2) + "|"
    paper_avg = sum(m for m, _ in PAPER_HIWE.values()) / len(PAPER_HIWE)
    row_paper = ("| HiWE, paper (PointVLM + DeepSeek R1, RLBench) | "
                 + " | ".join(f"{m:.2f}±{sd:.2f}" for m, sd in PAPER_HIWE.values()) + f" | {paper_avg:.2f} |")
    def row(summary) -> str:
        (key, name), = summary.variants[:1]
        cells = {t: summary.cells[(key, t)] for t in summary.tasks}
        return (f"| this repo: {name.removeprefix('HiWE: ')}, MuJoCo | "
                + " | ".join(cells[t].text() if t in cells else "-" for t in ORDER)
                + f" | {summary.average[key].text()} |")

    row_ours = "\n".join(row(x) for x in summaries)
    low = min((ours[t].mean, t) for t in ours)
    n_ep = sum(c.n_episodes for c in ours.values())
    lines = [
        "## Table 1 layout: all 14 tasks (`benchmarks/bench_table1.py`)",
        "",
        f"Command: `python benchmarks/bench_table1.py --episodes {a.episodes} --workers {a.workers}"
        f"{' --ceiling' if a.ceiling else ''} --write BENCHMARKS.md` (runs `hiwe eval --tasks all --seeds {a.seeds} "
        f"--episodes {a.episodes}`{', and again with --pointer.backend oracle' if a.ceiling else ''}; "
        f"commit {git_rev()}). Machine: {machine()}.",
        f"{n_ep} episodes; success %, mean ± sample std over {a.seeds} seed groups (seed group s, episode e runs "
        "episode seed s*10000+e); friction grasps.",
        "",
        "The paper's row and ours are different systems: the paper's HiWE uses a fine-tuned PointVLM and DeepSeek "
        "R1 in RLBench (CoppeliaSim); this repo's default points with the lite pointer (a 0.6 M-parameter network "
        "trained here on generated scenes of these same tasks, so in-distribution, not zero-shot) and replaces the "
        "language model with a scripted rule-based planner, in our MuJoCo re-creations of the tasks (its world "
        "model is the one its row names); the oracle row, where present, points from PRIVILEGED ground-truth "
        "masks: the ceiling of the pointing stage. The paper's numbers are copied from its Table 1, not re-run.",
        "",
        head, sep, row_paper, row_ours, "",
        f"Lowest task: {low[1]} at {low[0]:.1f}%." + (f" Missing tasks: {missing}." if missing else ""),
        "",
        f"Failures by stage (episodes, {label.removeprefix('HiWE: ')}):",
        "",
        "| task | " + " | ".join(s.categories()) + " |",
        "|---" * (len(s.categories()) + 1) + "|",
    ]
    for t in ORDER:
        if t in ours:
            c = s.failures.get((h, t), {})
            lines.append(f"| {t} | " + " | ".join(str(c.get(k, 0)) for k in s.categories()) + " |")
    if not a.report_only:
        lines += ["", "Wall time: " + ", ".join(f"{out} {w / 60:.1f} min" for (out, _), w in zip(runs, walls)) + "."]
    body = "\n".join(lines)
    print(body)
    if a.write:
        write_section(a.write, "table1", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
