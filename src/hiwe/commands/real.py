"""``hiwe real execute`` and ``hiwe real record``: a plan on the Piper (a dry run by default), frames from the
RealSense to a directory that :class:`hiwe.real.camera.ReplayCamera` plays back.

::

    hiwe real execute --plan plan.txt                               # dry run: the commands it would send, as JSONL
    hiwe real execute --plan plan.txt --dry_run False --can can0    # the arm; shows the plan, waits for "y"
    hiwe real record --output_dir frames/session1 --frames 30
    hiwe real run --camera replay:frames/session1 --instruction "put the red block on the target"   # dry run
    hiwe real calibrate --poses poses.json --dry_run False --cell cell.json        # eye-to-hand, board on the gripper
"""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hiwe.errors import ConfigError
from hiwe.perception.config import PointerConfig
from hiwe.planning.config import PlannerConfig, RulesPlannerConfig
from hiwe.real.execute import RealMotionConfig
from hiwe.real.kinematics import READY_JOINTS
from hiwe.real.safety import SafetyLimits

#: Joints (radians) of the dry run's virtual arm at the start: the TCP about (0.33, 0, 0.34) m.
READY = READY_JOINTS


def piper_planner() -> PlannerConfig:
    """The planner stage's defaults on the real cell: the rules planner's heights within the Piper's top-down reach
    (its TCP points straight down only below z ~0.11 m at 0.30 m from the base; the general defaults are the
    Panda's): pre-grasp 0.03 m above the top, lifts to z = 0.075 m, retreats 0.02 m, pushes leaning 20 degrees."""
    return PlannerConfig(rules=RulesPlannerConfig(pregrasp_height=0.03, lift_z=0.075, retreat_height=0.02,
                                                  push_tilt_deg=20.0))


@contextmanager
def _arm(dry_run: bool, start_joints, safety: SafetyLimits, can: str, commands: Path | None = None):
    """The connected arm. A dry run's is the twin's (:class:`~hiwe.real.twin.TwinSDK`: every command recorded and
    executed by the cell's twin, arm and table only, on its simulated clock, so nothing waits in real time; the
    stream written to ``commands`` on exit, and any contact of the arm's links with the table reported); otherwise
    the real one on ``can`` (disconnected on exit)."""
    import numpy as np

    from hiwe.real.piper import PiperArm
    from hiwe.real.twin import CellTwin, TwinSDK

    twin = CellTwin(q0=np.asarray(start_joints, dtype=float)) if dry_run else None
    sdk = TwinSDK(twin) if twin is not None else None
    arm = (PiperArm(sdk, safety, clock=twin.clock, sleep=twin.sleep) if twin is not None
           else PiperArm.open(can, limits=safety))
    try:
        arm.connect()
        yield arm
    finally:
        if twin is None:
            arm.disconnect()
        else:
            if commands is not None:
                sdk.write(commands)
            if twin.arm_contacts:
                print(f"dry run: the arm's links touched the {', '.join(sorted(twin.arm_contacts))} in the twin")
            twin.close()


@dataclass(frozen=True)
class RealExecuteConfig:
    """Run a plan file (the plan protocol's text or JSON) on the Piper through its safety limits."""

    plan: str = ""
    """the plan file (what hiwe plan prints, or a planner's answer)"""
    dry_run: bool = True
    """run on a virtual arm and write the commands instead of moving the real one"""
    can: str = "can0"
    """the real arm's CAN port (with --dry_run False)"""
    confirm: bool = True
    """show the plan and wait for "y" before the real arm moves (with --dry_run False)"""
    start_joints: tuple[float, float, float, float, float, float] = READY
    """the dry run's start joints, radians"""
    output_dir: str = "outputs/real"
    """where commands.jsonl (the dry run's command stream) and execute.json go"""
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    motion: RealMotionConfig = field(default_factory=RealMotionConfig)


