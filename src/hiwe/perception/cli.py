"""``hiwe point-eval``: the point-accuracy benchmark of a pointer, with the PRIVILEGED oracle as the ceiling.

Examples::

    hiwe point-eval                                                   # the oracle on the generated set, 3 runs
    hiwe point-eval --pointer.backend qwen --pointer.qwen.model ~/ckpt/Qwen2.5-VL-7B-Instruct --scenes 50
    hiwe point-eval --pointer.backend openai --pointer.openai.model Qwen/Qwen2-VL-7B-Instruct \\
        --pointer.openai.base_url http://localhost:8000/v1
    hiwe point-eval --pointer.backend qwen --pointer.qwen.model ~/ckpt/pointvlm --dataset roborefit \\
        --path ~/data/RoboRefIt

The pointer options are those of ``hiwe run`` (:class:`hiwe.perception.config.PointerConfig`).

Prints a table (percent of predicted points inside the target mask, mean ± std over runs, per category) and
saves every sample's answer and score as JSON under ``--output_dir``.
"""

from __future__ import annotations

import itertools
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

from hiwe.config import check_sections, to_dict
from hiwe.errors import ConfigError
from hiwe.perception.config import PointerConfig

ORACLE_COLUMN = "oracle (PRIVILEGED ceiling)"
CHANCE_COLUMN = "random points (chance floor)"


@dataclass(frozen=True)
class PointEvalConfig:
    """The point-accuracy benchmark: which pointer, on which data, how many runs."""

    pointer: PointerConfig = field(default_factory=PointerConfig)
    dataset: Literal["generated", "pointing", "roborefit", "where2place"] = "generated"
    """generated (this project's referring set), pointing (the lite pointer's splits: task instructions and
    referring expressions), roborefit or where2place"""
    path: str | None = None
    """roborefit/where2place: the dataset directory; pointing: a written dataset (hiwe data pointing) to read
    instead of generating scenes"""
    split: str = "test"
    """generated: train or test (held-out seeds and phrasings); pointing: test_seeds (= test), test_phrasing,
    test_combo, test_appearance or test_clutter; roborefit: test (= testA,testB), testA, testB or train"""
    look: str = "plain"
    """pointing: the training look whose test splits are generated (plain or textured, as hiwe data pointing
    --look; test_appearance and test_clutter are the same for both)"""
    tasks: tuple[str, ...] = ()
    """generated: tasks (empty = all)"""
    scenes: int = 10
    """generated: scenes per task per run"""
    runs: int = 3
    """runs (mean ± std over them)"""
    limit: int | None = None
    """at most this many samples per run"""
    ceiling: bool = True
    """also score the PRIVILEGED oracle (ceiling column)"""
    floor: bool = True
    """also score uniform random points (chance floor column)"""
    output_dir: str = "outputs"
    """where the JSON results go (OUTPUT_DIR/point_eval/)"""

    def __post_init__(self) -> None:
        if self.runs < 1 or self.scenes < 1:
            raise ConfigError(f"--runs and --scenes must be >= 1, got {self.runs} and {self.scenes}")
        if self.limit is not None and self.limit < 0:
            raise ConfigError(f"--limit must be >= 0, got {self.limit}")
        if self.pointer.cameras:
            raise ConfigError("point-eval scores the views of one camera: use --pointer.camera, not --pointer.cameras")
        check_sections([self.pointer], "pointer")
        from hiwe.perception.lite.data import TRAIN_LOOKS

        if self.look not in TRAIN_LOOKS:
            raise ConfigError(f"--look must be one of {', '.join(TRAIN_LOOKS)}, got {self.look!r}")


def _samples_fn(cfg: PointEvalConfig):
    limit = cfg.limit

    def capped(it):
        return itertools.islice(it, limit) if limit is not None else it

    if cfg.dataset == "pointing":
        return _pointing_fn(cfg, capped)
    if cfg.dataset == "generated":
        from hiwe.perception.refer import SPLIT_SEEDS, generate

        if cfg.split not in SPLIT_SEEDS:
            raise ConfigError(f"generated set: split must be train or test, got {cfg.split!r}")
        return lambda r: capped(generate(cfg.tasks or None, cfg.split, r, cfg.scenes, cfg.pointer.camera))
    if cfg.path is None:
        raise ConfigError(f"--dataset {cfg.dataset} needs --path (the dataset directory)")
    if not Path(cfg.path).expanduser().is_dir():
        raise ConfigError(f"--path {cfg.path}: no such directory")
    if cfg.dataset == "roborefit":
        from hiwe.perception.datasets import read_roborefit

        splits = ("testA", "testB") if cfg.split == "test" else tuple(s for s in cfg.split.split(",") if s)
        next(iter(read_roborefit(cfg.path, splits, limit=0)), None)  # validate the directory and splits now
        return lambda r: capped(read_roborefit(cfg.path, splits))
    from hiwe.perception.datasets import read_where2place

    next(iter(read_where2place(cfg.path, limit=0)), None)
    return lambda r: capped(read_where2place(cfg.path))


def pointing_split(cfg: PointEvalConfig) -> str:
    """The lite pointer's test split ``cfg.split`` names (``test`` is ``test_seeds``)."""
    from hiwe.perception.lite.data import POINTING_SPLITS

    split = "test_seeds" if cfg.split == "test" else cfg.split
    if split not in POINTING_SPLITS or split == "train":
        tests = [s for s in POINTING_SPLITS if s != "train"]
        raise ConfigError(f"pointing set: --split must be test or one of {', '.join(tests)}, got {cfg.split!r}")
    return split


