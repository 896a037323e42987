"""What an evaluation run is: the matrix (variants x tasks x seed groups x episodes) and its configuration.

**Seeds.** The paper evaluates each task "over 3 seeds": here a *seed group* ``s`` (``0 .. seeds - 1``, shifted by
``seed_start``) holds ``episodes`` episodes ``e = 0 .. episodes - 1``, and episode ``e`` of group ``s`` runs with the
single integer seed

    episode_seed(s, e) = s * SEED_STRIDE + e          (SEED_STRIDE = 10_000, so e < 10_000)

That one seed drives the episode (scene sampling, sensor noise, planner and motion sampling: see
:class:`hiwe.types`), so ``hiwe run --task T --seed <episode_seed>`` with the same agent options replays it. Every
variant of a run (an ablation's rows) sees the same scenes: the seed does not depend on the variant, the task's
scene comes from the task's own sampler, and nothing depends on the worker that runs it or the order of episodes.
A task's success rate for group ``s`` is the fraction of its ``episodes`` episodes that succeed; the table shows the
mean and the sample standard deviation (ddof = 1) of those rates over the groups.

**Keys.** Every episode is stored under ``(config hash, task, seed group, episode)``: the config hash is the
SHA-256 (first 12 hex digits) of the variant's whole agent configuration and the grasp mode as canonical JSON, so
a rerun of the same command finds its episodes done, and a changed option is a new variant.
"""

from __future__ import annotations

import hashlib
import json
import typing
from dataclasses import dataclass
from typing import Literal

from hiwe.config import to_dict
from hiwe.errors import ConfigError
from hiwe.pipeline import AgentConfig
from hiwe.sim.world import GraspMode

SEED_STRIDE = 10_000
Backend = Literal["local", "ray", "inline"]
ArtefactPolicy = Literal["none", "failures", "all"]
BACKENDS: tuple[str, ...] = typing.get_args(Backend)
ARTEFACT_POLICIES: tuple[str, ...] = typing.get_args(ArtefactPolicy)


def episode_seed(seed: int, episode: int) -> int:
    """The integer seed of episode ``episode`` of seed group ``seed`` (see the module docstring)."""
    if not 0 <= episode < SEED_STRIDE:
        raise ConfigError(f"episode index must be in [0, {SEED_STRIDE}), got {episode}")
    if seed < 0:
        raise ConfigError(f"seed group must be >= 0, got {seed}")
    return seed * SEED_STRIDE + episode


def config_hash(agent: AgentConfig | dict, grasp_mode: str = "friction") -> str:
    """First 12 hex digits of the SHA-256 of ``{"agent": <agent configuration>, "world": {"grasp_mode": ...}}`` as
    canonical JSON (everything that changes an episode's outcome besides the task and the seed)."""
    data = {"agent": agent if isinstance(agent, dict) else to_dict(agent), "world": {"grasp_mode": grasp_mode}}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def episode_key(cfg_hash: str, task: str, seed: int, episode: int) -> str:
    """The store key of one episode: ``<config hash>/<task>/<seed group>/<episode>``."""
    return f"{cfg_hash}/{task}/{seed}/{episode}"


@dataclass(frozen=True)
class EvalConfig(AgentConfig):
    """An evaluation run: the agent (pointer, planner, hgm, motion), which tasks, how many seed groups and
    episodes, where and how to run."""

    suite: str = "hiwe"
    """where the tasks come from: hiwe (HiWE's own) | robosuite (robosuite's, judged by its _check_success)"""
    tasks: tuple[str, ...] | None = None
    """task names, or all; unset: the preset's tasks, else all"""
    seeds: int = 3
    """seed groups (the paper's '3 seeds')"""
    episodes: int = 25
    """episodes per task and seed group"""
    seed_start: int = 0
    """first seed group"""
    preset: str | None = None
    """a paper table: main, planner-ablation, hgm-ablation, pointer-ablation (hiwe presets lists them)"""
    variants: tuple[str, ...] | None = None
    """run only these variants of the preset"""
    name: str | None = None
    """row label of this configuration (no preset)"""
    workers: int | None = None
    """parallel workers; unset: the CPU cores here, or the Ray cluster's CPUs"""
    backend: Backend = "local"
    """local (worker processes), ray (a Ray cluster), inline (this process, for debugging)"""
    address: str | None = None
    """Ray address as ray.init takes it (auto, host:port, ray://...); unset: start a local Ray"""
    output_dir: str = "outputs/eval"
    """run directory (results.jsonl, artefacts, report)"""
    timeout_s: float = 900.0
    """an episode running longer is killed and recorded as a timeout (0 = never)"""
    threads_per_worker: int = 0
    """BLAS / llvmpipe threads per worker (0 = CPU cores // workers)"""
    artefacts: ArtefactPolicy = "failures"
    """save the points picture (and video) of: none, failures, all"""
    video: bool = False
    """also save an mp4 of the front camera (slower)"""
    viz: Literal["none", "rerun"] = "none"
    """rerun: also save each kept episode's Rerun recording (episode.rrd beside its pictures; hiwe view opens them)"""
    retry_errors: bool = False
    """rerun stored episodes whose outcome is an error (exception, crash, timeout)"""
    grasp_mode: GraspMode = "friction"
    """friction (physical grasps) | attach (RLBench's weld-on-close)"""
    imports: tuple[str, ...] = ()
    """modules every worker imports first (they register third-party backends)"""

    def __post_init__(self) -> None:
        if self.seeds < 1 or self.episodes < 1:
            raise ConfigError(f"--seeds and --episodes must be >= 1, got {self.seeds} and {self.episodes}")
        if self.episodes > SEED_STRIDE:
            raise ConfigError(f"--episodes: at most {SEED_STRIDE} episodes per seed group, got {self.episodes}")
        if self.seed_start < 0:
            raise ConfigError(f"--seed_start must be >= 0, got {self.seed_start}")
        if self.backend not in BACKENDS:
            raise ConfigError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {self.workers}")
        if self.artefacts not in ARTEFACT_POLICIES:
            raise ConfigError(f"artefacts must be one of {ARTEFACT_POLICIES}, got {self.artefacts!r}")
        from hiwe.sim.world import GRASP_MODES

        if self.grasp_mode not in GRASP_MODES:
            raise ConfigError(f"grasp_mode must be one of {GRASP_MODES}, got {self.grasp_mode!r}")
        from hiwe.suites import SUITES

        SUITES.get(self.suite)  # UnknownNameError lists the suites
        if self.timeout_s < 0 or self.threads_per_worker < 0:
            raise ConfigError("--timeout_s and --threads_per_worker must be >= 0")
        if self.viz == "rerun":
            from hiwe.recording import require_rerun

            require_rerun()  # MissingDependencyError before any episode runs
    def seed_groups(self) -> list[int]:
        """The seed groups of the run."""
        return list(range(self.seed_start, self.seed_start + self.seeds))
