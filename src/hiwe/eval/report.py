"""``hiwe report RESULTS``: the stored episodes as tables (Markdown, CSV) and plots (PNG).

Files written to the output directory (default ``<run directory>/report``):

- ``report.md``: the success table in the paper's layout, the failure breakdown and the episode counts;
- ``success.csv``: variant, config hash, task (and ``task average``), mean %, std %, seed groups, episodes;
- ``success_by_seed.csv``: the per-seed-group rates behind them;
- ``failures.csv``: per variant and task, episodes, successes and one column per failure category;
- ``success_per_task.png``: bars of mean success per task and variant, std as error bars;
- ``failures_per_stage.png``: failed episodes per category and variant, summed over tasks;
- ``report.html``: one self-contained page (:mod:`hiwe.eval.html`): the tables, the plots, and per episode the
  instruction, points picture, plan, outcome and links to its video and recording, failures first.

Plots need matplotlib (``pip install 'hiwe[eval]'``); they are drawn with the Agg backend (no display).
"""

from __future__ import annotations

import csv
import textwrap
from pathlib import Path

from hiwe.errors import ConfigError, MissingDependencyError
from hiwe.eval.store import latest_by_key, read_records, results_path
from hiwe.eval.summary import FAILURE_CATEGORIES, Summary, summarize, text_report

FORMATS = ("md", "csv", "png", "html")


def load_summary(results: str | Path) -> Summary:
    """Summarise a results file or run directory (one record per episode key)."""
    records = list(latest_by_key(read_records(results)).values())
    if not records:
        raise ConfigError(f"{results_path(results)} holds no episode records")
    return summarize(records)


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise MissingDependencyError("plots need matplotlib: pip install 'hiwe[eval]'") from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.4f}"


def _variant_cells(s: Summary, h: str) -> list[tuple]:
    """(task, cell) of each task variant ``h`` ran, in task order."""
    return [(t, c) for t in s.tasks if (c := s.cells.get((h, t))) is not None]


def _success_rows(s: Summary):
    for h, lab in s.variants:
        for t, c in _variant_cells(s, h):
            yield [lab, h, t, _fmt(c.mean), _fmt(c.std), len(c.rates), c.n_episodes]
        a = s.average[h]
        yield [lab, h, "task average", _fmt(a.mean), _fmt(a.std), len(a.rates), a.n_episodes]


def _write_rows(path: Path, header: list[str], rows) -> Path:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return path


def write_csv(s: Summary, out: Path) -> list[Path]:
    """The three CSV files; returns their paths."""
    cats = [c for c in FAILURE_CATEGORIES] + [c for c in s.categories() if c not in FAILURE_CATEGORIES]
    by_seed = ([lab, h, t, seed, c.episodes[seed], c.successes[seed], _fmt(c.rates[seed])]
               for h, lab in s.variants for t, c in _variant_cells(s, h) for seed in sorted(c.rates))
    failures = ([lab, h, t, c.n_episodes, sum(c.successes.values())] + [s.failures[(h, t)].get(k, 0) for k in cats]
                for h, lab in s.variants for t, c in _variant_cells(s, h))
    return [
        _write_rows(out / "success.csv", ["variant", "config_hash", "task", "mean_pct", "std_pct", "seed_groups",
                                          "episodes"], _success_rows(s)),
        _write_rows(out / "success_by_seed.csv", ["variant", "config_hash", "task", "seed", "episodes", "successes",
                                                  "success_pct"], by_seed),
        _write_rows(out / "failures.csv", ["variant", "config_hash", "task", "episodes", "successes"] + cats,
                    failures),
    ]


def _annotate(ax, bars, values: list, fmt) -> None:
    """Write each bar's value (``fmt(value)``) above it; a NaN value has no bar and no label."""
    for b, v in zip(bars, values):
        if v != v:
            continue
        ax.annotate(fmt(v), (b.get_x() + b.get_width() / 2, v), ha="center", va="bottom", fontsize=7,
                    xytext=(0, 2), textcoords="offset points")


