"""Leave-one-task-out for the lite pointer: the honest zero-shot figure.

    python benchmarks/bench_lite_loto.py --data outputs/pointing_data --tasks lamp_on,open_jar,put_knife \\
        --steps 2000 --write BENCHMARKS.md

For each task T: ``hiwe train pointer --data D --exclude_tasks T --steps N`` (T's scenes are in neither training
nor validation), then ``hiwe point-eval --dataset pointing --split test_seeds --tasks T`` with that checkpoint, beside
the shipped checkpoint (trained with T) on the same scenes, the PRIVILEGED oracle and the chance floor. The lite
pointer names objects from a closed vocabulary (the answer names seen in training), so a task whose objects carry
names no other task uses cannot be answered at all without its scenes: its task-instruction score is 0 by
construction; referring expressions (name, colour, position), which condition the heatmap on their own words, show
what transfers. Writes section ``lite_loto`` of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.perception.cli import CHANCE_COLUMN, ORACLE_COLUMN, PointEvalConfig, point_eval  # noqa: E402
from hiwe.perception.config import LitePointerConfig, PointerConfig  # noqa: E402
from hiwe.perception.lite.train import TrainPointerConfig, train_pointer  # noqa: E402

CATS = ("all", "task", "name", "color", "position")


def _score(task: str, checkpoint: str | None, scenes: int, runs: int) -> dict:
    cfg = PointEvalConfig(pointer=PointerConfig(backend="lite", lite=LitePointerConfig(checkpoint=checkpoint)),
                          dataset="pointing", split="test_seeds", tasks=(task,), scenes=scenes, runs=runs,
                          output_dir="outputs/bench_lite_loto")
    return point_eval(cfg)["summary"]


def _cell(st: dict | None) -> str:
    return "-" if st is None else f"{st['mean']:.1f} ± {st['std']:.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default="outputs/pointing_data", help="the pointing dataset (hiwe data pointing)")
    ap.add_argument("--tasks", required=True, help="comma list of tasks to leave out, one run each")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--text", default="hashed", choices=("hashed", "minilm+hashed"),
                    help="the text encoder (the shipped checkpoint's: see its lite_pointer.json)")
    ap.add_argument("--absent", type=float, default=0.25, help="hiwe train pointer --absent")
    ap.add_argument("--scenes", type=int, default=10, help="test scenes of the task per run")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--output", default="outputs/lite_loto")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'lite_loto')")
    a = ap.parse_args()
    if a.tasks == "all":
        from hiwe.tasks import TASKS

        tasks = list(TASKS.names())
    else:
        tasks = [t for t in a.tasks.split(",") if t]
    zero_shot = []
    rows = ["| left out | pointer | " + " | ".join(CATS) + " |", "|---" * (len(CATS) + 2) + "|"]
    walls = []
    for task in tasks:
        t0 = time.perf_counter()
        out = Path(a.output) / task
        train_pointer(TrainPointerConfig(data=a.data, output_dir=str(out), steps=a.steps, val_every=a.steps,
                                         exclude_tasks=(task,), progress=False, text=a.text, absent=a.absent),
                      command=f"hiwe train pointer --data {a.data} --output_dir {out} --steps {a.steps} "
                              f"--exclude_tasks {task} --text {a.text} --absent {a.absent}")
        walls.append(time.perf_counter() - t0)
        loto = _score(task, str(out / "pointer.pt"), a.scenes, a.runs)
        full = _score(task, None, a.scenes, a.runs)
        model = next(c for c in loto if c not in (ORACLE_COLUMN, CHANCE_COLUMN))
        zero_shot.append((loto[model]["all"]["mean"], full[model]["all"]["mean"]))
        for label, s, col in ((f"lite without {task} (zero-shot)", loto, model),
                              ("lite, shipped (trained with it)", full, model),
                              (ORACLE_COLUMN, loto, ORACLE_COLUMN), (CHANCE_COLUMN, loto, CHANCE_COLUMN)):
            rows.append(f"| {task} | {label} | " + " | ".join(_cell(s[col].get(c)) for c in CATS) + " |")
        print("\n".join(rows[-4:]), flush=True)
    body = "\n".join([
        "## Lite pointer, leave-one-task-out (`benchmarks/bench_lite_loto.py`)",
        "",
        f"Command: `python benchmarks/bench_lite_loto.py --data {a.data} --tasks {a.tasks} --steps {a.steps} "
        f"--text {a.text} --absent {a.absent} --scenes {a.scenes} --runs {a.runs} --write BENCHMARKS.md` "
        f"(commit {git_rev()}). Machine: {machine()}.",
        "",
        f"Each left-out task's model is trained for {a.steps} steps without that task's scenes (the shipped one "
        "trained longer, with them), then scored on the task's unseen test scenes (`hiwe point-eval --dataset "
        f"pointing --split test_seeds --tasks T`, {a.scenes} scenes per run, {a.runs} runs). Point accuracy %, "
        "mean ± std over runs, per category. The lite pointer answers from a closed vocabulary of object names "
        "seen in training, so a task instruction about objects no other task names scores 0 by construction: "
        "that column says how far the lite pointer is from the paper's zero-shot claim.",
        "",
        *rows,
        "",
        f"Mean over the {len(tasks)} left-out tasks (all categories): zero-shot "
        f"{sum(z for z, _ in zero_shot) / len(zero_shot):.1f} %, shipped (trained with the task) "
        f"{sum(f for _, f in zero_shot) / len(zero_shot):.1f} %.",
        "",
        f"Training wall time per left-out task: {', '.join(f'{w / 60:.1f} min' for w in walls)}.",
    ])
    print(body)
    if a.write:
        write_section(a.write, "lite_loto", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
