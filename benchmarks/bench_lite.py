"""The lite pointer's figures: point accuracy per held-out split beside the PRIVILEGED oracle ceiling and the chance
floor, inference latency on this CPU (one thread and two), model size and how the shipped checkpoint was made.

    python benchmarks/bench_lite.py --scenes 10 --runs 3 --write BENCHMARKS.md

Point accuracy is ``hiwe point-eval --dataset pointing --split S --pointer.backend lite --scenes N --runs R`` for
each test split S (test seeds, held-out phrasings, held-out colour-object pairs, held-out appearance, held-out
appearance with held-out textures and clutter objects): every run renders its own scenes (test seeds, runs
1 .. R; run 0 is the test split the checkpoint was validated on), 256 x 256 front camera, all 14 tasks; per
category (task instructions scored per named object, referring expressions by name / colour / position). Writes
section ``lite`` of BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import numpy as np  # noqa: E402

from _report import git_rev, machine, write_section  # noqa: E402
from hiwe.perception.cli import CHANCE_COLUMN, ORACLE_COLUMN, PointEvalConfig, point_eval  # noqa: E402
from hiwe.perception.config import LitePointerConfig, PointerConfig  # noqa: E402

SPLITS = {"test_seeds": "unseen seeds", "test_phrasing": "unseen phrasings", "test_combo": "unseen colour-object pairs",
          "test_appearance": "unseen appearance",
          "test_clutter": "unseen appearance, with unseen textures and clutter objects"}
GOALS = {"test_seeds": 95, "test_phrasing": 90, "test_combo": 90, "test_appearance": 85, "test_clutter": 85}


def _cell(st: dict | None) -> str:
    return "-" if st is None else f"{st['mean']:.1f} ± {st['std']:.1f}"


def latency(checkpoint: str | None, threads: int, reps: int) -> dict:
    """Median and p90 ms of the pointer's whole call (relevance, heatmaps, points, answer text) and of the network's
    forward pass alone, on put_block's 256 x 256 front view, with ``threads`` torch threads."""
    import torch

    from hiwe.env import TaskEnv
    from hiwe.perception.lite.model import preprocess
    from hiwe.perception.lite.pointer import LitePointer
    from hiwe.sim.world import WorldConfig

    env = TaskEnv("put_block", WorldConfig(image_size=256, cameras=("front",)))
    try:
        instruction = env.reset(1_000_001)
        frame = env.world.render("front", segmentation=False)
    finally:
        env.close()
    before = torch.get_num_threads()
    pointer = LitePointer(checkpoint, threads=threads)
    try:
        names = list(pointer.point(frame, instruction).points)
        sentence = pointer.net.config.text != "hashed"
        if sentence:
            from hiwe.perception.lite.sentence import shared_encoder
        call, fresh, net = [], [], []
        for _ in range(reps):
            t0 = time.perf_counter()
            pointer.point(frame, instruction)
            call.append(time.perf_counter() - t0)
            if sentence:  # an instruction not seen before: the frozen sentence encoder runs too
                shared_encoder().cache.clear()
            t0 = time.perf_counter()
            pointer.point(frame, instruction)
            fresh.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            with torch.no_grad():
                x = preprocess(frame.rgb, pointer.net.config.image_size)
                feats = pointer.net.encode_image(x)
                pointer.net.heatmaps(tuple(f.expand(len(names), -1, -1, -1) for f in feats), [instruction] * len(names),
                                     names)
            net.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(before)
    ms = lambda a: (1000 * float(np.median(a)), 1000 * float(np.percentile(a, 90)))  # noqa: E731
    return {"threads": threads, "call": ms(call), "fresh": ms(fresh), "net": ms(net), "names": len(names)}


