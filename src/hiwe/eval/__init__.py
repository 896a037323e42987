"""Evaluation: the matrix of tasks x seed groups x episodes, a crash-safe result store, local or Ray workers,
the paper's tables and plots.

- :mod:`hiwe.eval.config`: :class:`EvalConfig` and how seed groups map to episode seeds.
- :mod:`hiwe.eval.presets`: the paper's ablation tables as named presets (:data:`PRESETS`).
- :mod:`hiwe.eval.store`: the append-only, fsync'ed JSONL store, keyed by (config hash, task, seed, episode).
- :mod:`hiwe.eval.runner`: :func:`run_eval` (the matrix of work items, resume, progress).
- :mod:`hiwe.eval.backends`: where episodes run: one ``ExecutionBackend`` interface; local processes (pebble), Ray,
  inline.
- :mod:`hiwe.eval.records`: the work item and the stored record (frozen dataclasses, to/from JSON).
- :mod:`hiwe.eval.worker`: one episode in a worker, every failure recorded.
- :mod:`hiwe.eval.summary`, :mod:`hiwe.eval.report`: tables (Markdown, CSV) and plots (PNG).
- :mod:`hiwe.eval.cli`: the ``hiwe eval`` and ``hiwe report`` subcommands.

Importing this package loads nothing; its names load on first use.
"""

__all__ = ["SEED_STRIDE", "EvalConfig", "episode_seed", "run_eval"]


def __getattr__(name: str):
    if name in ("SEED_STRIDE", "EvalConfig", "episode_seed"):
        from hiwe.eval import config

        return getattr(config, name)
    if name == "run_eval":
        from hiwe.eval.runner import run_eval

        return run_eval
    raise AttributeError(f"module 'hiwe.eval' has no attribute {name!r}")
