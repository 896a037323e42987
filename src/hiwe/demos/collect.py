"""``hiwe collect``: run episodes, keep those the task's own check calls successful, record them as demonstrations.

::

    hiwe collect --task put_block --episodes 20                       # the agent (offline default stages)
    hiwe collect --task put_block --episodes 20 --source reference    # the PRIVILEGED scripted solutions
    hiwe collect --task put_block --episodes 20 --formats lerobot rlbench robomimic

The store (``--output_dir``, default ``outputs/demos``):

- ``collect.json``: the recording settings (source, suite, fps, image size, cameras, grasp mode); a run into a
  store with other settings is refused (its episodes would not be alike);
- ``attempts.jsonl``: one line per episode run, successful or not (task, seed, success, failed stage, reason,
  wall time, frames): the report, and what a resumed run skips;
- ``episodes/<task>/seed_NNNNN/``: each successful episode (:class:`hiwe.demos.episode.Episode`), written to a
  temporary directory and renamed, so a killed run never leaves half an episode;
- one directory per ``--formats`` entry (``lerobot/``, ``rlbench/``, ``robomimic/``), rewritten from the whole store
  at the end of every run (:mod:`hiwe.demos.export`).

Seeds are tried in order from ``--seed_start``; a resumed run skips every seed already attempted for the task and
stops at ``--episodes`` successes or ``--max_attempts`` attempts. Failed episodes are counted and reported, never
written. An exception inside one episode (a bug) is recorded with its traceback and the run goes on.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hiwe.errors import ConfigError
from hiwe.motion.plan_executor import MotionConfig
from hiwe.pipeline import AgentConfig
from hiwe.sim.world import GraspMode

FORMATS = ("lerobot", "rlbench", "robomimic")


@dataclass(frozen=True)
class CollectConfig(AgentConfig):
    """Record successful episodes of one task as demonstrations (resumable; failures counted, never written)."""

    motion: MotionConfig = field(default_factory=lambda: MotionConfig(hold_s=0.25))
    """motion stack; collection holds 0.25 s at each waypoint so the recorded frames see the arm at rest there"""
    suite: str = "hiwe"
    """hiwe | robosuite"""
    task: str = "pick_and_lift"
    """the task (hiwe tasks lists them)"""
    episodes: int = 10
    """successful demonstrations wanted"""
    source: Literal["hiwe", "reference"] = "hiwe"
    """hiwe: the agent with the stages configured; reference: the task's PRIVILEGED scripted solution"""
    seed_start: int = 0
    """first seed tried"""
    max_attempts: int = 0
    """most episodes run for the task in this store, failures included (0: 3 x --episodes)"""
    fps: float = 10.0
    """recording rate, frames per simulated second"""
    image_size: int = 128
    """recorded camera width = height, pixels"""
    cameras: tuple[str, ...] = ()
    """recorded cameras (empty: all the world's)"""
    grasp_mode: GraspMode = "friction"
    """friction | attach"""
    formats: tuple[str, ...] = ("lerobot",)
    """datasets written from the store at the end: lerobot, rlbench, robomimic (none: --formats with no value)"""
    output_dir: str = "outputs/demos"
    """the demonstration store"""
    progress: bool = True
    """show a progress bar"""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.seed_start < 0 or self.max_attempts < 0:
            raise ConfigError(f"--episodes must be >= 1, --seed_start and --max_attempts >= 0; got {self.episodes}, "
                              f"{self.seed_start}, {self.max_attempts}")
        bad = [f for f in self.formats if f not in FORMATS]
        if bad:
            raise ConfigError(f"--formats {' '.join(bad)}: unknown; valid: {', '.join(FORMATS)}")
        if self.source == "hiwe":
            self.check_sections()

    def settings(self) -> dict:
        """What makes the store's episodes alike (checked on resume)."""
        return {"source": self.source, "suite": self.suite, "fps": self.fps, "image_size": self.image_size,
                "cameras": list(self.cameras), "grasp_mode": self.grasp_mode, "hold_s": self.motion.hold_s}


def episode_dir(root: str | Path, task: str, seed: int) -> Path:
    """Where the store keeps ``task``'s episode of ``seed``."""
    return Path(root) / "episodes" / task / f"seed_{seed:05d}"


