"""The point-accuracy benchmark: the paper's metric, runs, per-category mean +- std, and the table.

Metric (the paper's, RoboPoint's and Where2Place's): for one sample, the fraction of the predicted points that
fall inside the target mask; a point outside the image is a miss, and so is every point of an answer that
cannot be parsed or of a pointer that fails (the sample scores 0 and counts as failed). A score is the mean over
samples, in percent. Points of every object the pointer names count (a referring expression names one). A
question about several objects (a task instruction, ``ReferringSample.targets``) is scored per object by name: each
target scores the fraction of the points named after it inside its mask (0 when the answer does not name it), and
the sample scores the mean over its targets and any extra object the answer names (each extra one scoring 0).

Runs: the benchmark is run ``runs`` times (3, as in the paper) and reports the mean and the sample standard
deviation over runs of each run's score, per category and over all samples. For the generated set every run has
its own scenes; for a fixed dataset the runs see the same samples and differ only where the pointer samples
(its ``seed`` is set to the run index).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from hiwe.errors import PointingError
from hiwe.perception.refer import ReferringSample


def point_accuracy(points: np.ndarray, mask: np.ndarray) -> float:
    """Fraction of ``points`` (N, 2) pixels (u, v), rounded to the nearest pixel, inside the (H, W) ``mask``.

    Points outside the image are misses; no points scores 0.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) == 0:
        return 0.0
    h, w = mask.shape
    ok = np.all(np.isfinite(pts), axis=1)
    iu = np.where(ok, np.rint(np.where(ok, pts[:, 0], -1)), -1).astype(int)
    iv = np.where(ok, np.rint(np.where(ok, pts[:, 1], -1)), -1).astype(int)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    hits = np.zeros(len(pts), dtype=bool)
    hits[inside] = mask[iv[inside], iu[inside]]
    return float(hits.mean())


@dataclass(frozen=True)
class SampleScore:
    """One pointer's result on one sample.

    Attributes:
        category: the sample's category.
        accuracy: fraction of its points inside the mask, in [0, 1].
        n_points: points predicted.
        error: the failure (``PointParseError: ...``) or None.
        seconds: wall time of the pointer's call.
        answer: the pointer's raw answer text ('' when it failed).
        expression: the sample's expression.
        source: the sample's source.
    """

    category: str
    accuracy: float
    n_points: int
    error: str | None
    seconds: float
    answer: str
    expression: str
    source: str


def score_sample(pointer, sample: ReferringSample) -> SampleScore:
    """Ask ``pointer`` about ``sample`` and score its points.

    Uses the pointer's ``predict`` (every point as predicted, outside the image included) where it has one, else
    ``point`` (the Pointer contract). A PointingError (parse errors included) scores 0.
    """
    ask = getattr(pointer, "predict", None) or pointer.point
    t0 = time.perf_counter()
    try:
        ans = ask(sample.frame, sample.instruction)
    except PointingError as e:
        return SampleScore(sample.category, 0.0, 0, f"{type(e).__name__}: {e}", time.perf_counter() - t0, "",
                           sample.expression, sample.source)
    dt = time.perf_counter() - t0
    pts = {n: np.asarray(p, dtype=float).reshape(-1, 2) for n, p in ans.points.items()}
    n_points = sum(len(p) for p in pts.values())
    if sample.targets is not None:
        accs = [point_accuracy(pts[n], m) if n in pts else 0.0 for n, m in sample.targets.items()]
        accs += [0.0 for n in pts if n not in sample.targets]
        accuracy = float(np.mean(accs))
    else:
        allp = np.concatenate(list(pts.values())) if pts else np.zeros((0, 2))
        accuracy = point_accuracy(allp, sample.mask)
    return SampleScore(sample.category, accuracy, n_points, None, dt, ans.raw_text, sample.expression, sample.source)


class ChancePointer:
    """The metric's floor: uniform random points over the image, under the names it is told (the sample's target
    names, set by the benchmark before each question, as the PRIVILEGED oracle is told its target), else
    ``object``. ``seed`` is advanced per run by :func:`run_benchmark`."""

    name = "chance"

    def __init__(self, n_points: int = 5, seed: int = 0) -> None:
        self.n_points, self.seed = n_points, seed
        self.names: tuple[str, ...] = ("object",)
        self._rng, self._rng_seed = None, None

    def told(self, sample: ReferringSample) -> ChancePointer:
        """Itself, answering under ``sample``'s target names (a factory for :func:`run_benchmark`)."""
        self.names = tuple(sample.targets) if sample.targets is not None else ("object",)
        return self

    def point(self, frame, instruction: str):
        """``n_points`` uniform random pixels per name (``ObjectPoints2D``)."""
        from hiwe.types import ObjectPoints2D

        if self._rng_seed != self.seed:
            self._rng, self._rng_seed = np.random.default_rng(self.seed), self.seed
        w, h = frame.size
        pts = {n: self._rng.uniform([0, 0], [w - 1, h - 1], size=(self.n_points, 2)) for n in self.names}
        return ObjectPoints2D(frame.name, pts, "chance")