def absent_questions(checkpoint: str | None, scenes: int) -> dict:
    """On unseen scenes (test seeds, run 1, ``scenes`` per task): how often the pointer answers a task question about
    another task's objects (names the scene's own task never uses) instead of raising a PointingError, and how
    often it keeps its own task's objects (heatmap peak at or above ``presence``)."""
    from hiwe.errors import PointingError
    from hiwe.perception.lite.data import POINTING_SPLITS, generate_pointing
    from hiwe.perception.lite.pointer import LitePointer
    from hiwe.perception.lite.train import sample_task

    pointer = LitePointer(checkpoint)
    samples = [s for s in generate_pointing(None, scenes=scenes, run=1, image_size=256,
                                            **POINTING_SPLITS["test_seeds"]) if s.kind == "task"]
    by_task: dict[str, list] = {}
    for s in samples:
        by_task.setdefault(sample_task(s), []).append(s)
    own = {t: set().union(*(set(s.targets) for s in v)) for t, v in by_task.items()}
    answered = asked = kept = present = 0
    for s in samples:
        t = sample_task(s)
        frame = from_frame(s)
        peaks = pointer.heatmaps(s.image, s.instruction, list(s.targets)).reshape(len(s.targets), -1).max(axis=1)
        kept += int((peaks >= pointer.presence).sum())
        present += len(s.targets)
        for other, qs in by_task.items():
            if other == t or set(qs[0].targets) & own[t]:
                continue
            asked += 1
            try:
                pointer.point(frame, qs[0].instruction)
                answered += 1
            except PointingError:
                pass
    return {"asked": asked, "answered": answered, "present": present, "kept": kept, "presence": pointer.presence}


