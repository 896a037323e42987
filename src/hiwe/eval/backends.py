"""Where episodes run: one :class:`ExecutionBackend` interface, chosen by ``EvalConfig.backend``.

- ``local`` (the default; :class:`LocalBackend`): a `pebble <https://pypi.org/project/Pebble/>`_ process pool
  (``spawn`` context) with a per-episode timeout; a worker that dies or overruns is replaced by the pool.
- ``ray`` (:class:`RayBackend`): one Ray actor per worker on a Ray cluster (``pip install 'hiwe[eval]'``).
- ``inline`` (:class:`InlineBackend`): this process, one episode after the other (for debugging).

Every backend runs :func:`hiwe.eval.worker.run_item` on each item and yields an
:class:`~hiwe.eval.records.EpisodeRecord` per item it runs, in completion order. The pools share one dispatch loop
(:meth:`_PoolBackend.run`): at most ``workers`` items in flight, each asked ``skip(item)`` just before it would be
dispatched, so that a run can stop feeding a variant whose configuration failed. A worker that dies during an
episode yields a ``crash`` record, one that overruns ``timeout_s`` is killed and yields a ``timeout`` record; only
a worker that cannot start at all (its ``imports`` fail) raises, before any episode.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing as mp
import os
import signal
import socket
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

from hiwe.errors import CRASH, ERROR, TIMEOUT, ConfigError, Failure, MissingDependencyError, UnknownNameError
from hiwe.eval.records import EpisodeItem, EpisodeRecord
from hiwe.eval.worker import (
    RayWorker,
    WorkerCache,
    error_record,
    import_modules,
    process_init,
    process_ready,
    process_run,
    run_item,
    thread_env,
)

STARTUP_TIMEOUT_S = 300.0

#: asked just before an item would be dispatched; True skips it
Skip = Callable[[EpisodeItem], bool]


class ExecutionBackend(ABC):
    """Runs work items and yields their records. Use as a context manager (:meth:`close` on exit).

    Attributes:
        workers: how many episodes run at once.
    """

    workers: int = 1

    @abstractmethod
    def run(self, items: Sequence[EpisodeItem], skip: Skip) -> Iterator[EpisodeRecord]:
        """Run every item that ``skip`` does not skip; yield one record per item run, in completion order.

        Raises:
            ConfigError: a worker could not start.
        """

    def close(self) -> None:
        """Release what the backend holds beyond a run (e.g. a Ray instance it started)."""
        return None

    def __enter__(self) -> ExecutionBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class InlineBackend(ExecutionBackend):
    """This process, one episode after the other (no timeout, no crash isolation: for debugging)."""

    def __init__(self, imports: Sequence[str] = ()) -> None:
        self.imports = tuple(imports)
        self.workers = 1

    def run(self, items: Sequence[EpisodeItem], skip: Skip) -> Iterator[EpisodeRecord]:
        import_modules(self.imports)
        cache = WorkerCache()
        try:
            for it in items:
                if not skip(it):
                    yield run_item(it, cache)
        finally:
            cache.close()


def _timeout_failure(timeout_s: float, whose: str) -> Failure:
    return Failure(TIMEOUT, "TimeoutError", f"the episode ran past timeout_s = {timeout_s:g} s and {whose} was killed")


def _first_line(e: BaseException) -> str:
    return str(e).splitlines()[0]


class _PoolBackend(ExecutionBackend):
    """A pool of ``workers`` workers fed by one dispatch loop; subclasses say how to start, submit, wait, collect."""

    def __init__(self, workers: int, threads: int, timeout_s: float, imports: Sequence[str]) -> None:
        self.workers, self.threads, self.timeout_s, self.imports = workers, threads, timeout_s, list(imports)

    def run(self, items: Sequence[EpisodeItem], skip: Skip) -> Iterator[EpisodeRecord]:
        running: dict[Any, tuple[EpisodeItem, float]] = {}  # handle -> (item, dispatch time)
        self._start()
        try:
            queue = deque(items)
            while queue or running:
                while queue and len(running) < self.workers:
                    item = queue.popleft()
                    if not skip(item):
                        running[self._submit(item)] = (item, time.monotonic())
                if not running:
                    continue  # the rest of the queue was skipped
                for handle in self._wait(running):
                    item, t0 = running.pop(handle)
                    yield self._collect(handle, item, time.monotonic() - t0)
        finally:
            self._stop(list(running))

    @abstractmethod
    def _start(self) -> None:
        """Start the workers; raise ConfigError when one cannot start."""

    @abstractmethod
    def _submit(self, item: EpisodeItem) -> Any:
        """Hand ``item`` to a free worker; return its handle."""

    @abstractmethod
    def _wait(self, running: dict[Any, tuple[EpisodeItem, float]]) -> list:
        """Block until at least one handle is finished or overdue; return those handles."""

    @abstractmethod
    def _collect(self, handle: Any, item: EpisodeItem, wall_s: float) -> EpisodeRecord:
        """The record of a finished or overdue handle (a crash, timeout or error record when it did not end well)."""

    @abstractmethod
    def _stop(self, running: list) -> None:
        """Stop every worker (those still running ``running`` are killed)."""


# --- local processes (pebble) ---------------------------------------------------------------------------------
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


def _exit_text(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class LocalBackend(_PoolBackend):
    """Worker processes on this machine: a ``pebble.ProcessPool`` (``spawn``), one process per worker.

    Thread limits (:func:`~hiwe.eval.worker.thread_env`) and ``MUJOCO_GL`` are in this process's environment while
    the pool runs, so that every worker, replacements included, starts with them before it imports numpy or
    creates a GL context.
    """

    def _start(self) -> None:
        from pebble import ProcessPool

        self._stack = ExitStack()
        self._stack.enter_context(_environ(thread_env(self.threads)
                                           | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}))
        self._pool = ProcessPool(max_workers=self.workers, initializer=process_init, initargs=(self.imports,),
                                 context=mp.get_context("spawn"))
        probes = [self._pool.schedule(process_ready) for _ in range(self.workers)]
        done, not_done = concurrent.futures.wait(probes, timeout=STARTUP_TIMEOUT_S)
        if not_done:
            self._stop([])
            raise ConfigError(f"an evaluation worker did not start within {STARTUP_TIMEOUT_S:.0f} s")
        for f in probes:
            if f.exception() is not None:
                self._stop([])
                raise ConfigError(f"an evaluation worker could not start:\n{f.exception()}")

    def _submit(self, item: EpisodeItem) -> Any:
        return self._pool.schedule(process_run, args=(item,), timeout=self.timeout_s or None)

    def _wait(self, running: dict) -> list:
        return list(concurrent.futures.wait(list(running), return_when=concurrent.futures.FIRST_COMPLETED).done)

    def _collect(self, handle: Any, item: EpisodeItem, wall_s: float) -> EpisodeRecord:
        from pebble import ProcessExpired

        host = socket.gethostname()
        try:
            return handle.result()
        except TimeoutError:
            return error_record(item, _timeout_failure(self.timeout_s, "its worker process"), wall_s=wall_s,
                                worker=host)
        except ProcessExpired as e:
            ident = f"{host}:{e.pid}"
            return error_record(item, Failure(CRASH, type(e).__name__, f"worker process {ident} died during the "
                                              f"episode ({_exit_text(e.exitcode)})"), wall_s=wall_s, worker=ident)
        except Exception as e:  # noqa: BLE001 - a pool-level failure of one task is that episode's error
            return error_record(item, Failure(ERROR, type(e).__name__, _first_line(e)), wall_s=wall_s, worker=host)

    def _stop(self, running: list) -> None:
        pool, self._pool = getattr(self, "_pool", None), None
        if pool is not None:
            pool.stop()
            pool.join(10)
        self._stack.close()


# --- Ray ------------------------------------------------------------------------------------------------------
def _import_ray():
    try:
        import ray
    except ImportError as e:
        raise MissingDependencyError(f"the ray backend needs Ray: pip install 'hiwe[eval]' ({e})") from None
    return ray


class RayBackend(_PoolBackend):
    """One Ray actor per worker (``num_cpus=1``, never restarted: a dead actor is replaced by a new one).

    Args:
        address: as ``ray.init`` takes it; a Ray instance is started (and shut down by :meth:`close`) only when
            none is initialised in this process.
        workers: actors; None = the cluster's CPUs. At most ``n_pending``.
    """

    def __init__(self, address: str | None, workers: int | None, n_pending: int, threads: int, timeout_s: float,
                 imports: Sequence[str]) -> None:
        self.ray = ray = _import_ray()
        self._started = not ray.is_initialized()
        if self._started:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        super().__init__(min(workers or cpus, n_pending), threads, timeout_s, imports)
        self._idle: list[tuple[Any, str]] = []  # (actor, ident)
        self._actors: dict[Any, tuple[Any, str]] = {}  # ObjectRef -> (actor, ident)

    def _new_actors(self, k: int) -> list[tuple[Any, str]]:
        ray = self.ray
        actor_cls = ray.remote(num_cpus=1, max_restarts=0)(RayWorker)
        actors = [actor_cls.remote(self.imports, self.threads) for _ in range(k)]
        try:  # they start in parallel
            idents = ray.get([a.ready.remote() for a in actors], timeout=STARTUP_TIMEOUT_S)
        except Exception as e:  # noqa: BLE001 - any start failure aborts the run with its cause
            for a in actors:
                ray.kill(a)
            raise ConfigError(f"a Ray evaluation worker could not start: {e}") from None
        return list(zip(actors, idents))

    def _start(self) -> None:
        self._idle = self._new_actors(self.workers)

    def _submit(self, item: EpisodeItem) -> Any:
        actor, ident = self._idle.pop() if self._idle else self._new_actors(1)[0]  # a dead one's replacement
        ref = actor.run.remote(item)
        self._actors[ref] = (actor, ident)
        return ref

    def _wait(self, running: dict) -> list:
        wait_s = None
        if self.timeout_s > 0:
            wait_s = max(0.0, min(t0 + self.timeout_s for _, t0 in running.values()) - time.monotonic()) + 0.01
        done, _ = self.ray.wait(list(running), num_returns=1, timeout=wait_s)
        now = time.monotonic()
        overdue = [r for r, (_, t0) in running.items()
                   if self.timeout_s > 0 and now - t0 > self.timeout_s and r not in done]
        return list(done) + overdue

    def _collect(self, handle: Any, item: EpisodeItem, wall_s: float) -> EpisodeRecord:
        ray = self.ray
        actor, ident = self._actors.pop(handle)
        if not ray.wait([handle], timeout=0)[0]:  # overdue
            ray.kill(actor)
            return error_record(item, _timeout_failure(self.timeout_s, f"its Ray worker ({ident})"), wall_s=wall_s,
                                worker=ident)
        try:
            rec = ray.get(handle)
        except ray.exceptions.RayActorError as e:
            ray.kill(actor)
            return error_record(item, Failure(CRASH, type(e).__name__, f"Ray worker {ident} died during the episode: "
                                              f"{_first_line(e)}"), wall_s=wall_s, worker=ident)
        except Exception as e:  # noqa: BLE001 - a Ray-level failure of one task is that episode's error
            rec = error_record(item, Failure(ERROR, type(e).__name__, _first_line(e)), wall_s=wall_s, worker=ident)
        self._idle.append((actor, ident))
        return rec

    def _stop(self, running: list) -> None:
        for a, _ in self._idle:
            self.ray.kill(a)
        for ref in running:
            self.ray.kill(self._actors.pop(ref)[0])
        self._idle = []

    def close(self) -> None:
        if self._started:
            self.ray.shutdown()
            self._started = False


def make_backend(cfg: Any, n_pending: int) -> ExecutionBackend:
    """The backend ``cfg`` (an :class:`~hiwe.eval.config.EvalConfig`) names, sized for ``n_pending`` episodes.

    Raises:
        UnknownNameError: an unknown backend.
        MissingDependencyError: ``ray`` without Ray installed.
    """
    imports = list(cfg.imports)
    if cfg.backend not in BACKENDS:
        raise UnknownNameError("backend", cfg.backend, list(BACKENDS))
    return BACKENDS[cfg.backend](cfg, n_pending, imports)


def _local(cfg: Any, n_pending: int, imports: list[str]) -> ExecutionBackend:
    n = min(cfg.workers or os.cpu_count() or 1, n_pending)
    return LocalBackend(n, cfg.threads_per_worker or max(1, (os.cpu_count() or 1) // n), cfg.timeout_s, imports)


#: backend name -> factory(cfg, n_pending, imports)
BACKENDS: dict[str, Callable[[Any, int, list[str]], ExecutionBackend]] = {
    "inline": lambda cfg, n_pending, imports: InlineBackend(imports),
    "local": _local,
    "ray": lambda cfg, n_pending, imports: RayBackend(cfg.address, cfg.workers, n_pending,
                                                      cfg.threads_per_worker or 1, cfg.timeout_s, imports),
}