def cmd_real_execute(cfg: RealExecuteConfig) -> int:
    """``hiwe real execute``: 0 when the plan ran, 2 when it was refused (nothing sent) or bad."""
    from hiwe.planning.protocol import parse_plan
    from hiwe.real.execute import prepare_plan, send_plan
    from hiwe.types import Workspace

    if not cfg.plan or not Path(cfg.plan).is_file():
        raise ConfigError(f"--plan: no plan file {cfg.plan!r}")
    box = Workspace(low=cfg.safety.box_low, high=cfg.safety.box_high)
    plan = parse_plan(Path(cfg.plan).read_text(), box)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _arm(cfg.dry_run, cfg.start_joints, cfg.safety, cfg.can, out / "commands.jsonl") as arm:
        steps = prepare_plan(arm, plan, cfg.motion)  # every check before the question, and before any command
        if not cfg.dry_run and cfg.confirm and not _ask(plan, cfg.safety):
            print("not moved")
            return 1
        records = send_plan(arm, steps, cfg.motion)
    (out / "execute.json").write_text(json.dumps({"plan": cfg.plan, "dry_run": cfg.dry_run, "steps": records},
                                                 indent=1))
    sent = sum(r.get("points", 0) for r in records)
    print(f"{'dry run: ' if cfg.dry_run else ''}{len(records)} steps, {sent} joint commands"
          + (f"; commands: {out / 'commands.jsonl'}" if cfg.dry_run else ""))
    return 0


@dataclass(frozen=True)
class RealRecordConfig:
    """Record RealSense frames (RGB, aligned depth, K) to a directory for ``--camera replay:DIR``."""

    output_dir: str = "outputs/real/frames"
    """the recording's directory (frames are appended to an existing one)"""
    frames: int = 30
    """how many frames"""
    serial: str = ""
    """the camera's serial number (empty: the first one found)"""
    width: int = 640
    height: int = 480
    fps: int = 30


def cmd_real_record(cfg: RealRecordConfig) -> int:
    """``hiwe real record``: 0 when every frame was written."""
    from hiwe.real.camera import FrameRecorder, RealSenseCamera

    if cfg.frames < 1:
        raise ConfigError("--frames must be >= 1")
    cam = RealSenseCamera(serial=cfg.serial or None, width=cfg.width, height=cfg.height, fps=cfg.fps)
    cam.start()
    try:
        rec = FrameRecorder(cfg.output_dir)
        for _ in range(cfg.frames):
            rec.write(cam.read())
    finally:
        cam.stop()
    print(f"{cfg.frames} frames in {cfg.output_dir}")
    return 0


@dataclass(frozen=True)
class RealRunConfig:
    """One episode on the real cell: the camera's frame, the pointer, the sensor-only world, the planner, HGM, the
    arm's paths checked against the world, then the arm (a dry run by default; docs/real-robot.md)."""

    instruction: str = ""
    """what to do"""
    camera: str = "realsense"
    """realsense (the device; --serial) or replay:DIR (frames recorded by hiwe real record)"""
    serial: str = ""
    """the RealSense's serial number (empty: the first found)"""
    cell: str = ""
    """the cell file of the calibration (the camera's pose); a replayed recording carries its own pose"""
    dry_run: bool = True
    """run on a virtual arm and write the commands instead of moving the real one"""
    can: str = "can0"
    """the real arm's CAN port (with --dry_run False)"""
    confirm: bool = True
    """with --dry_run False: show the plan (and write points.png) and move only after the answer y"""
    start_joints: tuple[float, float, float, float, float, float] = READY
    """the dry run's start joints, radians"""
    output_dir: str = "outputs/real/run"
    """real_episode.json, (dry run) commands.jsonl, (--viz rerun) episode.rrd, (--confirm) points.png"""
    viz: Literal["none", "rerun"] = "none"
    """rerun: write episode.rrd (the frame, points, scene, plan and every command sent; hiwe view DIR opens it)"""
    obstacles: bool = True
    """give the planner obstacle points from the sensor-only world (the Piper's self-filter, the table plane)"""
    hgm: bool = True
    """refine each grasp with HGM on the sensor world's arm-free cloud (the Piper's gripper; needs --obstacles)"""
    pointer: PointerConfig = field(default_factory=PointerConfig)
    planner: PlannerConfig = field(default_factory=piper_planner)
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    motion: RealMotionConfig = field(default_factory=RealMotionConfig)


