"""Running episodes in a worker: one function for every backend (local processes, Ray actors, inline).

A worker keeps one environment (:func:`hiwe.suites.make_env`: a :class:`~hiwe.env.TaskEnv`, or a robosuite task's
:class:`~hiwe.suites.robosuite_env.RobosuiteEnv`) per task it has met (at most :data:`MAX_ENVS`, least recently used
closed first: the run orders episodes by task, so a worker rebuilds rarely) and one agent per configuration; each
episode is reset from its own seed, so what ran before in the same worker never matters.

:func:`run_item` never raises for an episode: an exception outside the pipeline's own handling (building the task
or the agent) is recorded with :func:`hiwe.errors.failure_from_exception` (a :class:`~hiwe.errors.HiWEError`'s
stage, ``config`` when it has none, ``error`` with its traceback for any other exception: a bug), and the
environment that saw it is rebuilt for the next episode. A worker *process* that dies or overruns the timeout is
recorded by its backend (:mod:`hiwe.eval.backends`: ``crash`` / ``timeout``).

This module imports nothing heavy at the top: a worker sets its thread limits before numpy and MuJoCo load.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections import OrderedDict
from datetime import datetime, timezone
from pathlib import Path

from hiwe.errors import Failure, failure_from_exception
from hiwe.eval.records import ERROR_STAGES, EpisodeItem, EpisodeRecord

MAX_ENVS = 2
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "LP_NUM_THREADS")  # LP_NUM_THREADS: Mesa llvmpipe's render threads (software EGL)


def thread_env(threads: int) -> dict[str, str]:
    """Environment variables limiting a worker's BLAS and software-rendering threads to ``threads``."""
    return {k: str(threads) for k in THREAD_VARS}


def worker_id() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _record(item: EpisodeItem, *, worker: str = "", **fields) -> EpisodeRecord:
    """A record of ``item``: its identity and configuration, ``fields``, and who made it when."""
    from hiwe import __version__

    return EpisodeRecord(
        key=item.key, variant=item.variant, config_hash=item.config_hash, task=item.task, seed=item.seed,
        episode=item.episode, episode_seed=item.episode_seed, config=item.record_config(), **fields,
        worker=worker or worker_id(), finished=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        hiwe_version=__version__,
    )


def error_record(item: EpisodeItem, failure: Failure, *, wall_s: float = 0.0, tb: str = "",
                 worker: str = "") -> EpisodeRecord:
    """The record of an episode that did not run to its end: outcome ``error`` for a failure stage in
    :data:`~hiwe.eval.records.ERROR_STAGES`, ``failure`` for the stage of a typed error raised outside the
    pipeline's own handling."""
    return _record(
        item, worker=worker, outcome="error" if failure.stage in ERROR_STAGES else "failure", success=False,
        failed_stage=failure.failed_stage, failure_reason=failure.reason, instruction="", timings_s={},
        wall_s=round(wall_s, 4), sim_time_s=0.0, info={}, artefacts={}, traceback=tb, error_type=failure.error_type,
    )


class WorkerCache:
    """The environments and agents one worker reuses across episodes."""

    def __init__(self) -> None:
        self.envs: OrderedDict[tuple, object] = OrderedDict()
        self.agents: dict[str, object] = {}

    def env(self, task: str, grasp_mode: str = "friction", suite: str = "hiwe"):
        from hiwe.suites import make_env

        key = (task, grasp_mode, suite)
        if key in self.envs:
            self.envs.move_to_end(key)
            return self.envs[key]
        while len(self.envs) >= MAX_ENVS:
            _, old = self.envs.popitem(last=False)
            old.close()
        env = make_env(suite, task, grasp_mode=grasp_mode)
        self.envs[key] = env
        return env

    def drop_env(self, key: tuple) -> None:
        env = self.envs.pop(key, None)
        if env is not None:
            try:
                env.close()
            except Exception:  # noqa: BLE001 - a broken env is dropped either way
                pass

    def agent(self, cfg_hash: str, agent_dict: dict):
        if cfg_hash not in self.agents:
            from hiwe.config import from_dict
            from hiwe.pipeline import AgentConfig, make_agent

            self.agents[cfg_hash] = make_agent(from_dict(AgentConfig, agent_dict))
        return self.agents[cfg_hash]

    def close(self) -> None:
        for t in list(self.envs):
            self.drop_env(t)
        self.agents.clear()


def _artefact_dir(item: EpisodeItem) -> Path:
    return Path(item.artefact_dir) / item.config_hash / item.task / f"seed{item.seed}_ep{item.episode}"


