"""``hiwe real twin``: the paper's four real-cell tasks on the cell's MuJoCo twin (docs/real-robot.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hiwe.commands.real import piper_planner, real_hgm, sensor_world
from hiwe.errors import ConfigError
from hiwe.perception.config import PointerConfig
from hiwe.planning.config import PlannerConfig
from hiwe.real.execute import RealMotionConfig
from hiwe.real.safety import SafetyLimits


@dataclass(frozen=True)
class RealTwinConfig:
    """The paper's four real-cell tasks on the cell's MuJoCo twin: each episode is the dry run of ``hiwe real run``
    (camera frame, pointer, planner, the arm through its safety limits) executed by the twin (a kinematic arm,
    objects under physics) and judged by the task's check. Pointer ``oracle`` is PRIVILEGED (the twin's masks)."""

    tasks: tuple[str, ...] = ("all",)
    """move_spray_bottle, open_drawer, open_jar, sort_object, or all"""
    groups: int = 3
    """trial groups (the paper: three trials of ten episodes)"""
    episodes: int = 10
    """episodes per trial group (seed 1000 * group + episode)"""
    cell: str = ""
    """a cell file: the twin's camera at its calibrated pose (default: 0.58 m in front of the base, 0.55 m up)"""
    output_dir: str = "outputs/real/twin"
    """results.jsonl (resumed), summary.json, table.md; per episode real_episode.json, commands.jsonl, frames/"""
    video: bool = False
    """write each episode's episode.mp4 (the twin's camera, 10 frames per simulated second)"""
    viz: Literal["none", "rerun"] = "none"
    """rerun: each episode's episode.rrd, as hiwe real run writes it (times: the twin's simulated seconds)"""
    obstacles: bool = True
    """give the planner obstacle points from the sensor-only world (the Piper's self-filter, the table plane)"""
    hgm: bool = True
    """refine each grasp with HGM on the sensor world's arm-free cloud (the Piper's gripper; needs --obstacles)"""
    progress: bool = True
    pointer: PointerConfig = field(default_factory=lambda: PointerConfig(backend="oracle"))
    planner: PlannerConfig = field(default_factory=piper_planner)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    motion: RealMotionConfig = field(default_factory=RealMotionConfig)


def _settings(cfg: RealTwinConfig) -> dict:
    """What the episodes' outcomes depend on (kept beside the results; a resume with other settings is refused)."""
    import dataclasses

    keep = ("cell", "obstacles", "hgm", "pointer", "planner", "safety", "motion")
    return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
            for k, v in ((k, getattr(cfg, k)) for k in keep)}


def cmd_real_twin(cfg: RealTwinConfig) -> int:
    """``hiwe real twin``: 0 when every episode ran (whatever its outcome)."""
    from hiwe.perception.config import make_pointer
    from hiwe.planning.base import make_planner_from_config
    from hiwe.real.calibration import read_cell
    from hiwe.real.twin_eval import run_twin_eval, summarize, table
    from hiwe.real.twin_tasks import TWIN_TASKS

    tasks = tuple(TWIN_TASKS) if tuple(cfg.tasks) == ("all",) else tuple(cfg.tasks)
    unknown = [t for t in tasks if t not in TWIN_TASKS]
    if unknown:
        raise ConfigError(f"--tasks: unknown real-cell tasks {unknown}; known: {', '.join(TWIN_TASKS)} or all")
    if cfg.groups < 1 or cfg.episodes < 1:
        raise ConfigError("--groups and --episodes must be >= 1")
    pose = read_cell(cfg.cell)["T_base_camera"] if cfg.cell else None
    oracle = cfg.pointer.backend == "oracle"
    hgm, world = real_hgm(cfg.hgm, cfg.obstacles), sensor_world(cfg.obstacles)
    try:
        results = run_twin_eval(tasks, cfg.groups, cfg.episodes, cfg.output_dir,
                                (lambda: "oracle") if oracle else (lambda: make_pointer(cfg.pointer)),
                                make_planner_from_config(cfg.planner), progress=cfg.progress, motion=cfg.motion,
                                safety=cfg.safety, T_base_camera=pose, video=cfg.video, viz=cfg.viz, world=world,
                                hgm=hgm, settings=_settings(cfg))
    finally:
        if world is not None:
            world.close()
    results = [r for r in results if r["task"] in tasks]
    summary = summarize(results, cfg.groups)
    label = (f"twin: pointer {cfg.pointer.backend}{' (PRIVILEGED, twin masks)' if oracle else ''}, planner "
             f"{cfg.planner.backend}{' (scripted)' if cfg.planner.backend == 'rules' else ''}, "
             f"{'sensor-only world' if cfg.obstacles else 'no obstacles'}, {'HGM' if cfg.hgm else 'no HGM'}")
    text = table(summary, label)
    out = Path(cfg.output_dir)
    (out / "summary.json").write_text(json.dumps({"label": label, "tasks": summary}, indent=1))
    (out / "table.md").write_text(text + "\n")
    print(text)
    return 0

