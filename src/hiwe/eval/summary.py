"""From episode records to the paper's numbers: success per task (mean +- std over seed groups), the task average,
and where the failures happened.

- A **cell** (variant, task): for each seed group ``s`` the success rate ``r_s`` = successes / episodes of that group,
  in percent; the cell shows ``mean(r_s) +- std(r_s)`` with the sample standard deviation (ddof = 1, as the paper's
  numbers are); one seed group shows the mean alone.
- The **task average** of a variant: for each seed group, the mean of ``r_s`` over the tasks that have that group;
  then mean +- std over the groups, as above.
- **Failures** are counted per episode by category: the pipeline stage that failed (``observe`` .. ``motion``),
  ``task_check`` (every stage ran, the task's success check said no), ``config`` (a configuration error raised in the
  worker), ``error`` (an exception that is not a HiWE error: a bug), ``crash`` (the worker process died), ``timeout``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from hiwe.types import Stage

#: failure categories in display order (others seen in records follow)
FAILURE_CATEGORIES = tuple(s.value for s in Stage if s is not Stage.EVALUATE) + (
    "evaluate", "task_check", "config", "error", "crash", "timeout")


def failure_category(rec: dict) -> str | None:
    """The failure category of a record, None for a success."""
    if rec.get("success"):
        return None
    return rec.get("failed_stage") or "task_check"


@dataclass
class Cell:
    """Success of one variant on one task (or on the task average).

    Attributes:
        rates: seed group -> success rate, percent.
        episodes: seed group -> episodes recorded.
        successes: seed group -> successful episodes.
    """

    rates: dict[int, float] = field(default_factory=dict)
    episodes: dict[int, int] = field(default_factory=dict)
    successes: dict[int, int] = field(default_factory=dict)

    @property
    def mean(self) -> float:
        return float(np.mean(list(self.rates.values()))) if self.rates else float("nan")

    @property
    def std(self) -> float | None:
        """Sample standard deviation over seed groups (None with fewer than two)."""
        return float(np.std(list(self.rates.values()), ddof=1)) if len(self.rates) >= 2 else None

    @property
    def n_episodes(self) -> int:
        return sum(self.episodes.values())

    def text(self) -> str:
        """``93.33±4.16`` (the paper's form), ``80.00`` for one seed group, ``-`` when empty."""
        if not self.rates:
            return "-"
        s = self.std
        return f"{self.mean:.2f}" + (f"±{s:.2f}" if s is not None else "")


@dataclass
class Summary:
    """The aggregated run.

    Attributes:
        variants: (config hash, label) in first-appearance order (labels made unique).
        tasks: task names in first-appearance order.
        cells: (config hash, task) -> Cell.
        average: config hash -> the task-average Cell.
        failures: (config hash, task) -> Counter of failure categories.
        n_records: episodes aggregated.
    """

    variants: list[tuple[str, str]]
    tasks: list[str]
    cells: dict[tuple[str, str], Cell]
    average: dict[str, Cell]
    failures: dict[tuple[str, str], Counter]
    n_records: int

    def categories(self) -> list[str]:
        """Failure categories that occur, in display order."""
        seen = set().union(*self.failures.values()) if self.failures else set()
        return [c for c in FAILURE_CATEGORIES if c in seen] + sorted(seen - set(FAILURE_CATEGORIES))

    def label(self, h: str) -> str:
        return dict(self.variants)[h]


def summarize(records: list[dict]) -> Summary:
    """Aggregate episode records (one per key) into a :class:`Summary`."""
    variants: dict[str, str] = {}
    tasks: list[str] = []
    groups: dict[tuple[str, str], dict[int, list[bool]]] = {}
    failures: dict[tuple[str, str], Counter] = {}
    for r in records:
        h, t = r["config_hash"], r["task"]
        variants.setdefault(h, r.get("variant") or h)
        if t not in tasks:
            tasks.append(t)
        groups.setdefault((h, t), {}).setdefault(int(r["seed"]), []).append(bool(r["success"]))
        c = failures.setdefault((h, t), Counter())
        cat = failure_category(r)
        if cat is not None:
            c[cat] += 1
    labels = list(variants.values())
    unique = [(h, lab if labels.count(lab) == 1 else f"{lab} ({h[:6]})") for h, lab in variants.items()]
    cells: dict[tuple[str, str], Cell] = {}
    for key, by_seed in groups.items():
        cell = Cell()
        for s in sorted(by_seed):
            ok = by_seed[s]
            cell.episodes[s], cell.successes[s] = len(ok), sum(ok)
            cell.rates[s] = 100.0 * sum(ok) / len(ok)
        cells[key] = cell
    average: dict[str, Cell] = {}
    for h in variants:
        per_seed: dict[int, list[float]] = {}
        avg = Cell()
        for t in tasks:
            cell = cells.get((h, t))
            if cell is None:
                continue
            for s, rate in cell.rates.items():
                per_seed.setdefault(s, []).append(rate)
                avg.episodes[s] = avg.episodes.get(s, 0) + cell.episodes[s]
                avg.successes[s] = avg.successes.get(s, 0) + cell.successes[s]
        avg.rates = {s: float(np.mean(v)) for s, v in sorted(per_seed.items())}
        average[h] = avg
    return Summary(unique, tasks, cells, average, failures, len(records))


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def success_table(s: Summary) -> tuple[list[str], list[list[str]]]:
    """The paper's layout: one row per variant, one column per task, then the task average (success %)."""
    header = ["method"] + s.tasks + ["task average"]
    rows = [[lab] + [s.cells[(h, t)].text() if (h, t) in s.cells else "-" for t in s.tasks] + [s.average[h].text()]
            for h, lab in s.variants]
    return header, rows


def failures_table(s: Summary) -> tuple[list[str], list[list[str]]]:
    """Episodes per failure category, one row per (variant, task)."""
    cats = s.categories()
    header = ["method", "task", "episodes", "success"] + [c.replace("_", " ") for c in cats]
    rows = []
    for h, lab in s.variants:
        for t in s.tasks:
            if (h, t) not in s.cells:
                continue
            cell, c = s.cells[(h, t)], s.failures[(h, t)]
            rows.append([lab, t, str(cell.n_episodes), str(sum(cell.successes.values()))]
                        + [str(c.get(k, 0)) for k in cats])
    return header, rows


def counts_table(s: Summary) -> tuple[list[str], list[list[str]]]:
    """Seed groups and episodes behind each cell (so that a partial run is visible)."""
    header = ["method"] + s.tasks
    rows = []
    for h, lab in s.variants:
        row = [lab]
        for t in s.tasks:
            cell = s.cells.get((h, t))
            row.append(f"{len(cell.rates)} x {sorted(set(cell.episodes.values()))}" if cell else "-")
        rows.append(row)
    return header, rows


def success_markdown(s: Summary) -> str:
    """:func:`success_table` as Markdown."""
    return _md_table(*success_table(s))


def failures_markdown(s: Summary) -> str:
    """:func:`failures_table` as Markdown."""
    return _md_table(*failures_table(s))


def counts_markdown(s: Summary) -> str:
    """:func:`counts_table` as Markdown."""
    return _md_table(*counts_table(s))


def text_report(s: Summary) -> str:
    """Everything, as Markdown: success table, failure breakdown, counts."""
    return "\n\n".join([
        f"## Success rate % (mean ± std over seed groups; {s.n_records} episodes)",
        success_markdown(s),
        "## Failures by stage (episodes)",
        failures_markdown(s) if s.categories() or s.cells else "(none)",
        "## Seed groups x episodes per group",
        counts_markdown(s),
    ])
