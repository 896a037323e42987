"""Running episodes in a worker: one function for every backend (local processes, Ray actors, inline).

A worker keeps one environment (:func:`hiwe.suites.make_env`: a :class:`~hiwe.env.TaskEnv`, or a robosuite task's
:class:`~hiwe.suites.robosuite_env.RobosuiteEnv`) per task it has met (at most :data:`MAX_ENVS`, least recently used
closed first: the run orders episodes by task, so a worker rebuilds rarely) and one agent per configuration; each
episode is reset from its own seed, so what ran before in the same worker never matters.

:func:`run_item` never raises for an episode: a :class:`~hiwe.errors.HiWEError` outside the pipeline's own
handling (building the task or the agent) is recorded with its stage (``config`` when it has none), any other
exception (a bug) as ``failed_stage = "error"`` with its traceback, and the environment that saw it is rebuilt
for the next episode. A worker *process* that dies or overruns the timeout is recorded by the runner
(``crash`` / ``timeout``).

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
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hiwe.types import EpisodeArtefacts

MAX_ENVS = 2
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
               "LP_NUM_THREADS")  # LP_NUM_THREADS: Mesa llvmpipe's render threads (software EGL)

#: failed_stage values that are not pipeline stages
ERROR_STAGES = ("config", "error", "crash", "timeout")


def thread_env(threads: int) -> dict[str, str]:
    """Environment variables limiting a worker's BLAS and software-rendering threads to ``threads``."""
    return {k: str(threads) for k in THREAD_VARS}


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def worker_id() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def base_record(item: dict) -> dict:
    """The fields of a record that come from the work item alone."""
    return {
        "key": item["key"], "variant": item["variant"], "config_hash": item["config_hash"], "task": item["task"],
        "seed": item["seed"], "episode": item["episode"], "episode_seed": item["episode_seed"],
        "config": {"agent": item["agent"], "world": {"grasp_mode": item.get("grasp_mode", "friction")},
                   "task": item["task"], "suite": item.get("suite", "hiwe"),
                   "seed": item["seed"], "episode": item["episode"],
                   "episode_seed": item["episode_seed"]},
    }


def error_record(item: dict, stage: str, reason: str, *, wall_s: float = 0.0, tb: str = "",
                 worker: str = "", outcome: str = "error") -> dict:
    """A record for an episode that did not run to its end (``stage`` in :data:`ERROR_STAGES`, or the stage of a
    typed error raised outside the pipeline's own handling, with ``outcome = "failure"``)."""
    from hiwe import __version__

    rec = base_record(item) | {
        "outcome": outcome, "success": False, "failed_stage": stage, "failure_reason": reason, "instruction": "",
        "timings_s": {}, "wall_s": round(wall_s, 4), "sim_time_s": 0.0, "info": {}, "artefacts": {},
        "worker": worker or worker_id(), "finished": _now(), "hiwe_version": __version__,
    }
    if tb:
        rec["traceback"] = tb
    return rec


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
            from hiwe.pipeline import AgentConfig, HiWEAgent

            self.agents[cfg_hash] = HiWEAgent(from_dict(AgentConfig, agent_dict))
        return self.agents[cfg_hash]

    def close(self) -> None:
        for t in list(self.envs):
            self.drop_env(t)
        self.agents.clear()


def _save_artefacts(item: dict, result, art: EpisodeArtefacts, frames: list | None) -> dict:
    policy = item.get("artefacts", "none")
    if policy == "none" or (policy == "failures" and result.success) or not item.get("artefact_dir"):
        return {}
    out = Path(item["artefact_dir"]) / item["config_hash"] / item["task"] / f"seed{item['seed']}_ep{item['episode']}"
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    if art.pointed is not None and art.observation is not None:
        from hiwe.viz import draw_points

        pointed = art.pointed
        draw_points(art.observation.cameras[pointed.camera], pointed).save(out / "points.png")
        paths["points_picture"] = str(out / "points.png")
    if frames:
        from hiwe.viz import VideoRecorder

        rec = VideoRecorder(fps=20)
        rec.frames = frames
        paths["video"] = str(rec.save(out / "episode.mp4"))
    return paths