def _finish(plt, fig, ax, columns: list[str], ylabel: str, title: str, n_variants: int, path: Path) -> Path:
    """Label the grouped-bar axes (one group per column), add a legend for several variants, save to ``path``."""
    ax.set_xticks(range(len(columns)), [c.replace("_", " ") for c in columns], rotation=30, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if n_variants > 1:
        legend = ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        for t in legend.get_texts():  # a row label names its inputs: wrapped, so that the axes keep their width
            t.set_text(textwrap.fill(t.get_text(), 48))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_success(s: Summary, path: Path) -> Path:
    """Grouped bars: mean success % per task (and the task average) per variant, std as error bars."""
    import numpy as np

    plt = _pyplot()
    cols = s.tasks + ["task average"]
    nv = len(s.variants)
    x = np.arange(len(cols))
    width = 0.8 / max(nv, 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(cols) * max(1, nv) ** 0.5 + 2), 4.2))
    for i, (h, lab) in enumerate(s.variants):
        cells = [s.cells.get((h, t)) for t in s.tasks] + [s.average[h]]
        means = [c.mean if c is not None and c.rates else float("nan") for c in cells]  # NaN: not run, no bar
        errs = [(c.std or 0.0) if c is not None else 0.0 for c in cells]
        bars = ax.bar(x + (i - (nv - 1) / 2) * width, means, width, yerr=errs, capsize=3, label=lab)
        _annotate(ax, bars, means, lambda m: f"{m:.0f}")
    ax.set_ylim(0, 110)
    return _finish(plt, fig, ax, cols, "success rate %", "Success per task (mean ± std over seed groups)", nv, path)


def plot_failures(s: Summary, path: Path) -> Path:
    """Grouped bars: failed episodes per category per variant, summed over tasks."""
    import numpy as np

    plt = _pyplot()
    cats = s.categories() or ["(no failures)"]
    nv = len(s.variants)
    x = np.arange(len(cats))
    width = 0.8 / max(nv, 1)
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(cats) + 3), 4.0))
    for i, (h, lab) in enumerate(s.variants):
        counts = [sum(s.failures[(h, t)].get(c, 0) for t in s.tasks if (h, t) in s.failures) for c in cats]
        bars = ax.bar(x + (i - (nv - 1) / 2) * width, counts, width, label=lab)
        _annotate(ax, bars, counts, str)
    return _finish(plt, fig, ax, cats, "failed episodes", f"Failures by stage ({s.n_records} episodes)", nv, path)


def render(results: str | Path, out_dir: str | Path | None = None,
           formats: tuple[str, ...] = FORMATS) -> dict[str, Path]:
    """Write the report files of ``results`` (a results.jsonl or a run directory) to ``out_dir``.

    Returns:
        file name -> path of every file written.

    Raises:
        ConfigError: no results there, or an unknown format.
        MissingDependencyError: ``png`` asked for without matplotlib installed.
    """
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ConfigError(f"unknown report format(s) {bad}; valid: {list(FORMATS)}")
    s = load_summary(results)
    out = Path(out_dir) if out_dir is not None else results_path(results).parent / "report"
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    if "md" in formats:
        p = out / "report.md"
        p.write_text(f"# Evaluation report\n\nResults: `{results_path(results)}`\n\n{text_report(s)}\n")
        written[p.name] = p
    if "csv" in formats:
        written.update({p.name: p for p in write_csv(s, out)})
    if "png" in formats:
        for p in (plot_success(s, out / "success_per_task.png"), plot_failures(s, out / "failures_per_stage.png")):
            written[p.name] = p
    if "html" in formats:
        from hiwe.eval.html import write_html

        plots = {"success per task": out / "success_per_task.png", "failures per stage": out / "failures_per_stage.png"}
        p = write_html(results, out, plots={t: q for t, q in plots.items() if q.name in written}, summary=s)
        written[p.name] = p
    return written