def _camera(camera: str, serial: str = "", cell: str = "", need_pose: bool = False):
    """The started camera ``--camera`` names; a RealSense's pose from the ``cell`` file (required when
    ``need_pose``: the real arm acts on what it sees)."""
    from hiwe.real.calibration import read_cell
    from hiwe.real.camera import RealSenseCamera, ReplayCamera

    if camera.startswith("replay:"):
        cam = ReplayCamera(camera[len("replay:"):])
    elif camera == "realsense":
        pose = read_cell(cell)["T_base_camera"] if cell else None
        if pose is None and need_pose:
            raise ConfigError("--cell: the real arm needs the camera's calibrated pose (the cell file)")
        cam = RealSenseCamera(serial=serial or None, T_world_camera=pose)
    else:
        raise ConfigError(f"--camera must be realsense or replay:DIR, got {camera!r}")
    cam.start()
    return cam


def _live_camera_for_the_arm(camera: str, dry_run: bool) -> None:
    """Refuse the real arm with replayed frames: it would act on (or calibrate against) views that are not of it.

    Raises:
        ConfigError: ``--dry_run False`` with any camera but ``realsense`` (``replay:DIR``).
    """
    if not dry_run and camera != "realsense":
        raise ConfigError("--dry_run False needs the live camera (--camera realsense): replayed frames do not show "
                          "where the real arm and the objects are now; replay them with a dry run")


def sensor_world(obstacles: bool):
    """The real cell's sensor world (:class:`hiwe.real.world.RealWorld`), or None without obstacles."""
    from hiwe.real.world import RealWorld

    return RealWorld() if obstacles else None


def real_hgm(hgm: bool, obstacles: bool):
    """HGM with the Piper's gripper (:func:`hiwe.real.grasping.piper_hgm`), or None.

    Raises:
        ConfigError: HGM without the sensor world (its cloud).
    """
    from hiwe.real.grasping import piper_hgm

    if hgm and not obstacles:
        raise ConfigError("--hgm True needs --obstacles True (HGM reads the sensor world's arm-free cloud)")
    return piper_hgm() if hgm else None


def _ask(plan, safety: SafetyLimits) -> bool:
    """Print the plan that will be sent (as the protocol's text, refined grasps included) and the limits; True when
    the operator answers "y"."""
    from hiwe.planning.protocol.write import plan_to_text

    print(plan_to_text(plan, decimals=3))
    print(f"safety box {list(safety.box_low)} .. {list(safety.box_high)} m; speed <= {safety.max_joint_speed_rad_s} "
          f"rad/s. Move the arm? [y/N] ", end="", flush=True)
    return sys.stdin.readline().strip().lower() == "y"


def _approve(out: Path, safety: SafetyLimits, *, plan, frame, pointed, grasps) -> bool:
    """Show the pointer's points (drawn on the frame in ``out/points.png``), HGM's grasps and the plan that will be
    sent, and ask before the arm moves."""
    from hiwe.viz import draw_points

    out.mkdir(parents=True, exist_ok=True)
    draw_points(frame, pointed).save(out / "points.png")
    print(f"pointer: {pointed.raw_text}  (drawn: {out / 'points.png'})")
    for g in grasps:
        print(f"HGM grasp of {g['object']!r}: at {g['position']} m, approach {g['approach']}, width {g['width']} m")
    return _ask(plan, safety)