def run_item(item: dict, cache: WorkerCache) -> dict:
    """Run one work item (see :func:`hiwe.eval.runner.work_items`) and return its record; never raises."""
    from hiwe import __version__
    from hiwe.errors import HiWEError

    t0 = time.perf_counter()
    env_key = (item["task"], item.get("grasp_mode", "friction"), item.get("suite", "hiwe"))
    try:
        env = cache.env(*env_key)
        agent = cache.agent(item["config_hash"], item["agent"])
        frames: list | None = [] if item.get("video") and item.get("artefacts", "none") != "none" else None
        result, art = agent.run_episode(env, item["episode_seed"], on_frame=frames.append if frames is not None
                                        else None)
        paths = _save_artefacts(item, result, art, frames)
    except HiWEError as e:
        cache.drop_env(env_key)
        stage = e.stage.value if e.stage is not None else "config"
        return error_record(item, stage, f"{type(e).__name__}: {e}", wall_s=time.perf_counter() - t0,
                            tb=traceback.format_exc(limit=-12), outcome="failure" if e.stage else "error")
    except Exception as e:  # noqa: BLE001 - a bug in one episode is recorded, and the run goes on
        cache.drop_env(env_key)
        return error_record(item, "error", f"{type(e).__name__}: {e}", wall_s=time.perf_counter() - t0,
                            tb=traceback.format_exc(limit=-12))
    wall = time.perf_counter() - t0
    outcome = "success" if result.success else "failure"
    return base_record(item) | {
        "outcome": outcome, "success": bool(result.success), "failed_stage": result.failed_stage,
        "failure_reason": result.failure_reason, "instruction": result.instruction,
        "timings_s": {k: round(v, 5) for k, v in result.timings_s.items()}, "wall_s": round(wall, 4),
        "sim_time_s": round(result.sim_time_s, 4), "info": result.info, "artefacts": paths,
        "worker": worker_id(), "finished": _now(), "hiwe_version": __version__,
    }


# --- local worker processes (multiprocessing, spawn) ----------------------------------------------------------
def _import_all(imports: list[str]) -> None:
    import importlib

    for m in imports:
        importlib.import_module(m)


def process_main(conn, imports: list[str]) -> None:
    """Body of a local worker process: announce readiness, then run items until told to stop or orphaned."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        _import_all(imports)
        import hiwe.env  # noqa: F401  (load MuJoCo before saying ready)
    except BaseException:  # noqa: BLE001 - reported to the parent, which aborts the run
        try:
            conn.send(("failed", traceback.format_exc()))
        except OSError:
            pass
        return
    cache = WorkerCache()
    conn.send(("ready", worker_id()))
    try:
        while True:
            try:
                item = conn.recv()
            except (EOFError, OSError):
                break  # the parent is gone
            if item is None:
                break
            rec = run_item(item, cache)
            try:
                conn.send(("result", rec))
            except (BrokenPipeError, OSError):
                break
    finally:
        cache.close()


# --- Ray actors ----------------------------------------------------------------------------------------------
class RayWorker:
    """A Ray actor body (wrapped by ``ray.remote`` in :mod:`hiwe.eval.runner`): the same cache and run_item."""

    def __init__(self, imports: list[str], threads: int) -> None:
        for k, v in thread_env(threads).items():
            os.environ.setdefault(k, v)
        os.environ.setdefault("MUJOCO_GL", "egl")
        _import_all(imports)
        self.cache = WorkerCache()

    def ready(self) -> str:
        import hiwe.env  # noqa: F401

        return worker_id()

    def run(self, item: dict) -> dict:
        return run_item(item, self.cache)

    def close(self) -> None:
        self.cache.close()