def read_attempts(root: str | Path) -> list[dict]:
    """The store's attempt records (a torn last line from a killed run is dropped)."""
    file = Path(root) / "attempts.jsonl"
    out = []
    if file.is_file():
        for line in file.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    return out


def stored_episodes(root: str | Path, task: str | None = None) -> list[Path]:
    """Episode directories of the store (of ``task``, or every task), by task then seed."""
    base = Path(root) / "episodes"
    pattern = f"{task}/seed_*" if task else "*/seed_*"
    return sorted(p for p in base.glob(pattern) if (p / "episode.json").is_file())


def _repair_attempts(root: Path) -> None:
    """Rewrite ``attempts.jsonl`` without a torn last line (a killed run's), so that appends start on a new line."""
    file = root / "attempts.jsonl"
    if not file.is_file():
        return
    text = file.read_text()
    good = [json.dumps(a) for a in read_attempts(root)]
    if text != "".join(g + "\n" for g in good):
        tmp = file.with_suffix(".tmp")
        tmp.write_text("".join(g + "\n" for g in good))
        tmp.replace(file)


def _append(root: Path, record: dict) -> None:
    with open(root / "attempts.jsonl", "a") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _artefacts(result, art) -> dict:
    """The agent's own record of an episode: the points it pointed, the plan, the grasps."""
    out: dict = {"pointer_answer": result.info.get("pointer_answer", ""), "plan": result.info.get("plan_text", ""),
                 "grasps": result.info.get("grasps", [])}
    if art.pointed is not None:
        out["points"] = {"camera": art.pointed.camera,
                         "points": {k: v.round(2).tolist() for k, v in art.pointed.points.items()}}
    if art.executed_plan is not None:
        out["executed_plan"] = art.executed_plan.raw_text or str(art.executed_plan)
    return out


class _Runner:
    """Runs one episode of the configured source with a recorder attached."""

    def __init__(self, cfg: CollectConfig) -> None:
        from hiwe.demos.episode import Recorder
        from hiwe.suites import make_env

        self.cfg = cfg
        self.env = make_env(cfg.suite, cfg.task, grasp_mode=cfg.grasp_mode)
        self.recorder = Recorder(self.env.world, fps=cfg.fps, image_size=cfg.image_size,
                                 cameras=cfg.cameras or None)
        self.agent = None
        if cfg.source == "hiwe":
            from hiwe.pipeline import make_agent

            cfg.agent().check_suite(cfg.suite)
            self.agent = make_agent(cfg.agent())

    def run(self, seed: int):
        """(success, attempt fields, Episode or None)."""
        self.recorder.clear()
        if self.agent is not None:
            result, art = self.agent.run_episode(self.env, seed, on_step=self.recorder)
            fields = {"success": result.success, "failed_stage": result.failed_stage,
                      "reason": result.failure_reason, "instruction": result.instruction}
            extra = _artefacts(result, art)
        else:
            from hiwe.tasks.reference import run_reference

            rec = run_reference(self.env, seed, self.cfg.motion, on_step=self.recorder)
            fields = {"success": rec["success"], "failed_stage": rec["failed_stage"], "reason": rec["reason"],
                      "instruction": rec["instruction"]}
            extra = {"plan": rec["plan"], "privileged": "reference solution (reads true object poses)"}
        if not fields["success"]:
            return fields, None
        ep = self.recorder.episode(task=self.cfg.task, seed=seed, instruction=fields["instruction"],
                                   source=self.cfg.source, artefacts=extra)
        return fields, ep

    def close(self) -> None:
        self.recorder.close()
        self.env.close()


