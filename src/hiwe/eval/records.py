"""What passes between the runner, its workers and the store: a work item in, an episode record out.

Both are frozen dataclasses that pickle to any backend's worker (local process, Ray actor). A record becomes one
line of ``results.jsonl`` through :meth:`EpisodeRecord.to_json` and comes back through
:meth:`EpisodeRecord.from_json`; the JSON keys (and their order) are those of every stored run, so older runs keep
resuming and reporting.

This module imports nothing heavy: a worker sets its thread limits before numpy and MuJoCo load.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from hiwe.errors import CONFIG, CRASH, ERROR, TIMEOUT

#: failed_stage values that make an episode's outcome ``error`` (not pipeline stages, nor the task check)
ERROR_STAGES = (CONFIG, ERROR, CRASH, TIMEOUT)


@dataclass(frozen=True)
class EpisodeItem:
    """One episode of an evaluation matrix, as the runner hands it to a worker.

    Attributes:
        key: the store key (:func:`hiwe.eval.config.episode_key`).
        variant: the variant's row label.
        config_hash: the variant's configuration hash.
        agent: the agent configuration as plain data (:func:`hiwe.config.to_dict` of an ``AgentConfig``).
        task: task name.
        seed: seed group.
        episode: episode index within the seed group.
        episode_seed: the seed the episode is reset from (:func:`hiwe.eval.config.episode_seed`).
        grasp_mode: ``friction`` | ``attach``.
        suite: where the task comes from (``hiwe``, ``robosuite``).
        artefacts: which episodes save a points picture (and video): ``none`` | ``failures`` | ``all``.
        video: also save an mp4 of the front camera.
        viz: ``rerun``: also save the episode's Rerun recording (``none``: not).
        artefact_dir: the directory artefacts go under ("" = none are saved).
    """

    key: str
    variant: str
    config_hash: str
    agent: dict
    task: str
    seed: int
    episode: int
    episode_seed: int
    grasp_mode: str = "friction"
    suite: str = "hiwe"
    artefacts: str = "none"
    video: bool = False
    artefact_dir: str = ""
    viz: str = "none"

    @property
    def env_key(self) -> tuple[str, str, str]:
        """(task, grasp_mode, suite): what a worker builds an environment for."""
        return self.task, self.grasp_mode, self.suite

    def record_config(self) -> dict:
        """The ``config`` a record of this episode stores (the agent, the world, the task and the seeds)."""
        return {"agent": self.agent, "world": {"grasp_mode": self.grasp_mode}, "task": self.task,
                "suite": self.suite, "seed": self.seed, "episode": self.episode, "episode_seed": self.episode_seed}


@dataclass(frozen=True)
class EpisodeRecord:
    """The stored record of one episode (one line of ``results.jsonl``).

    Attributes:
        key, variant, config_hash, task, seed, episode, episode_seed: as in the :class:`EpisodeItem`.
        config: :meth:`EpisodeItem.record_config`.
        outcome: ``success`` | ``failure`` (a pipeline stage or the task check failed) | ``error`` (a stage in
            :data:`ERROR_STAGES`: configuration, bug, crash, timeout).
        success: the episode succeeded.
        failed_stage: :attr:`hiwe.errors.Failure.failed_stage` (None on success or when the task check alone failed).
        failure_reason: :attr:`hiwe.errors.Failure.reason` ("" on success).
        instruction: the instruction used ("" when the episode did not run).
        timings_s: stage -> wall seconds.
        wall_s: wall time of the episode in its worker, seconds (from dispatch for a crash or timeout).
        sim_time_s: simulated seconds executed.
        info: task-specific details (``EpisodeResult.info``).
        artefacts: artefact name -> path (``points_picture``, ``video``).
        worker: ``host:pid`` of the worker (the host alone when the pid is unknown).
        finished: ISO 8601 UTC time the record was made.
        hiwe_version: the package version that made it.
        traceback: the last frames of the traceback of an error ("" otherwise; not stored when empty).
        error_type: :attr:`hiwe.errors.Failure.error_type` of a failed episode (the exception's class name,
            ``task_check``, ``WorkerCrash``-like names of the backend); "" on success and not stored then. Older
            runs lack the key.
    """

    key: str
    variant: str
    config_hash: str
    task: str
    seed: int
    episode: int
    episode_seed: int
    config: dict
    outcome: str
    success: bool
    failed_stage: str | None
    failure_reason: str
    instruction: str
    timings_s: dict
    wall_s: float
    sim_time_s: float
    info: dict
    artefacts: dict
    worker: str
    finished: str
    hiwe_version: str
    traceback: str = ""
    error_type: str = ""

    def to_json(self) -> dict[str, Any]:
        """The record as the store writes it: the fields in order, ``traceback`` only when there is one."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        for optional in ("traceback", "error_type"):
            if not out[optional]:
                del out[optional]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EpisodeRecord:
        """A record from a stored line (:meth:`to_json`'s output); keys it does not know are ignored.

        Raises:
            TypeError: a field other than ``traceback`` and ``error_type`` is missing.
        """
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})
