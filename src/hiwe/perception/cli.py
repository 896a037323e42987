"""``hiwe point-eval``: the point-accuracy benchmark of a pointer, with the PRIVILEGED oracle as the ceiling.

Examples::

    hiwe point-eval --pointer oracle                                  # the generated referring set, 3 runs
    hiwe point-eval --pointer qwen --model ~/ckpt/Qwen2.5-VL-7B-Instruct --scenes 50
    hiwe point-eval --pointer openai --model Qwen/Qwen2-VL-7B-Instruct --base_url http://localhost:8000/v1
    hiwe point-eval --pointer qwen --model ~/ckpt/pointvlm --dataset roborefit --path ~/data/RoboRefIt
    hiwe point-eval --pointer openai --model gpt-4o --dataset where2place --path ~/data/where2place

Prints a table (percent of predicted points inside the target mask, mean ± std over runs, per category) and
saves every sample's answer and score as JSON under ``--output_dir``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hiwe.config import add_arguments, from_args, to_dict
from hiwe.errors import ConfigError

DATASETS = ("generated", "roborefit", "where2place")
ORACLE_COLUMN = "oracle (PRIVILEGED ceiling)"


@dataclass
class PointEvalConfig:
    """The point-accuracy benchmark: which pointer, on which data, how many runs."""

    pointer: str = field(default="oracle", metadata={"help": "pointer backend: oracle (PRIVILEGED), qwen, openai"})
    model: str | None = field(default=None, metadata={
        "help": "qwen: local checkpoint directory; openai: the served model's name"})
    base_url: str | None = field(default=None, metadata={"help": "openai: endpoint (key from OPENAI_API_KEY)"})
    coords: str | None = field(default=None, metadata={
        "help": "openai: coordinates asked for (norm1000, qwen2.5, pixel, norm1, percent)"})
    device: str | None = field(default=None, metadata={"help": "qwen: auto, cpu, cuda"})
    n_points: int = field(default=5, metadata={"help": "points asked for per object"})
    dataset: str = field(default="generated", metadata={"help": "generated, roborefit or where2place"})
    path: str | None = field(default=None, metadata={"help": "roborefit/where2place: the dataset directory"})
    split: str = field(default="test", metadata={
        "help": "generated: train or test (held-out seeds and phrasings); roborefit: test (= testA,testB), "
                "testA, testB or train"})
    tasks: tuple[str, ...] = field(default=(), metadata={"help": "generated: tasks (comma list; empty = all)"})
    scenes: int = field(default=10, metadata={"help": "generated: scenes per task per run"})
    camera: str = field(default="front", metadata={"help": "generated: the camera rendering the views"})
    runs: int = field(default=3, metadata={"help": "runs (mean ± std over them)"})
    limit: int | None = field(default=None, metadata={"help": "at most this many samples per run"})
    ceiling: bool = field(default=True, metadata={"help": "also score the PRIVILEGED oracle (ceiling column)"})
    output_dir: str = field(default="outputs", metadata={"help": "where the JSON results go"})


def _samples_fn(cfg: PointEvalConfig):
    limit = cfg.limit

    def capped(it):
        return itertools.islice(it, limit) if limit is not None else it

    if cfg.dataset == "generated":
        from hiwe.perception.refer import SPLIT_SEEDS, generate

        if cfg.split not in SPLIT_SEEDS:
            raise ConfigError(f"generated set: split must be train or test, got {cfg.split!r}")
        return lambda r: capped(generate(cfg.tasks or None, cfg.split, r, cfg.scenes, cfg.camera))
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


def _describe(cfg: PointEvalConfig) -> str:
    if cfg.dataset == "generated":
        from hiwe.tasks import TASKS

        tasks = ", ".join(cfg.tasks or TASKS.names())
        return (f"generated referring set (split {cfg.split}: held-out seeds and phrasings), {cfg.camera} camera, "
                f"tasks {tasks}, {cfg.scenes} scenes per task per run")
    return f"{cfg.dataset} at {cfg.path}" + (f", split {cfg.split}" if cfg.dataset == "roborefit" else "")


def point_eval(cfg: PointEvalConfig, *, progress: bool = False) -> dict:
    """Run the benchmark described by ``cfg``; returns the results (summary per column and per-sample scores)."""
    from hiwe.perception import POINTERS
    from hiwe.perception.benchmark import run_benchmark, summarize

    if cfg.dataset not in DATASETS:
        raise ConfigError(f"unknown dataset {cfg.dataset!r}; valid: {', '.join(DATASETS)}")
    if cfg.runs < 1:
        raise ConfigError("runs must be >= 1")
    given = [k for k in ("model", "base_url", "coords", "device") if getattr(cfg, k) is not None]
    if cfg.pointer == "oracle" and given:
        raise ConfigError(f"the oracle pointer takes no model options (got {', '.join(given)})")
    samples = _samples_fn(cfg)
    oracles: dict[str, object] = {}

    def oracle_for(s):  # PRIVILEGED: told the sample's target entity, points from its ground-truth mask
        if s.target not in oracles:
            oracles[s.target] = POINTERS.make("oracle", (s.target,), n_points=cfg.n_points)
        return oracles[s.target]

    columns: dict = {}
    if cfg.pointer != "oracle":
        from hiwe.pipeline import PointerConfig

        opts = PointerConfig(backend=cfg.pointer, n_points=cfg.n_points, model=cfg.model, base_url=cfg.base_url,
                             coords=cfg.coords, device=cfg.device).backend_options()
        pointer = POINTERS.make(cfg.pointer, **opts)
        label = cfg.pointer + (f" ({Path(cfg.model).name or cfg.model})" if cfg.model else "")
        columns[label] = lambda s: pointer
    if cfg.pointer == "oracle" or cfg.ceiling:
        columns[ORACLE_COLUMN] = oracle_for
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
    model_cols = [c for c in summaries if c != ORACLE_COLUMN]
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


def cmd_point_eval(ns: argparse.Namespace) -> int:
    cfg: PointEvalConfig = from_args(PointEvalConfig, ns, ns.config)
    result = point_eval(cfg, progress=sys.stderr.isatty())
    print(report_text(result))
    out = Path(cfg.output_dir) / "point_eval"
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{cfg.dataset}_{cfg.pointer}.json"
    path.write_text(json.dumps(result, indent=1, default=float))
    print(f"saved: {path}")
    return 0


def add_point_eval_command(subparsers) -> None:
    """Register ``hiwe point-eval`` on the main parser's subparsers."""
    p = subparsers.add_parser("point-eval", help="point-accuracy benchmark of a pointer (oracle = ceiling)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="YAML file with the same options (flags override it)")
    add_arguments(p, PointEvalConfig)
    p.set_defaults(func=cmd_point_eval)