def from_frame(sample):
    """The sample's image as a camera frame (what the pointer is given)."""
    from hiwe.perception.datasets import from_pointing

    return from_pointing(sample).frame


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", type=int, default=10, help="scenes per task per run")
    ap.add_argument("--combo-scenes", type=int, default=30,
                    help="scenes per task per run for test_combo (held-out pairs are rare: a few samples per task)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--checkpoint", default=None, help="lite checkpoint (default: the shipped one)")
    ap.add_argument("--splits", default=",".join(SPLITS), help="comma list of test splits")
    ap.add_argument("--reps", type=int, default=50, help="latency repetitions per thread count")
    ap.add_argument("--absent-scenes", type=int, default=5, help="scenes per task for the absent-object check")
    ap.add_argument("--look", default="plain",
                    help="the training look whose test splits are scored (hiwe point-eval --look: plain or textured; "
                         "test_appearance and test_clutter are the same for both)")
    ap.add_argument("--write", help="BENCHMARKS.md to update (section 'lite')")
    a = ap.parse_args()
    import torch

    from hiwe.perception.lite.pointer import SHIPPED, load_checkpoint

    path = Path(a.checkpoint) if a.checkpoint else SHIPPED
    net, blob = load_checkpoint(path)
    made = blob["made_by"]
    params = sum(p.numel() for p in net.parameters())

    t0 = time.perf_counter()
    results = {}
    for split in [s for s in a.splits.split(",") if s]:
        cfg = PointEvalConfig(pointer=PointerConfig(backend="lite", lite=LitePointerConfig(checkpoint=a.checkpoint)),
                              dataset="pointing", split=split, runs=a.runs, look=a.look,
                              scenes=a.combo_scenes if split == "test_combo" else a.scenes,
                              output_dir="outputs/bench_lite")
        ts = time.perf_counter()
        results[split] = point_eval(cfg)
        print(f"{split}: {time.perf_counter() - ts:.0f} s", flush=True)
    t_eval = time.perf_counter() - t0
    lat = [latency(a.checkpoint, t, a.reps) for t in (1, 2)]
    absent = absent_questions(a.checkpoint, a.absent_scenes)

    lite_col = next(iter(results.values()))["summary"]
    lite_col = next(c for c in lite_col if c not in (ORACLE_COLUMN, CHANCE_COLUMN))
    rows = ["| split | goal | samples/run | lite | failed/run | " + ORACLE_COLUMN + " | " + CHANCE_COLUMN + " |",
            "|---|---|---|---|---|---|---|"]
    cats = ["task", "name", "color", "position"]
    crow = ["| split | " + " | ".join(cats) + " |", "|---" * (len(cats) + 1) + "|"]
    for split, r in results.items():
        s = r["summary"]
        al = s[lite_col]["all"]
        rows.append(f"| {split} ({SPLITS.get(split, split)}) | >= {GOALS.get(split, '-')} % | "
                    f"{al['samples_per_run']:.0f} | **{_cell(al)}** | {al['failed_per_run']:.1f} | "
                    f"{_cell(s[ORACLE_COLUMN].get('all'))} | {_cell(s[CHANCE_COLUMN].get('all'))} |")
        crow.append(f"| {split} | " + " | ".join(
            f"{_cell(s[lite_col].get(c))} ({s[lite_col][c]['samples_per_run']:.0f})" if c in s[lite_col] else "-"
            for c in cats) + " |")
    lat_lines = [f"| {x['threads']} | {x['call'][0]:.1f} (p90 {x['call'][1]:.1f}) | {x['fresh'][0]:.1f} (p90 "
                 f"{x['fresh'][1]:.1f}) | {x['net'][0]:.1f} (p90 {x['net'][1]:.1f}) |" for x in lat]
    report = made.get("report", {})
    check = made.get("check", {})
    body = "\n".join([
        "## Lite pointer (`benchmarks/bench_lite.py`)",
        "",
        f"Command: `python benchmarks/bench_lite.py --scenes {a.scenes} --combo-scenes {a.combo_scenes} --runs "
        f"{a.runs}{'' if a.look == 'plain' else ' --look ' + a.look} --write BENCHMARKS.md` "
        f"(commit {git_rev()}). Machine: {machine()}; torch {torch.__version__}, Python {platform.python_version()}.",
        "",
        "The lite pointer (`--pointer.backend lite`, the offline default) sees the RGB image and the instruction "
        "only. It is trained on this project's generated scenes of the same 14 tasks, so these are in-distribution "
        "figures on unseen scenes, not zero-shot ones (leave-one-task-out: section `lite_loto`).",
        "",
        f"Checkpoint `{path.name}`: {path.stat().st_size / 2**20:.2f} MiB, {params / 1e6:.2f} M parameters, "
        f"{len(net.vocab)} object names; made by `{made.get('command') or '?'}` on data version "
        f"{made.get('data_version')} ({made.get('train_samples')} training samples), step {made.get('step')}, "
        f"training wall time {report.get('train_wall_s', float('nan')) / 60:.1f} min on this machine (2 threads"
        f"{'' if 'leg_wall_s' in report else '; the last of ' + str(len(made.get('commands', [1]))) + ' legs only'}). "
        "Recorded check accuracy (fixed sample, re-scored by the tests): "
        f"{check.get('point_accuracy', float('nan')):.3f} over {check.get('samples')} samples.",
        "",
        f"Point accuracy: % of predicted points inside the named object's mask (a task instruction scores each "
        f"object it asks for by name, an object missed or invented scoring 0; failed answers score 0), mean ± "
        f"sample std over {a.runs} runs, each with its own {a.scenes} scenes per task ({a.combo_scenes} for "
        f"test_combo; test seeds, runs 1 .. {a.runs}); 256 x 256 front camera. The oracle is PRIVILEGED "
        "(ground-truth masks, told the targets); "
        "chance is 5 uniform random points per target name (told the names).",
        "",
        *rows,
        "",
        "Lite per category (samples per run in brackets):",
        "",
        *crow,
        "",
        f"Objects not in the scene ({a.absent_scenes} unseen scenes per task): asked each other task's instruction "
        "whose objects this scene's task never names, the pointer answered points instead of a typed PointingError "
        f"in {absent['answered']} of {absent['asked']} questions "
        f"({100 * absent['answered'] / max(absent['asked'], 1):.1f} %); "
        f"it kept {absent['kept']} of the {absent['present']} objects its own task asks for (heatmap peak >= "
        f"presence {absent['presence']}).",
        "",
        "Inference on this CPU, put_block front view 256 x 256, ms per image (median of "
        f"{a.reps}; `call` = `LitePointer.point`: relevance, heatmaps, points, answer text, the instruction's "
        "sentence embedding cached from an earlier call; `new instruction` = the same with the embedding computed "
        "(the frozen sentence encoder's forward pass, when the checkpoint uses it); `net` = the network's forward "
        "pass):",
        "",
        "| torch threads | call | new instruction | net |",
        "|---|---|---|---|",
        *lat_lines,
        "",
        f"Point-eval wall time: {t_eval / 60:.1f} min (scene generation and all three columns).",
    ])
    print(body)
    if a.write:
        write_section(a.write, "lite", body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
