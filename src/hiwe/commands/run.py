"""``hiwe run``: one episode on a task, with its result, a picture of the points and a video.

::

    hiwe run --task put_block --seed 3
    hiwe run --task put_block --pointer.backend qwen --pointer.qwen.model ~/ckpt/Qwen2.5-VL-7B-Instruct
    hiwe run --task pick_and_lift --hgm.selection random --hgm.collision_filter False --video False
    hiwe run --task put_block --viz rerun && hiwe view outputs/put_block_seed0     # every stage in 3D, on a timeline
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hiwe.config import to_dict
from hiwe.errors import ConfigError
from hiwe.pipeline import AgentConfig
from hiwe.sim.world import GraspMode

STAGE_ORDER = ("observe", "point", "lift", "plan", "grasp", "motion_plan", "motion_execute", "evaluate")


@dataclass(frozen=True)
class RunConfig(AgentConfig):
    """One episode: the agent (pointer, planner, hgm, motion), the task, its seed, and what to save."""

    suite: str = "hiwe"
    """where the task comes from: hiwe (HiWE's own tasks) | robosuite (robosuite's, judged by its _check_success)"""
    task: str = "pick_and_lift"
    """task name (hiwe tasks lists them; suite robosuite: Lift, Stack, PickPlaceCan, NutAssemblySquare, Door)"""
    seed: int = 0
    """episode seed (>= 0)"""
    instruction: str | None = None
    """your own instruction (overrides the task's)"""
    grasp_mode: GraspMode = "friction"
    """friction (physical grasps) | attach (RLBench's weld-on-close)"""
    video: bool = True
    """write an mp4 of the front camera"""
    output_dir: str = "outputs"
    """where results go (OUTPUT_DIR/<task>_seed<seed>/)"""
    viz: Literal["none", "rerun"] = "none"
    """rerun: also write episode.rrd, every stage and the robot's motion on the simulated-time timeline (hiwe view
    opens it; needs the viz extra)"""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {self.seed}")
        self.check_sections()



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


def cmd_run(cfg: RunConfig) -> int:
    """``hiwe run``: one episode; prints the points, the plan, the timings and the outcome; saves the files."""
    from hiwe.artefacts import episode_record, write_episode_artefacts
    from hiwe.pipeline import make_agent
    from hiwe.suites import make_env
    from hiwe.viz import VideoRecorder

    cfg.agent().check_suite(cfg.suite)
    prefix = "" if cfg.suite == "hiwe" else f"{cfg.suite}_"
    out = Path(cfg.output_dir) / f"{prefix}{cfg.task}_seed{cfg.seed}"
    recording = None
    if cfg.viz == "rerun":
        from hiwe.recording import RRD_FILE, EpisodeRecording

        recording = EpisodeRecording(out / RRD_FILE, out.name)  # MissingDependencyError before the episode runs
    env = make_env(cfg.suite, cfg.task, grasp_mode=cfg.grasp_mode)
    try:
        agent = make_agent(cfg.agent())
        rec = VideoRecorder(fps=20) if cfg.video else None
        print(f"suite {cfg.suite}  task {cfg.task}  seed {cfg.seed}  pointer {cfg.pointer.backend}  planner "
              f"{cfg.planner.backend}  grasp mode {cfg.grasp_mode}", flush=True)
        result, art = agent.run_episode(env, cfg.seed, instruction=cfg.instruction,
                                        on_frame=rec.add if rec else None,
                                        on_step=recording.on_step if recording is not None else None)
        if recording is not None:
            recording.log_episode(result, art)
    finally:
        if recording is not None:
            recording.close()
        env.close()
    paths = write_episode_artefacts(out, art, record=episode_record(result, to_dict(cfg)),
                                    video_frames=rec.frames if rec is not None else None,
                                    written={"recording": str(recording.path)} if recording is not None else None)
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
