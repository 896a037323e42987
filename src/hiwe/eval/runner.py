"""The evaluation runner: the matrix of episodes, resumed from the store, run by local processes or Ray.

>>> from hiwe.eval import EvalConfig, run_eval                     # doctest: +SKIP
>>> run = run_eval(EvalConfig(tasks=("put_block",), seeds=3, episodes=25, workers=2, output_dir="outputs/eval"))

Order: episodes are dispatched by task, then variant, seed group and episode, so that each worker keeps building
on the environment it has. Results never depend on that order nor on the number of workers: each episode is reset
from its own seed (:mod:`hiwe.eval.config`). What the store already holds is skipped, so the same command resumes a
killed run: no finished episode is lost or rerun, and an episode that was running when the run died is run again.

Failures never stop a run: an exception in an episode is recorded by the worker (:func:`hiwe.eval.worker.run_item`);
a worker process that dies (``crash``) or overruns ``timeout_s`` (``timeout``, killed) is recorded by the backend
(:mod:`hiwe.eval.backends`) and replaced. Only a worker that cannot start at all (its ``imports`` fail) aborts the
run, before any episode.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from hiwe.config import to_dict
from hiwe.errors import CONFIG
from hiwe.eval.backends import make_backend
from hiwe.eval.config import EvalConfig, episode_key, episode_seed
from hiwe.eval.presets import Variant, resolve_tasks, resolve_variants
from hiwe.eval.records import EpisodeItem
from hiwe.eval.store import ResultStore, to_jsonable


@dataclass
class EvalRun:
    """What :func:`run_eval` did.

    Attributes:
        records: the stored record of every episode of the run's matrix, in matrix order.
        ran: episodes run by this call (the others were in the store already).
        store_path: the results file.
        wall_s: wall time of this call, seconds.
        workers: workers used (0 when nothing was left to run).
        config_errors: variant label -> the configuration error that kept it from running (such a variant's
            episodes are not stored and its remaining episodes are skipped: a configuration error is the same for
            every episode, and a fixed configuration reruns them).
    """

    records: list[dict]
    ran: int
    store_path: Path
    wall_s: float
    workers: int
    config_errors: dict[str, str] = field(default_factory=dict)


def work_items(cfg: EvalConfig, variants: list[Variant], tasks: list[str]) -> list[EpisodeItem]:
    """Every episode of the run as a picklable work item, in dispatch order (task, variant, seed, episode)."""
    artefact_dir = str(Path(cfg.output_dir) / "artefacts")
    items = []
    for task in tasks:
        for v in variants:
            agent, h = to_dict(v.agent), v.config_hash
            for s in cfg.seed_groups():
                for e in range(cfg.episodes):
                    items.append(EpisodeItem(
                        key=episode_key(h, task, s, e), variant=v.name, config_hash=h, agent=agent, task=task,
                        seed=s, episode=e, episode_seed=episode_seed(s, e), grasp_mode=v.grasp_mode,
                        suite=cfg.suite, artefacts=cfg.artefacts, video=cfg.video, artefact_dir=artefact_dir,
                        viz=cfg.viz,
                    ))
    return items


def _git_rev() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def run_eval(cfg: EvalConfig, *, progress: bool = True, log: Callable[[str], None] | None = None) -> EvalRun:
    """Run (or resume) the evaluation ``cfg`` describes and return every record of its matrix.

    Args:
        cfg: the run.
        progress: show a tqdm bar with the ETA on stderr.
        log: where one-line messages go (default: stderr).

    Raises:
        ConfigError: bad options, an unknown task / preset / backend, a store in use by another run, a worker that
            cannot start.
        KeyboardInterrupt: after the workers are stopped; everything finished so far is stored.
    """
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    variants = resolve_variants(cfg)
    tasks = resolve_tasks(cfg)
    items = work_items(cfg, variants, tasks)
    with ResultStore(cfg.output_dir) as store:
        def todo(it: EpisodeItem) -> bool:
            rec = store.records.get(it.key)
            return rec is None or (cfg.retry_errors and rec.get("outcome") == "error")

        pending = [it for it in items if todo(it)]
        n_workers = ran = 0
        broken: dict[str, tuple[str, str]] = {}  # config hash -> (variant, configuration error)
        if pending:
            _write_manifest(cfg, variants, tasks, len(items), len(pending))
            backend = make_backend(cfg, len(pending))
            n_workers = backend.workers
            log(f"hiwe eval: {len(items)} episodes ({len(tasks)} tasks x {len(variants)} variants x {cfg.seeds} seeds "
                f"x {cfg.episodes} episodes), {len(items) - len(pending)} already stored, {len(pending)} to run on "
                f"{n_workers} {cfg.backend} worker(s); results in {store.path}")
            bar = None
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(items), initial=len(items) - len(pending), unit="ep", desc="eval",
                           dynamic_ncols=True, file=sys.stderr, smoothing=0.1)
            counts = {"ok": 0, "fail": 0, "err": 0}
            try:
                with backend, closing(backend.run(pending, lambda it: it.config_hash in broken)) as stream:
                    for rec in stream:
                        if rec.failed_stage == CONFIG:
                            if rec.config_hash in broken:
                                continue  # another worker met the same error
                            broken[rec.config_hash] = (rec.variant, rec.failure_reason)
                            msg = (f"hiwe eval: variant {rec.variant!r} cannot run: {rec.failure_reason}; "
                                   "its episodes are skipped")
                            if bar is not None:
                                bar.write(msg, file=sys.stderr)
                            else:
                                log(msg)
                            continue
                        store.append(rec)
                        ran += 1
                        counts["ok" if rec.success else ("err" if rec.outcome == "error" else "fail")] += 1
                        if bar is not None:
                            bar.set_postfix(counts, refresh=False)
                            bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
        else:
            log(f"hiwe eval: all {len(items)} episodes are in {store.path} already")
        records = [store.records[it.key] for it in items if it.key in store.records]
        return EvalRun(records, ran, store.path, time.perf_counter() - t0, n_workers,
                       {name: reason for name, reason in broken.values()})


def _write_manifest(cfg: EvalConfig, variants: list[Variant], tasks: list[str], n: int, n_pending: int) -> None:
    import json

    from hiwe import __version__

    entry = {
        "started": datetime.now(timezone.utc).isoformat(timespec="seconds"), "argv": sys.argv,
        "config": to_dict(cfg), "tasks": tasks, "episodes_total": n, "episodes_to_run": n_pending,
        "variants": [{"name": v.name, "config_hash": v.config_hash, "overrides": v.overrides,
                      "grasp_mode": v.grasp_mode} for v in variants],
        "hiwe_version": __version__, "git_rev": _git_rev(),
    }
    path = Path(cfg.output_dir) / "runs.jsonl"
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(to_jsonable(entry)) + "\n")