#: column name -> (sample -> the pointer to ask about it)
PointerFactory = Callable[[ReferringSample], object]


def run_benchmark(columns: dict[str, PointerFactory], samples: Callable[[int], Iterable[ReferringSample]],
                  runs: int = 3, progress: bool = False) -> dict[str, list[list[SampleScore]]]:
    """Score every column's pointer on every sample of every run.

    Args:
        columns: column name -> factory giving the pointer for a sample (a model pointer is the same object for
            every sample; the PRIVILEGED oracle is told each sample's target).
        samples: run index -> that run's samples (generated or read lazily; each is scored by all columns).
        runs: number of runs.
        progress: show a progress bar (stderr).

    Returns:
        column -> run -> the samples' scores.
    """
    from tqdm import tqdm

    out: dict[str, list[list[SampleScore]]] = {c: [] for c in columns}
    base_seed: dict[int, int] = {}
    for r in range(runs):
        for c in columns:
            out[c].append([])
        bar = tqdm(samples(r), desc=f"run {r + 1}/{runs}", unit="sample", disable=not progress, leave=False)
        for s in bar:
            for c, factory in columns.items():
                p = factory(s)
                if isinstance(getattr(p, "seed", None), int):  # a sampling pointer: run r uses its seed + r
                    base = base_seed.setdefault(id(p), p.seed)
                    p.seed = base + r
                out[c][r].append(score_sample(p, s))
    return out


@dataclass(frozen=True)
class CategoryStats:
    """Mean and standard deviation over runs of one column's score in one category.

    Attributes:
        mean, std: percent (sample std over runs; 0 for a single run).
        samples_per_run: mean number of samples per run.
        failed_per_run: mean number of failed samples per run.
        seconds_per_sample: mean pointer time per sample.
    """

    mean: float
    std: float
    samples_per_run: float
    failed_per_run: float
    seconds_per_sample: float


def summarize(scores: list[list[SampleScore]]) -> dict[str, CategoryStats]:
    """Per category (sorted) and ``all``: mean +- std over runs of the per-run mean accuracy, in percent."""
    cats = sorted({s.category for run in scores for s in run})
    out = {}
    for cat in [*cats, "all"]:
        per_run, n, failed, secs = [], [], [], []
        for run in scores:
            sel = [s for s in run if cat == "all" or s.category == cat]
            if not sel:
                continue
            per_run.append(100.0 * float(np.mean([s.accuracy for s in sel])))
            n.append(len(sel))
            failed.append(sum(s.error is not None for s in sel))
            secs.extend(s.seconds for s in sel)
        if not per_run:
            continue
        std = float(np.std(per_run, ddof=1)) if len(per_run) > 1 else 0.0
        out[cat] = CategoryStats(float(np.mean(per_run)), std, float(np.mean(n)), float(np.mean(failed)),
                                 float(np.mean(secs)) if secs else 0.0)
    return out


def format_table(summaries: dict[str, dict[str, CategoryStats]], failures_of: str | None = None) -> str:
    """A markdown table: one row per category, one column per pointer (``mean ± std`` percent).

    Args:
        summaries: column name -> :func:`summarize` output (the first column gives the rows' sample counts).
        failures_of: add a "failed/run" column (failed answers per run) right after this pointer's column.
    """
    cols = list(summaries)
    first = summaries[cols[0]]
    head = ["category", "samples/run"]
    for c in cols:
        head += [c] + (["failed/run"] if c == failures_of else [])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cat, st in first.items():
        n = st.samples_per_run
        cells = [cat, f"{n:.0f}" if float(n).is_integer() else f"{n:.1f}"]
        for c in cols:
            x = summaries[c].get(cat)
            cells.append(f"{x.mean:.1f} ± {x.std:.1f}" if x else "-")
            if c == failures_of:
                cells.append(f"{x.failed_per_run:.1f}" if x else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