def collect(cfg: CollectConfig) -> dict:
    """Collect as ``cfg`` says (resuming the store); returns the report (also ``output_dir/report.json``).

    Raises:
        ConfigError: the store was made with other recording settings.
    """
    from tqdm import tqdm

    root = Path(cfg.output_dir)
    root.mkdir(parents=True, exist_ok=True)
    settings_file = root / "collect.json"
    if settings_file.is_file():
        known = json.loads(settings_file.read_text())
        if known != cfg.settings():
            diff = {k: (known.get(k), v) for k, v in cfg.settings().items() if known.get(k) != v}
            raise ConfigError(f"{root} holds demonstrations recorded with other settings {diff} (store, this run); "
                              "use another --output_dir")
    else:
        settings_file.write_text(json.dumps(cfg.settings(), indent=1))
    for tmp in (root / "episodes" / cfg.task).glob(".tmp-*"):  # a killed run's unfinished episode
        shutil.rmtree(tmp, ignore_errors=True)
    _repair_attempts(root)
    attempts = [a for a in read_attempts(root) if a["task"] == cfg.task]
    tried = {int(a["seed"]) for a in attempts}
    for d in stored_episodes(root, cfg.task):  # killed after the rename, before the attempt line
        seed = int(d.name.split("_")[1])
        if seed not in tried:
            meta = json.loads((d / "episode.json").read_text())
            rec = {"task": cfg.task, "seed": seed, "success": True, "failed_stage": None, "reason": "",
                   "frames": meta["frames"], "wall_s": None, "recovered": True}
            _append(root, rec)
            attempts.append(rec)
            tried.add(seed)
    done = len(stored_episodes(root, cfg.task))
    limit = cfg.max_attempts or 3 * cfg.episodes
    runner = None
    bar = tqdm(total=cfg.episodes, initial=min(done, cfg.episodes), desc=f"collect {cfg.task}", unit="demo",
               disable=not cfg.progress)
    t_run = time.perf_counter()
    seed = cfg.seed_start
    try:
        while done < cfg.episodes and len(attempts) < limit:
            if seed in tried:
                seed += 1
                continue
            runner = runner or _Runner(cfg)
            t0 = time.perf_counter()
            try:
                fields, ep = runner.run(seed)
            except Exception as e:  # noqa: BLE001 - one episode's bug is recorded; the collection goes on
                fields, ep = {"success": False, "failed_stage": "error", "reason": f"{type(e).__name__}: {e}",
                              "traceback": traceback.format_exc()}, None
            rec = {"task": cfg.task, "seed": seed, **fields, "frames": len(ep) if ep else 0,
                   "wall_s": round(time.perf_counter() - t0, 2)}
            if ep is not None:
                tmp = episode_dir(root, cfg.task, seed).with_name(f".tmp-{seed:05d}")
                ep.save(tmp)
                tmp.rename(episode_dir(root, cfg.task, seed))
                done += 1
                bar.update(1)
            _append(root, rec)
            attempts.append(rec)
            tried.add(seed)
            bar.set_postfix(attempts=len(attempts), failed=sum(not a["success"] for a in attempts))
            seed += 1
    finally:
        bar.close()
        if runner is not None:
            runner.close()
    written = {}
    if cfg.formats:
        from hiwe.demos.export import export_store

        written = export_store(root, cfg.formats)
    failures: dict[str, int] = {}
    for a in attempts:
        if not a["success"]:
            failures[a.get("failed_stage") or "task"] = failures.get(a.get("failed_stage") or "task", 0) + 1
    timed = [a["wall_s"] for a in attempts if a.get("wall_s")]
    report = {"task": cfg.task, "source": cfg.source, "episodes": done, "wanted": cfg.episodes,
              "attempts": len(attempts), "failed": sum(not a["success"] for a in attempts),
              "failures_by_stage": failures, "complete": done >= cfg.episodes,
              "this_run_wall_s": round(time.perf_counter() - t_run, 1),
              "episode_wall_s_mean": round(sum(timed) / len(timed), 2) if timed else None,
              "formats": {k: str(v) for k, v in written.items()}, "store": str(root)}
    (root / "report.json").write_text(json.dumps(report, indent=1))
    return report


def cmd_collect(cfg: CollectConfig) -> int:
    """``hiwe collect``: prints the report; exit 1 when fewer demonstrations than wanted were recorded."""
    report = collect(cfg)
    print(f"{report['task']} ({report['source']}): {report['episodes']}/{report['wanted']} demonstrations from "
          f"{report['attempts']} attempts ({report['failed']} failed: {report['failures_by_stage'] or 'none'})")
    for name, path in report["formats"].items():
        print(f"  {name}: {path}")
    print(f"  store: {report['store']}  (report.json, attempts.jsonl)")
    return 0 if report["complete"] else 1
