"""The ``hiwe eval`` and ``hiwe report`` subcommands (registered by :func:`hiwe.cli.build_parser`).

``hiwe eval --tasks all --seeds 3 --episodes 25 --pointer.backend oracle --planner.backend rules --workers 2``;
``hiwe eval --preset hgm-ablation``; ``hiwe eval --backend ray --address auto ...``; ``hiwe report outputs/eval``.
Flags are derived from :class:`hiwe.eval.config.EvalConfig` (``--config FILE`` gives the same tree as YAML).
"""

from __future__ import annotations

import argparse
import sys

from hiwe.config import add_arguments, from_args


def add_eval_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``hiwe eval``."""
    from hiwe.eval.config import EvalConfig

    p = sub.add_parser(
        "eval", help="evaluate over tasks x seed groups x episodes (resumable, parallel)",
        description="Run the evaluation matrix, store every episode in OUTPUT/results.jsonl (the same command "
                    "resumes a killed run), print the paper's tables and write OUTPUT/report.")
    p.add_argument("--config", help="YAML file with the same options (flags override it)")
    p.add_argument("--list-presets", action="store_true", help="list the presets and their variants, then exit")
    add_arguments(p, EvalConfig)  # each flag's help states its default
    p.set_defaults(func=cmd_eval)


def add_report_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``hiwe report``."""
    p = sub.add_parser("report", help="tables (Markdown, CSV) and plots (PNG) of stored results",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("results", help="a run directory (hiwe eval --output) or its results.jsonl")
    p.add_argument("--output", help="where the files go (default: RESULTS/report)")
    p.add_argument("--formats", default="md,csv,png", help="comma-separated: md, csv, png")
    p.set_defaults(func=cmd_report)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add both subcommands."""
    add_eval_parser(sub)
    add_report_parser(sub)


def _list_presets() -> int:
    from hiwe.eval.presets import PRESETS

    for name in PRESETS.names():
        preset = PRESETS.get(name)
        print(f"{name}: {preset.description}")
        print(f"    tasks: {', '.join(preset.tasks) if preset.tasks else 'all registered'}")
        for label, ov in preset.rows():
            shown = label or "HiWE: the run's options (labelled by pointer and planner)"
            print(f"    - {shown}" + (f"  ({', '.join(f'{k}={v}' for k, v in ov.items())})" if ov else ""))
    return 0


def _formats_available() -> tuple[str, ...]:
    import importlib.util

    return ("md", "csv", "png") if importlib.util.find_spec("matplotlib") else ("md", "csv")


def cmd_eval(ns: argparse.Namespace) -> int:
    from hiwe.eval.config import EvalConfig
    from hiwe.eval.report import render
    from hiwe.eval.runner import run_eval
    from hiwe.eval.summary import summarize, text_report

    if ns.list_presets:
        return _list_presets()
    cfg: EvalConfig = from_args(EvalConfig, ns, ns.config)
    try:
        run = run_eval(cfg)
    except KeyboardInterrupt:
        print(f"\nhiwe eval: interrupted; finished episodes are stored in {cfg.output}; the same command resumes",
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


def cmd_report(ns: argparse.Namespace) -> int:
    from hiwe.eval.report import load_summary, render
    from hiwe.eval.summary import text_report

    formats = tuple(f.strip() for f in ns.formats.split(",") if f.strip())
    files = render(ns.results, ns.output, formats=formats)
    print(text_report(load_summary(ns.results)))
    print("\nwrote: " + ", ".join(str(p) for p in files.values()))
    return 0
