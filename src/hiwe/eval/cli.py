"""``hiwe eval``, ``hiwe report`` and ``hiwe presets`` (dispatched by :func:`hiwe.cli.main`).

``hiwe eval --tasks all --seeds 3 --episodes 25 --pointer.backend oracle --planner.backend rules --workers 2``;
``hiwe eval --preset hgm-ablation``; ``hiwe eval --backend ray --address auto ...``; ``hiwe report outputs/eval``;
``hiwe presets``. The options of ``hiwe eval`` are the fields of :class:`hiwe.eval.config.EvalConfig`
(``--config FILE`` gives the same tree as YAML).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from hiwe.eval.config import EvalConfig


@dataclass(frozen=True)
class ReportConfig:
    """Tables (Markdown, CSV) and plots (PNG) of stored results."""

    results: Annotated[str, tyro.conf.Positional]
    """a run directory (hiwe eval --output_dir) or its results.jsonl"""
    output_dir: str | None = None
    """where the files go (default: RESULTS/report)"""
    formats: tuple[Literal["md", "csv", "png", "html"], ...] = ("md", "csv", "png", "html")
    """any of: md, csv, png, html"""


@dataclass(frozen=True)
class PresetsConfig:
    """List the presets (the paper's tables) and their variants."""



def cmd_presets(cfg: PresetsConfig) -> int:
    """``hiwe presets``: each preset, its tasks and its rows."""
    from hiwe.eval.presets import METHOD_LABELS, PRESETS

    for name in PRESETS.names():
        preset = PRESETS.get(name)
        print(f"{name}: {preset.description}")
        print(f"    tasks: {', '.join(preset.tasks) if preset.tasks else 'all registered'}")
        for label, ov in preset.rows():
            method = METHOD_LABELS[ov.get("policy", "hiwe")]
            shown = label or f"{method}: the run's options (labelled by its inputs)"
            print(f"    - {shown}" + (f"  ({', '.join(f'{k}={v}' for k, v in ov.items())})" if ov else ""))
    return 0


def _formats_available() -> tuple[str, ...]:
    import importlib.util

    return ("md", "csv", "png", "html") if importlib.util.find_spec("matplotlib") else ("md", "csv", "html")


def cmd_eval(cfg: EvalConfig) -> int:
    """``hiwe eval``: run (or resume) the matrix, print the tables, write the report."""
    from hiwe.eval.report import render
    from hiwe.eval.runner import run_eval
    from hiwe.eval.summary import summarize, text_report

    try:
        run = run_eval(cfg)
    except KeyboardInterrupt:
        print(f"\nhiwe eval: interrupted; finished episodes are stored in {cfg.output_dir}; the same command resumes",
              file=sys.stderr)
        return 130
    if run.records:
        print(text_report(summarize(run.records)))
    formats = _formats_available()
    if run.records:
        files = render(run.store_path, formats=formats)
        note = "" if "png" in formats else " (no plots: pip install 'hiwe[eval]' for matplotlib)"
        print(f"\nran {run.ran} episodes in {run.wall_s:.1f} s on {run.workers} worker(s); results: {run.store_path}; "
              f"report: {', '.join(str(p) for p in files.values())}{note}")
    for name, reason in run.config_errors.items():
        print(f"hiwe: error: variant {name!r} did not run: {reason}", file=sys.stderr)
    return 2 if run.config_errors else 0


def cmd_report(cfg: ReportConfig) -> int:
    """``hiwe report``: the tables and plots of a stored run."""
    from hiwe.eval.report import load_summary, render
    from hiwe.eval.summary import text_report

    files = render(cfg.results, cfg.output_dir, formats=tuple(cfg.formats))
    print(text_report(load_summary(cfg.results)))
    print("\nwrote: " + ", ".join(str(p) for p in files.values()))
    return 0