def cmd_real_run(cfg: RealRunConfig) -> int:
    """``hiwe real run``: 0 when every stage ran, 1 when a stage failed (recorded in real_episode.json)."""
    from hiwe.perception.config import make_pointer
    from hiwe.planning.base import make_planner_from_config
    from hiwe.real.episode import run_real_episode

    if not cfg.instruction.strip():
        raise ConfigError("--instruction: say what to do")
    if cfg.pointer.backend == "oracle":
        raise ConfigError("--pointer.backend oracle reads the simulator's masks: the real cell has none; use lite, "
                          "qwen or openai")
    _live_camera_for_the_arm(cfg.camera, cfg.dry_run)
    pointer, planner = make_pointer(cfg.pointer), make_planner_from_config(cfg.planner)
    hgm = real_hgm(cfg.hgm, cfg.obstacles)  # options checked before the camera starts and the arm connects
    world = sensor_world(cfg.obstacles)
    out = Path(cfg.output_dir)
    cam = None
    try:
        cam = _camera(cfg.camera, cfg.serial, cfg.cell, need_pose=not cfg.dry_run)
        with _arm(cfg.dry_run, cfg.start_joints, cfg.safety, cfg.can, out / "commands.jsonl") as arm:
            ep = run_real_episode(cam, arm, pointer, planner, cfg.instruction, motion=cfg.motion, out_dir=out,
                                  viz=cfg.viz, world=world, hgm=hgm,
                                  approve=None if cfg.dry_run or not cfg.confirm else
                                  lambda **kw: _approve(out, cfg.safety, **kw))
    finally:
        if cam is not None:
            cam.stop()
        if world is not None:
            world.close()
    print(f"pointer: {ep.pointer_answer}")
    print(ep.plan_text)
    if ep.failure is not None:
        print(f"failed in {ep.failure['stage']}: {ep.failure['error_type']}: {ep.failure['message']}")
    print(f"{'dry run: ' if cfg.dry_run else ''}{len(ep.steps)} steps; {out / 'real_episode.json'}")
    return 0 if ep.ok else 1


@dataclass(frozen=True)
class RealCalibrateConfig:
    """Eye-to-hand calibration: move the arm (holding the ChArUco board) through joint poses, capture, solve, write
    the cell file (docs/real-robot.md)."""

    poses: str = ""
    """a JSON file: a list of joint vectors (6 radians each), 10-20 poses with varied rotations"""
    camera: str = "realsense"
    """realsense, or replay:DIR (frames recorded at the same poses, in order)"""
    serial: str = ""
    """the RealSense's serial number (empty: the first found)"""
    cell: str = "outputs/real/cell.json"
    """the cell file to write"""
    dry_run: bool = True
    """move a virtual arm (with --camera replay:DIR: a check of the solver on recorded views)"""
    can: str = "can0"
    start_joints: tuple[float, float, float, float, float, float] = READY
    settle_s: float = 0.5
    """wait after each motion before the frame, seconds"""
    squares_x: int = 5
    squares_y: int = 7
    square_m: float = 0.03
    marker_m: float = 0.022
    dictionary: str = "DICT_5X5_100"
    safety: SafetyLimits = field(default_factory=SafetyLimits)


def cmd_real_calibrate(cfg: RealCalibrateConfig) -> int:
    """``hiwe real calibrate``: 0 when the cell file was written."""
    import numpy as np

    from hiwe.real.calibrate import capture_and_solve
    from hiwe.real.calibration import CharucoSpec

    if not cfg.poses or not Path(cfg.poses).is_file():
        raise ConfigError(f"--poses: no poses file {cfg.poses!r}")
    try:
        poses = [np.asarray(q, dtype=float).reshape(6) for q in json.loads(Path(cfg.poses).read_text())]
    except (ValueError, TypeError) as e:
        raise ConfigError(f"--poses: {cfg.poses} must be a JSON list of 6-joint lists ({e})") from None
    _live_camera_for_the_arm(cfg.camera, cfg.dry_run)
    spec = CharucoSpec(cfg.squares_x, cfg.squares_y, cfg.square_m, cfg.marker_m, cfg.dictionary)
    cam = _camera(cfg.camera, cfg.serial)  # its pose is what is being solved
    try:
        with _arm(cfg.dry_run, cfg.start_joints, cfg.safety, cfg.can) as arm:
            result, report = capture_and_solve(arm, cam, poses, spec=spec,
                                               settle_s=0.0 if cfg.dry_run else cfg.settle_s, cell=cfg.cell)
    finally:
        cam.stop()
    print(f"{report['views']} of {report['poses']} poses used; residual {report['residual_mm']:.2f} mm, "
          f"{report['residual_deg']:.3f} deg; camera at {np.round(result.T_base_camera[:3, 3], 4).tolist()} m; "
          f"cell file: {cfg.cell}")
    return 0
