"""``hiwe`` command line: ``hiwe run`` (one episode), ``hiwe tasks`` (the task list).

Flags are derived from the configuration dataclasses (:mod:`hiwe.config`): ``hiwe run --task put_block --seed 3
--planner.backend rules --hgm.selection random``; ``--config run.yaml`` gives the same tree as YAML.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from hiwe.config import add_arguments, from_args, to_dict  # noqa: E402
from hiwe.errors import ConfigError, HiWEError  # noqa: E402
from hiwe.grasping.hgm import HGMConfig  # noqa: E402
from hiwe.perception.cli import add_point_eval_command  # noqa: E402
from hiwe.pipeline import AgentConfig, MotionConfig, PlannerConfig, PointerConfig  # noqa: E402
from hiwe.planning.cli import add_plan_command  # noqa: E402

STAGE_ORDER = ("observe", "point", "lift", "plan", "grasp", "motion_plan", "motion_execute", "evaluate")


@dataclass
class RunConfig:
    """One episode: the task, its seed, the agent, and what to save."""

    suite: str = field(default="hiwe", metadata={
        "help": "where the task comes from: hiwe (HiWE's own tasks) | robosuite (robosuite's, judged by its "
                "_check_success)"})
    task: str = field(default="pick_and_lift", metadata={
        "help": "task name (hiwe tasks lists them; suite robosuite: Lift, Stack, PickPlaceCan, NutAssemblySquare, "
                "Door)"})
    seed: int = field(default=0, metadata={"help": "episode seed"})
    instruction: str | None = field(default=None, metadata={"help": "your own instruction (overrides the task's)"})
    grasp_mode: str = field(default="friction", metadata={"help": "friction | attach (RLBench's weld-on-close)"})
    video: bool = field(default=True, metadata={"help": "write an mp4 of the front camera"})
    output_dir: str = field(default="outputs", metadata={"help": "where results go"})
    pointer: PointerConfig = field(default_factory=PointerConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    hgm: HGMConfig = field(default_factory=HGMConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)

    def agent(self) -> AgentConfig:
        """The agent part of the configuration."""
        return AgentConfig(pointer=self.pointer, planner=self.planner, hgm=self.hgm, motion=self.motion)


def timing_table(timings: dict[str, float], sim_time: float) -> str:
    """A plain-text table of per-stage wall times (seconds)."""
    rows = [(k, timings[k]) for k in STAGE_ORDER if k in timings]
    rows += [(k, v) for k, v in timings.items() if k not in STAGE_ORDER]
    total = sum(v for _, v in rows)
    w = max(len(k) for k, _ in rows + [("total", 0)])
    lines = [f"{'stage'.ljust(w)}  wall s", f"{'-' * w}  ------"]
    lines += [f"{k.ljust(w)}  {v:6.3f}" for k, v in rows]
    lines += [f"{'total'.ljust(w)}  {total:6.3f}", f"{'simulated'.ljust(w)}  {sim_time:6.3f}"]
    return "\n".join(lines)


def cmd_run(ns: argparse.Namespace) -> int:
    from hiwe.pipeline import HiWEAgent
    from hiwe.suites import make_env
    from hiwe.viz import VideoRecorder, draw_points

    cfg: RunConfig = from_args(RunConfig, ns, ns.config)
    prefix = "" if cfg.suite == "hiwe" else f"{cfg.suite}_"
    out = Path(cfg.output_dir) / f"{prefix}{cfg.task}_seed{cfg.seed}"
    env = make_env(cfg.suite, cfg.task, grasp_mode=cfg.grasp_mode)
    try:
        agent = HiWEAgent(cfg.agent())
        rec = VideoRecorder(fps=20) if cfg.video else None
        print(f"suite {cfg.suite}  task {cfg.task}  seed {cfg.seed}  pointer {cfg.pointer.backend}  planner "
              f"{cfg.planner.backend}  grasp mode {cfg.grasp_mode}", flush=True)
        result, art = agent.run_episode(env, cfg.seed, instruction=cfg.instruction,
                                        on_frame=rec.add if rec else None)
    finally:
        env.close()
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    if art.pointed is not None:
        draw_points(art.observation.cameras[art.pointed.camera], art.pointed).save(out / "points.png")
        paths["points_picture"] = str(out / "points.png")
    if rec is not None and rec.frames:
        paths["video"] = str(rec.save(out / "episode.mp4"))
    record = {
        "task": result.task, "seed": result.seed, "instruction": result.instruction, "success": result.success,
        "failed_stage": result.failed_stage, "failure_reason": result.failure_reason,
        "timings_s": result.timings_s, "sim_time_s": result.sim_time_s, "config": to_dict(cfg),
        "info": result.info, "artefacts": paths,
    }
    (out / "result.json").write_text(json.dumps(record, indent=2, default=float))
    print(f"instruction: {result.instruction}")
    if art.pointed is not None:
        print(f"points ({art.pointed.camera}): {art.pointed.raw_text}")
    if art.plan is not None:
        print("plan:\n  " + art.plan.raw_text.strip().replace("\n", "\n  "))
    print(timing_table(result.timings_s, result.sim_time_s))
    if result.success:
        print("outcome: SUCCESS")
    else:
        stage = result.failed_stage or "task check"
        print(f"outcome: FAILURE at {stage}: {result.failure_reason}")
    print(f"saved: {out / 'result.json'}" + "".join(f", {p}" for p in paths.values()))
    return 0 if result.success else 1


def cmd_tasks(ns: argparse.Namespace) -> int:
    from hiwe.tasks import TASKS

    for name in TASKS.names():
        cls = TASKS.get(name)
        print(name)
        for ins in cls.instructions:
            print(f"    {ins}")
    if ns.render:
        from PIL import Image

        from hiwe.env import TaskEnv

        out = Path(ns.render)
        out.mkdir(parents=True, exist_ok=True)
        for name in TASKS.names():
            env = TaskEnv(name)
            try:
                env.reset(ns.seed)
                path = out / f"{name}.png"
                Image.fromarray(env.world.render_rgb("front")).save(path)
            finally:
                env.close()
            print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hiwe", description="HiWE: point-based zero-shot manipulation in MuJoCo")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one episode", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    run.add_argument("--config", help="YAML file with the same options (flags override it)")
    add_arguments(run, RunConfig)
    run.set_defaults(func=cmd_run)
    tasks = sub.add_parser("tasks", help="list tasks and their instructions")
    tasks.add_argument("--render", metavar="DIR", help="also write a front-camera picture of each task to DIR")
    tasks.add_argument("--seed", type=int, default=0, help="episode seed of the rendered scenes")
    tasks.set_defaults(func=cmd_tasks)
    add_plan_command(sub)  # hiwe plan (hiwe.planning.cli)
    add_point_eval_command(sub)  # hiwe point-eval (hiwe.perception.cli)
    from hiwe.eval.cli import add_parsers as add_eval_parsers

    add_eval_parsers(sub)  # hiwe eval, hiwe report
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hiwe`` command."""
    ns = build_parser().parse_args(argv)
    try:
        return ns.func(ns)
    except (ConfigError, HiWEError) as e:
        print(f"hiwe: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
