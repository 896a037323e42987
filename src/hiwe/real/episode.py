"""One episode on the real cell: camera frame -> pointer -> lifting -> planner -> the arm, through its safety limits.

The stages are HiWE's own (any pointer and planner backend); what differs from simulation is what they read: the
camera's frame (RGB, depth, K and the calibrated pose, no segmentation), the arm's measured joints and gripper,
and nothing else. With a :class:`~hiwe.real.world.RealWorld` the scene description has obstacle points (the
simulation's sensor-only world model with the Piper's own model removing the arm from the cloud), HGM can refine
the plan's grasps on its cloud, and the arm's links (on free-space moves also its gripper and the object it
carries) are checked against its cloud above the table (:mod:`hiwe.real.collision`; a free-space move re-planned
around it, a linear one refused). The motion is
:func:`hiwe.real.execute.execute_plan`: every waypoint checked against the safety box and every joint command
against the guard; with a dry-run SDK (:class:`~hiwe.real.twin.TwinSDK` in the commands) nothing moves and the
command stream is written instead.

Frames: the arm's base frame is the world frame (the calibration's ``T_base_camera`` is the frames' pose).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import HiWEError, NotApprovedError, failure_from_exception
from hiwe.geometry.lifting import lift_scene
from hiwe.real.execute import RealMotionConfig, prepare_plan, send_plan
from hiwe.real.piper import PiperArm
from hiwe.types import Observation, Workspace


@dataclass
class RealEpisode:
    """What one real-cell episode produced (every field set up to the stage it reached).

    Attributes:
        instruction: the instruction.
        pointer_answer: the pointer's answer text.
        plan_text: the planner's plan.
        grasps: HGM's grasps (object, position m, approach, yaw degrees, width m), when HGM refined the plan.
        steps: the executed steps (kind, joint points, seconds).
        failure: ``{"stage", "error_type", "message"}`` of the error that ended it, or None.
        timings_s: stage -> wall seconds.
    """

    instruction: str
    pointer_answer: str = ""
    plan_text: str = ""
    grasps: list[dict] = field(default_factory=list)
    steps: list[dict] = field(default_factory=list)
    failure: dict[str, str] | None = None
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when every stage ran (the real task's success is judged by the person watching)."""
        return self.failure is None


def run_real_episode(camera: Any, arm: PiperArm, pointer: Any, planner: Any, instruction: str, *,
                     motion: RealMotionConfig | None = None, out_dir: str | Path | None = None,
                     viz: str = "none", approve: Callable[..., bool] | None = None,
                     world: Any = None, hgm: Any = None) -> RealEpisode:
    """Observe with ``camera``, point, lift, plan and execute on ``arm`` (see the module docstring).

    A :class:`~hiwe.errors.HiWEError` of any stage ends the episode with that stage recorded (nothing after it
    runs); ``out_dir`` gets ``real_episode.json`` and, with ``viz="rerun"``, ``episode.rrd``
    (:func:`record_real_episode`). ``approve(plan=, frame=, pointed=, grasps=)``, when given, is asked after every
    check of the plan (the one that will be sent, HGM's grasps in it) and before the arm moves: False ends the
    episode in the motion stage (``NotApprovedError``) with nothing sent. ``world``: a
    :class:`~hiwe.real.world.RealWorld` gives the planner obstacle points from the camera's depth (None: none);
    ``hgm`` (:func:`hiwe.real.grasping.piper_hgm`, with a ``world``) replaces each grasp waypoint by HGM's grasp on
    the world's arm-free cloud, its pre-grasp within :data:`~hiwe.real.grasping.PIPER_PREGRASP_RANGE`.
    """
    ep = RealEpisode(instruction=instruction)
    products: dict[str, Any] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        ep.timings_s[name] = round(now - t, 4)
        t = now

    try:
        frame = products["frame"] = camera.read()
        q, width = arm.joints(), arm.gripper_width()
        obs = Observation(cameras={frame.name: frame}, instruction=instruction, gripper_open=width > 0.01,
                          tcp_position=arm.kin.fk(q)[:3, 3], joint_positions=q, finger_width=width)
        lap("observe")
        pointed = products["pointed"] = pointer.point(frame, instruction)
        ep.pointer_answer = pointed.raw_text
        lap("point")
        lo = arm.guard.limits.box_low
        # the planner's workspace: the safety box down to the table (objects rest on it; the waypoints are checked
        # against the box itself before the arm moves)
        box = Workspace(low=(lo[0], lo[1], min(lo[2], 0.0)), high=arm.guard.limits.box_high)
        scene = products["scene"] = (lift_scene(obs, pointed, box, obstacles=False) if world is None
                                     else world.describe(obs, pointed, box))
        lap("lift")
        plan = products["plan"] = planner.plan(scene, rng=np.random.default_rng(0))
        ep.plan_text = plan.raw_text
        lap("plan")
        if hgm is not None:
            plan = products["plan"] = _refine(plan, scene, world, hgm, ep, products)
            lap("grasp")
        mc = motion or RealMotionConfig()
        checker = (world.path_checker(arm.kin, closing_axis=mc.closing_axis, open_width=mc.open_width_m,
                                      close_width=mc.close_width_m) if world is not None else None)
        prepared = prepare_plan(arm, plan, motion, checker=checker)  # every check before anything is sent
        if approve is not None and not approve(plan=plan, frame=frame, pointed=pointed, grasps=ep.grasps):
            raise NotApprovedError("the operator did not approve the plan: nothing was sent")
        ep.steps = send_plan(arm, prepared, motion)
        lap("motion")
    except HiWEError as e:
        f = failure_from_exception(e)
        ep.failure = {"stage": str(f.stage), "error_type": f.error_type, "message": f.message}
    if out_dir is not None:
        p = Path(out_dir)
        p.mkdir(parents=True, exist_ok=True)
        (p / "real_episode.json").write_text(json.dumps(ep.__dict__, indent=1, default=str))
        if viz == "rerun":
            from hiwe.recording import RRD_FILE

            record_real_episode(p / RRD_FILE, ep, arm, **products)
    return ep