def _recording(item: EpisodeItem):
    """The episode's Rerun recording when the item asks for one and its artefact policy may keep it; else None."""
    if item.viz != "rerun" or item.artefacts == "none" or not item.artefact_dir:
        return None
    from hiwe.recording import RRD_FILE, EpisodeRecording

    out = _artefact_dir(item)
    return EpisodeRecording(out / RRD_FILE, f"{item.task}_seed{item.episode_seed}")


def _save_artefacts(item: EpisodeItem, success: bool, art, frames: list | None, recording=None) -> dict[str, str]:
    """The points picture (and video, and recording) of an episode the item's artefact policy keeps; their paths.
    A recording the policy does not keep (a success under ``failures``) is deleted."""
    policy = item.artefacts
    if policy == "none" or (policy == "failures" and success) or not item.artefact_dir:
        if recording is not None:
            recording.path.unlink(missing_ok=True)
        return {}
    from hiwe.artefacts import write_episode_artefacts

    written = {"recording": str(recording.path)} if recording is not None else None
    return write_episode_artefacts(_artefact_dir(item), art, video_frames=frames, written=written)


def run_item(item: EpisodeItem, cache: WorkerCache) -> EpisodeRecord:
    """Run one work item (see :func:`hiwe.eval.runner.work_items`) and return its record; never raises."""
    t0 = time.perf_counter()
    try:
        env = cache.env(*item.env_key)
        agent = cache.agent(item.config_hash, item.agent)
        frames: list | None = [] if item.video and item.artefacts != "none" else None
        recording = _recording(item)
        try:
            result, art = agent.run_episode(env, item.episode_seed, on_frame=frames.append if frames is not None
                                            else None, on_step=recording.on_step if recording is not None else None)
            if recording is not None:
                recording.log_episode(result, art)
        finally:
            if recording is not None:
                recording.close()
        paths = _save_artefacts(item, result.success, art, frames, recording)
    except Exception as e:  # noqa: BLE001 - a typed error or a bug in one episode is recorded, and the run goes on
        cache.drop_env(item.env_key)
        return error_record(item, failure_from_exception(e), wall_s=time.perf_counter() - t0,
                            tb=traceback.format_exc(limit=-12))
    wall = time.perf_counter() - t0
    return _record(
        item, outcome="success" if result.success else "failure", success=bool(result.success),
        failed_stage=result.failed_stage, failure_reason=result.failure_reason, instruction=result.instruction,
        timings_s={k: round(v, 5) for k, v in result.timings_s.items()}, wall_s=round(wall, 4),
        sim_time_s=round(result.sim_time_s, 4), info=result.info, artefacts=paths,
        error_type=result.failure.error_type if result.failure is not None else "",
    )


def import_modules(imports: list[str]) -> None:
    """Import each module of ``imports`` (they register third-party backends)."""
    import importlib

    for m in imports:
        importlib.import_module(m)


# --- local worker processes (a pebble pool, spawn) ------------------------------------------------------------
_process_cache: WorkerCache | None = None
_process_start_error: str | None = None


def process_init(imports: list[str]) -> None:
    """Initializer of a local worker process: import ``imports`` and MuJoCo, then make the process's cache.

    A failure is kept (and reported by :func:`process_ready`) rather than raised: the pool would only restart a
    worker whose initializer raises, again and again.
    """
    global _process_cache, _process_start_error
    try:
        import_modules(imports)
        import hiwe.env  # noqa: F401  (load MuJoCo before saying ready)
    except BaseException:  # noqa: BLE001 - reported to the parent, which aborts the run
        _process_start_error = traceback.format_exc()
        return
    _process_cache = WorkerCache()


def process_ready() -> str:
    """This worker's ``host:pid``.

    Raises:
        RuntimeError: the worker could not start (the traceback of its failed imports).
    """
    if _process_start_error is not None:
        raise RuntimeError(_process_start_error)
    return worker_id()


def process_run(item: EpisodeItem) -> EpisodeRecord:
    """Run ``item`` in a local worker process (:func:`run_item` with the process's cache)."""
    process_ready()
    return run_item(item, _process_cache)


# --- Ray actors ----------------------------------------------------------------------------------------------
class RayWorker:
    """A Ray actor body (wrapped by ``ray.remote`` in :mod:`hiwe.eval.backends`): the same cache and run_item."""

    def __init__(self, imports: list[str], threads: int) -> None:
        for k, v in thread_env(threads).items():
            os.environ.setdefault(k, v)
        os.environ.setdefault("MUJOCO_GL", "egl")
        import_modules(imports)
        self.cache = WorkerCache()

    def ready(self) -> str:
        import hiwe.env  # noqa: F401

        return worker_id()

    def run(self, item: EpisodeItem) -> EpisodeRecord:
        return run_item(item, self.cache)

    def close(self) -> None:
        self.cache.close()
