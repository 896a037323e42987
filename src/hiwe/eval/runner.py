"""The evaluation runner: the matrix of episodes, resumed from the store, run by local processes or Ray.

>>> from hiwe.eval import EvalConfig, run_eval                     # doctest: +SKIP
>>> run = run_eval(EvalConfig(tasks=("put_block",), seeds=3, episodes=25, workers=2, output="outputs/eval"))

Order: episodes are dispatched by task, then variant, seed group and episode, so that each worker keeps building
on the environment it has. Results never depend on that order nor on the number of workers: each episode is reset
from its own seed (:mod:`hiwe.eval.config`). What the store already holds is skipped, so the same command resumes a
killed run: no finished episode is lost or rerun, and an episode that was running when the run died is run again.

Failures never stop a run: an exception in an episode is recorded by the worker (:func:`hiwe.eval.worker.run_item`);
a worker process that dies (``crash``) or overruns ``timeout_s`` (``timeout``, killed) is recorded by the runner and
replaced. Only a worker that cannot start at all (its ``imports`` fail) aborts the run, before any episode.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from multiprocessing.connection import wait as mp_wait
from pathlib import Path

from hiwe.config import to_dict
from hiwe.errors import ConfigError, MissingDependencyError
from hiwe.eval.config import EvalConfig, episode_key, episode_seed
from hiwe.eval.presets import Variant, resolve_tasks, resolve_variants
from hiwe.eval.store import ResultStore, to_jsonable
from hiwe.eval.worker import WorkerCache, error_record, process_main, run_item, thread_env

STARTUP_TIMEOUT_S = 300.0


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


def work_items(cfg: EvalConfig, variants: list[Variant], tasks: list[str]) -> list[dict]:
    """Every episode of the run as a plain, picklable work item, in dispatch order (task, variant, seed, episode)."""
    artefact_dir = str(Path(cfg.output) / "artefacts")
    items = []
    for task in tasks:
        for v in variants:
            agent, h = to_dict(v.agent), v.config_hash
            for s in cfg.seed_groups():
                for e in range(cfg.episodes):
                    items.append({
                        "key": episode_key(h, task, s, e), "variant": v.name, "config_hash": h, "agent": agent,
                        "task": task, "seed": s, "episode": e, "episode_seed": episode_seed(s, e),
                        "grasp_mode": v.grasp_mode, "suite": cfg.suite,
                        "artefacts": cfg.artefacts, "video": cfg.video, "artefact_dir": artefact_dir,
                    })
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
    with ResultStore(cfg.output) as store:
        def todo(it: dict) -> bool:
            rec = store.records.get(it["key"])
            return rec is None or (cfg.retry_errors and rec.get("outcome") == "error")

        pending = [it for it in items if todo(it)]
        n_workers = ran = 0
        broken: dict[str, tuple[str, str]] = {}  # config hash -> (variant, configuration error)
        if pending:
            _write_manifest(cfg, variants, tasks, len(items), len(pending))
            runner, n_workers = _backend(cfg, len(pending))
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
                with closing(runner(pending, lambda it: it["config_hash"] in broken)) as stream:
                    for rec in stream:
                        if rec.get("failed_stage") == "config":
                            if rec["config_hash"] in broken:
                                continue  # another worker met the same error
                            broken[rec["config_hash"]] = (rec["variant"], rec["failure_reason"])
                            msg = (f"hiwe eval: variant {rec['variant']!r} cannot run: {rec['failure_reason']}; "
                                   "its episodes are skipped")
                            if bar is not None:
                                bar.write(msg, file=sys.stderr)
                            else:
                                log(msg)
                            continue
                        store.append(rec)
                        ran += 1
                        counts["ok" if rec["success"] else ("err" if rec["outcome"] == "error" else "fail")] += 1
                        if bar is not None:
                            bar.set_postfix(counts, refresh=False)
                            bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
        else:
            log(f"hiwe eval: all {len(items)} episodes are in {store.path} already")
        records = [store.records[it["key"]] for it in items if it["key"] in store.records]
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
    path = Path(cfg.output) / "runs.jsonl"
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(to_jsonable(entry)) + "\n")


Skip = Callable[[dict], bool]


def _backend(cfg: EvalConfig, n_pending: int) -> tuple[Callable[[list[dict], Skip], Iterator[dict]], int]:
    """(run(items, skip) -> records, workers). ``skip(item)`` is asked just before an item would be dispatched."""
    imports = list(cfg.imports)
    if cfg.backend == "inline":
        return (lambda items, skip: _run_inline(items, skip, imports)), 1
    if cfg.backend == "local":
        n = min(cfg.workers or os.cpu_count() or 1, n_pending)
        threads = cfg.threads_per_worker or max(1, (os.cpu_count() or 1) // n)
        return (lambda items, skip: _run_local(items, skip, n, threads, cfg.timeout_s, imports)), n
    if cfg.backend == "ray":
        ray = _import_ray()
        started = not ray.is_initialized()
        if started:
            ray.init(address=cfg.address, include_dashboard=False, log_to_driver=False)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        n = min(cfg.workers or cpus, n_pending)
        threads = cfg.threads_per_worker or 1

        def run(items: list[dict], skip: Skip) -> Iterator[dict]:
            try:
                yield from _run_ray(items, skip, n, threads, cfg.timeout_s, imports)
            finally:
                if started:
                    ray.shutdown()

        return run, n
    raise ConfigError(f"unknown backend {cfg.backend!r}")


def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise MissingDependencyError(f"the ray backend needs Ray: pip install 'hiwe[eval]' ({e})") from None
    return ray


# --- inline ---------------------------------------------------------------------------------------------------
def _run_inline(items: list[dict], skip: Skip, imports: list[str]) -> Iterator[dict]:
    import importlib

    for m in imports:
        importlib.import_module(m)
    cache = WorkerCache()
    try:
        for it in items:
            if not skip(it):
                yield run_item(it, cache)
    finally:
        cache.close()


# --- local processes ------------------------------------------------------------------------------------------
@contextmanager
def _environ(extra: dict[str, str]):
    old = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Proc:
    """One local worker process and the item it is running."""

    def __init__(self, ctx, imports: list[str], threads: int) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        # Thread limits must be in the environment before the child imports numpy / creates a GL context.
        with _environ(thread_env(threads) | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}):
            self.proc = ctx.Process(target=process_main, args=(child, imports), daemon=True, name="hiwe-eval-worker")
            self.proc.start()
        child.close()
        self.item: dict | None = None
        self.t0 = 0.0
        self.ident = f"pid {self.proc.pid}"

    def wait_ready(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                self.kill()
                raise ConfigError(f"an evaluation worker did not start within {timeout:.0f} s")
            if self.conn.poll(min(left, 1.0)):
                try:
                    kind, payload = self.conn.recv()
                except (EOFError, OSError):
                    kind, payload = "failed", f"it exited with code {self.proc.exitcode}"
                if kind == "ready":
                    self.ident = payload
                    return
                self.kill()
                raise ConfigError(f"an evaluation worker could not start:\n{payload}")
            if not self.proc.is_alive() and not self.conn.poll():
                raise ConfigError(f"an evaluation worker died while starting (exit code {self.proc.exitcode})")

    def send(self, item: dict) -> None:
        self.item, self.t0 = item, time.monotonic()
        self.conn.send(item)

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(10)
        self.conn.close()

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(5)
        self.kill()


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _run_local(items: list[dict], skip: Skip, n: int, threads: int, timeout_s: float,
               imports: list[str]) -> Iterator[dict]:
    ctx = mp.get_context("spawn")
    procs: list[_Proc] = []
    try:
        procs = [_Proc(ctx, imports, threads) for _ in range(n)]
        for p in procs:
            p.wait_ready(STARTUP_TIMEOUT_S)
        queue = deque(items)
        idle = list(procs)

        def replace(p: _Proc) -> None:
            p.kill()
            procs.remove(p)
            if queue:
                q = _Proc(ctx, imports, threads)
                procs.append(q)
                q.wait_ready(STARTUP_TIMEOUT_S)
                idle.append(q)

        while queue or any(p.item is not None for p in procs):
            while idle and queue:
                item = queue.popleft()
                if not skip(item):
                    idle.pop().send(item)
            busy = [p for p in procs if p.item is not None]
            if not busy:
                continue  # the rest of the queue was skipped
            waitables: dict = {}
            for p in busy:
                waitables[p.conn] = p
                waitables[p.proc.sentinel] = p
            wait_s = None
            if timeout_s > 0 and busy:
                wait_s = max(0.0, min(p.t0 + timeout_s for p in busy) - time.monotonic()) + 0.01
            ready = mp_wait(list(waitables), wait_s)
            seen: set[int] = set()
            for obj in ready:
                p = waitables[obj]
                if id(p) in seen or p.item is None:
                    continue
                seen.add(id(p))
                msg = None
                if p.conn.poll():
                    try:
                        msg = p.conn.recv()
                    except (EOFError, OSError):
                        msg = None
                if msg is not None and msg[0] == "result":
                    p.item = None
                    idle.append(p)
                    yield msg[1]
                    continue
                p.proc.join(5)
                item, wall = p.item, time.monotonic() - p.t0
                p.item = None
                yield error_record(item, "crash", f"worker process {p.ident} died during the episode "
                                   f"({_exit_text(p.proc.exitcode)})", wall_s=wall, worker=p.ident)
                replace(p)
            if timeout_s > 0:
                now = time.monotonic()
                for p in [p for p in procs if p.item is not None and now - p.t0 > timeout_s]:
                    item, wall = p.item, now - p.t0
                    p.item = None
                    p.kill()
                    yield error_record(item, "timeout", f"the episode ran past timeout_s = {timeout_s:g} s and its "
                                       f"worker ({p.ident}) was killed", wall_s=wall, worker=p.ident)
                    replace(p)
    finally:
        for p in procs:
            if p.item is None:
                p.stop()
            else:
                p.kill()


# --- Ray ------------------------------------------------------------------------------------------------------
def _run_ray(items: list[dict], skip: Skip, n: int, threads: int, timeout_s: float,
             imports: list[str]) -> Iterator[dict]:
    import ray

    from hiwe.eval.worker import RayWorker

    actor_cls = ray.remote(num_cpus=1, max_restarts=0)(RayWorker)

    def new_actors(k: int) -> list:
        actors = [actor_cls.remote(imports, threads) for _ in range(k)]
        try:  # they start in parallel
            idents = ray.get([a.ready.remote() for a in actors], timeout=STARTUP_TIMEOUT_S)
        except Exception as e:  # noqa: BLE001 - any start failure aborts the run with its cause
            for a in actors:
                ray.kill(a)
            raise ConfigError(f"a Ray evaluation worker could not start: {e}") from None
        return list(zip(actors, idents))

    def new_actor():
        return new_actors(1)[0]

    idle = new_actors(n)
    queue = deque(items)
    running: dict = {}  # ObjectRef -> (actor, ident, item, t0)
    try:
        while queue or running:
            while idle and queue:
                item = queue.popleft()
                if skip(item):
                    continue
                a, ident = idle.pop()
                running[a.run.remote(item)] = (a, ident, item, time.monotonic())
            if not running:
                continue  # the rest of the queue was skipped
            wait_s = None
            if timeout_s > 0:
                wait_s = max(0.0, min(v[3] + timeout_s for v in running.values()) - time.monotonic()) + 0.01
            done, _ = ray.wait(list(running), num_returns=1, timeout=wait_s)
            for ref in done:
                a, ident, item, t0 = running.pop(ref)
                try:
                    rec = ray.get(ref)
                except ray.exceptions.RayActorError as e:
                    yield error_record(item, "crash", f"Ray worker {ident} died during the episode: "
                                       f"{str(e).splitlines()[0]}", wall_s=time.monotonic() - t0, worker=ident)
                    ray.kill(a)
                    if queue:
                        idle.append(new_actor())
                    continue
                except Exception as e:  # noqa: BLE001 - a Ray-level failure of one task is that episode's error
                    rec = error_record(item, "error", f"{type(e).__name__}: {str(e).splitlines()[0]}",
                                       wall_s=time.monotonic() - t0, worker=ident)
                idle.append((a, ident))
                yield rec
            if timeout_s > 0:
                now = time.monotonic()
                for ref, (a, ident, item, t0) in list(running.items()):
                    if now - t0 > timeout_s:
                        del running[ref]
                        ray.kill(a)
                        yield error_record(item, "timeout", f"the episode ran past timeout_s = {timeout_s:g} s and "
                                           f"its Ray worker ({ident}) was killed", wall_s=now - t0, worker=ident)
                        if queue:
                            idle.append(new_actor())
    finally:
        for a, _ in idle:
            ray.kill(a)
        for a, *_ in running.values():
            ray.kill(a)