def _refine(plan: Any, scene: Any, world: Any, hgm: Any, ep: RealEpisode, products: dict) -> Any:
    """The plan with HGM's grasps (see :func:`run_real_episode`); the grasps go into ``ep``, the HGM results into
    ``products`` (the recording draws them).

    Raises:
        ConfigError: HGM without a world (no arm-free cloud).
        GraspError: HGM found no grasp.
    """
    from hiwe.errors import ConfigError
    from hiwe.grasping.refine import grasp_steps, refine_plan
    from hiwe.real.grasping import PIPER_PREGRASP_RANGE

    if not grasp_steps(plan):
        return plan
    if world is None or world.cloud is None:
        raise ConfigError("HGM on the real cell needs the sensor world's arm-free cloud (obstacles on)")
    results: list = []
    plan, grasps = refine_plan(plan, scene, world.cloud, hgm, np.random.default_rng(0), results,
                               pregrasp_range=PIPER_PREGRASP_RANGE)
    products["hgm_results"] = results
    from hiwe.geometry.rotations import yaw_of

    ep.grasps = [{"object": g.object_name, "position": np.round(g.pose[:3, 3], 4).tolist(),
                  "approach": np.round(g.pose[:3, 2], 4).tolist(), "yaw_deg": round(float(yaw_of(g.pose[:3, :3])), 2),
                  "width": round(float(g.width), 4)} for g in grasps]
    return plan


def record_real_episode(path: str | Path, ep: RealEpisode, arm: PiperArm, *, frame: Any = None, pointed: Any = None,
                        scene: Any = None, plan: Any = None, hgm_results: list | None = None) -> Path:
    """A Rerun recording of a real-cell episode (the entities of :mod:`hiwe.recording`, the real arm's subset):
    at 0 s the camera (pose, pinhole, RGB, depth), the pointer's points, the lifted objects, the plan; then every
    joint command the arm sent, at its time on the arm's clock since the first command (TCP, link origins by the
    kinematic model, joints, the commanded gripper stroke); at the end the executed TCP path and the outcome."""
    from hiwe.recording import EpisodeRecording

    rec = EpisodeRecording(path, "real_cell", camera=frame.name if frame is not None else "realsense")
    try:
        _log_real(rec, ep, arm, frame, pointed, scene, plan, hgm_results)
    finally:
        rec.close()
    return Path(path)


def _log_real(rec: Any, ep: RealEpisode, arm: PiperArm, frame: Any, pointed: Any, scene: Any, plan: Any,
              hgm_results: list | None) -> None:
    rec.set_time(0.0)
    rec.rec.log("log", rec.rr.TextLog(f"instruction: {ep.instruction}"))
    if frame is not None:
        rec.log_camera(frame)
    if pointed is not None:
        rec.log_points2d(pointed)
        rec.rec.log("log", rec.rr.TextLog(f"pointer ({pointed.camera}): {pointed.raw_text}"))
    if scene is not None:
        rec.log_scene(scene)
    for i, h in enumerate(hgm_results or []):
        rec.log_hgm(i, h)
    if plan is not None:
        rec.log_plan("planned", plan)
        rec.rec.log("log", rec.rr.TextLog(f"plan:\n{plan.raw_text}"))
    rec.set_chain(8)  # the base, links 1..6, the TCP
    t0 = arm.sent[0]["t"] if arm.sent else 0.0
    width, t = 0.0, 0.0
    for c in arm.sent:
        t = c["t"] - t0
        if "gripper_m" in c:
            width = c["gripper_m"]
            continue
        frames = arm.kin.frames(c["q"])
        rec.add_sample(t, frames[-1][:3, 3], np.array([np.zeros(3)] + [F[:3, 3] for F in frames]), c["q"], width)
    f = ep.failure
    text = "all stages ran" if f is None else f"FAILURE at {f['stage']}: {f['error_type']}: {f['message']}"
    rec.log_outcome("real cell", text, f is None, t)