#: Generated pointing runs start at this test-seed run: run 0 is the test split ``hiwe data pointing`` writes, whose
#: test_seeds part picked the shipped lite checkpoint (validation), so point-eval never scores on it.
POINTING_FIRST_RUN = 1


def _pointing_fn(cfg: PointEvalConfig, capped):
    from hiwe.perception.datasets import from_pointing
    from hiwe.perception.lite.data import generate_pointing, pointing_splits
    from hiwe.perception.lite.samples import read_dataset

    split = pointing_split(cfg)
    if cfg.path is not None:
        root = Path(cfg.path).expanduser()
        directory = root if (root / "manifest.json").is_file() else root / split
        if not (directory / "manifest.json").is_file():
            raise ConfigError(f"--path {cfg.path}: no pointing dataset there (neither {root}/manifest.json nor "
                              f"{root / split}/manifest.json); write one with hiwe data pointing")
        samples = read_dataset(directory)
        return lambda r: capped(from_pointing(s) for s in samples)
    kw = {k: v for k, v in pointing_splits(cfg.look)[split].items()}
    return lambda r: capped(from_pointing(s) for s in generate_pointing(
        cfg.tasks or None, scenes=cfg.scenes, run=POINTING_FIRST_RUN + r, image_size=256, camera=cfg.pointer.camera,
        **kw))


def _describe(cfg: PointEvalConfig) -> str:
    if cfg.dataset == "pointing":
        from hiwe.tasks import TASKS

        where = (f"read from {cfg.path}" if cfg.path is not None else
                 f"{cfg.scenes} scenes per task per run (test seeds, runs {POINTING_FIRST_RUN} .. "
                 f"{POINTING_FIRST_RUN + cfg.runs - 1}), 256 x 256, tasks {', '.join(cfg.tasks or TASKS.names())}")
        look = f", {cfg.look} look" if cfg.look != "plain" else ""
        return f"pointing set, split {pointing_split(cfg)}{look}, {cfg.pointer.camera} camera, {where}"
    if cfg.dataset == "generated":
        from hiwe.tasks import TASKS

        tasks = ", ".join(cfg.tasks or TASKS.names())
        return (f"generated referring set (split {cfg.split}: held-out seeds and phrasings), {cfg.pointer.camera} "
                f"camera, "
                f"tasks {tasks}, {cfg.scenes} scenes per task per run")
    return f"{cfg.dataset} at {cfg.path}" + (f", split {cfg.split}" if cfg.dataset == "roborefit" else "")


def point_eval(cfg: PointEvalConfig, *, progress: bool = False) -> dict:
    """Run the benchmark described by ``cfg``; returns the results (summary per column and per-sample scores)."""
    from hiwe.perception import POINTERS
    from hiwe.perception.benchmark import ChancePointer, run_benchmark, summarize

    samples = _samples_fn(cfg)
    oracles: dict[str, object] = {}

    def oracle_for(s):  # PRIVILEGED: told the sample's target entities, points from their ground-truth masks
        names = tuple(s.targets) if s.targets is not None else (s.target,)
        if names not in oracles:
            oracles[names] = POINTERS.make("oracle", names, n_points=cfg.pointer.n_points,
                                           erode=cfg.pointer.oracle.erode)
        return oracles[names]

    columns: dict = {}
    if cfg.pointer.backend != "oracle":
        from hiwe.perception.config import make_pointer

        pointer = make_pointer(cfg.pointer)
        model = getattr(cfg.pointer.backend_config(), "model", None)
        label = cfg.pointer.backend + (f" ({Path(model).name or model})" if model else "")
        columns[label] = lambda s: pointer
    if cfg.pointer.backend == "oracle" or cfg.ceiling:
        columns[ORACLE_COLUMN] = oracle_for
    if cfg.floor:
        columns[CHANCE_COLUMN] = ChancePointer(cfg.pointer.n_points).told
    scores = run_benchmark(columns, samples, runs=cfg.runs, progress=progress)
    return {
        "config": to_dict(cfg),
        "dataset": _describe(cfg),
        "summary": {c: {k: asdict(v) for k, v in summarize(runs).items()} for c, runs in scores.items()},
        "scores": {c: [[asdict(s) for s in run] for run in runs] for c, runs in scores.items()},
    }


def report_text(result: dict) -> str:
    """The printed report: what was measured, and the table."""
    from hiwe.perception.benchmark import CategoryStats, format_table

    cfg = result["config"]
    summaries = {c: {k: CategoryStats(**v) for k, v in s.items()} for c, s in result["summary"].items()}
    model_cols = [c for c in summaries if c not in (ORACLE_COLUMN, CHANCE_COLUMN)]
    lines = [
        "point accuracy: % of predicted points inside the target mask (points outside the image and failed "
        f"answers are misses), mean ± std over {cfg['runs']} run(s)",
        f"dataset: {result['dataset']}",
        format_table(summaries, failures_of=model_cols[0] if model_cols else None),
    ]
    for c in summaries:
        st = summaries[c].get("all")
        if st is not None:
            lines.append(f"{c}: {st.seconds_per_sample * 1000:.1f} ms per sample")
    return "\n".join(lines)


def cmd_point_eval(cfg: PointEvalConfig) -> int:
    """``hiwe point-eval``: run the benchmark, print the table, save the JSON."""
    result = point_eval(cfg, progress=sys.stderr.isatty())
    print(report_text(result))
    out = Path(cfg.output_dir) / "point_eval"
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{cfg.dataset}_{cfg.pointer.backend}.json"
    path.write_text(json.dumps(result, indent=1, default=float))
    print(f"saved: {path}")
    return 0
