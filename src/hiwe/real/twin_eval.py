"""The real cell's four tasks on its twin: each episode is ``hiwe real run``'s dry run (the camera's frame, the
pointer, lifting, the planner, the arm through its safety limits) with the commands executed by
:class:`~hiwe.real.twin.CellTwin`, judged by the task's check after the scene settles.

Results go to ``<output_dir>/results.jsonl``, one line per episode, appended as each ends (a killed run resumes
where it stopped and never repeats an episode); an episode that raises is recorded as a failure of its stage, the
run goes on. Seeds: trial group ``g`` (0-based), episode ``e`` -> seed ``1000 g + e`` (the paper's three trials
of ten episodes, object poses varied across episodes).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import ConfigError, failure_from_exception
from hiwe.real.episode import run_real_episode
from hiwe.real.execute import RealMotionConfig
from hiwe.real.piper import PiperArm
from hiwe.real.safety import SafetyLimits
from hiwe.real.twin import CellTwin, TwinCamera, TwinOraclePointer, TwinSDK
from hiwe.real.twin_tasks import TWIN_TASKS, twin_task

RESULTS_FILE = "results.jsonl"
#: What the results were made with (see :func:`run_twin_eval`).
SETTINGS_FILE = "settings.json"
#: The paper's real-world success rates (%), Table "Zero-shot success rates in real-world manipulation".
PAPER_REAL = {
    "HiWE": {"move_spray_bottle": 60.00, "open_drawer": 33.33, "open_jar": 56.67, "sort_object": 80.00},
    "CaP": {"move_spray_bottle": 6.67, "open_drawer": 0.00, "open_jar": 36.67, "sort_object": 70.00},
    "RoboPoint": {"move_spray_bottle": 0.00, "open_drawer": 0.00, "open_jar": 20.00, "sort_object": 63.33},
}


def episode_seed(group: int, episode: int) -> int:
    """The seed of episode ``episode`` of trial group ``group``."""
    return 1000 * group + episode


def run_twin_episode(task_name: str, seed: int, pointer: Any, planner: Any, *,
                     motion: RealMotionConfig | None = None, safety: SafetyLimits | None = None,
                     T_base_camera: np.ndarray | None = None, out_dir: str | Path | None = None,
                     video: bool = False, viz: str = "none", world: Any = None, hgm: Any = None,
                     settle_s: float = 1.0) -> dict:
    """One twin episode (see the module docstring).

    Args:
        pointer: a pointer, or ``"oracle"`` for :class:`~hiwe.real.twin.TwinOraclePointer` (PRIVILEGED).
        world: a :class:`~hiwe.real.world.RealWorld` (the planner's obstacle points from the frame), or None.
        hgm: :func:`hiwe.real.grasping.piper_hgm` (HGM's grasps on the world's cloud, with a world), or None.
        out_dir: gets ``real_episode.json``, ``commands.jsonl``, ``frames/`` (the camera's first frame, for
            ``--camera replay:DIR``), with ``video`` ``episode.mp4`` (10 frames per simulated second), with
            ``viz="rerun"`` ``episode.rrd``.

    Returns:
        ``{"task", "seed", "instruction", "success", "reason", "failure", "commands", "sim_s", "wall_s",
        "arm_contacts"}``.
    """
    t0 = time.perf_counter()
    task = twin_task(task_name, seed)
    twin = CellTwin(task, T_base_camera=T_base_camera)
    frames: list[np.ndarray] = []
    try:
        sdk = TwinSDK(twin)
        arm = PiperArm(sdk, safety, clock=twin.clock, sleep=twin.sleep)
        arm.connect()
        if out_dir is not None:
            from hiwe.real.camera import FrameRecorder

            FrameRecorder(Path(out_dir) / "frames").write(twin.render())
        if video:
            every = [0.0]

            def grab(tw: CellTwin) -> None:
                if tw.clock() >= every[0]:
                    frames.append(tw.render().rgb)
                    every[0] = tw.clock() + 0.1

            twin.frame_hooks.append(grab)
        p = TwinOraclePointer(twin, task.relevant) if pointer == "oracle" else pointer
        ep = run_real_episode(TwinCamera(twin), arm, p, planner, task.instruction, motion=motion, out_dir=out_dir,
                              viz=viz, world=world, hgm=hgm)
        twin.settle(settle_s)
        ok, reason = twin.check()
        failure = ep.failure
        if out_dir is not None:
            sdk.write(Path(out_dir) / "commands.jsonl")
    finally:
        twin.close()
    if video and frames and out_dir is not None:
        from hiwe.viz import VideoRecorder

        rec = VideoRecorder(fps=10)
        rec.frames = frames
        rec.save(Path(out_dir) / "episode.mp4")
    return {"task": task_name, "seed": seed, "instruction": task.instruction, "success": bool(ok and failure is None),
            "reason": reason if failure is None else f"{failure['stage']}: {failure['message']}", "failure": failure,
            "commands": sum(1 for c in sdk.commands if c["call"] == "JointCtrl"), "sim_s": round(twin.clock(), 3),
            "wall_s": round(time.perf_counter() - t0, 3), "arm_contacts": sorted(twin.arm_contacts)}


def read_results(path: Path) -> list[dict]:
    """The results in ``path`` (none when it is missing); a line cut by a kill is skipped (its episode runs again)."""
    out = []
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            r = json.loads(line)
            out.append(r | {"seed": int(r["seed"])} if "task" in r else None)
        except (ValueError, KeyError, TypeError):
            continue
    return [r for r in out if r is not None]


def run_twin_eval(tasks: Iterable[str], groups: int, episodes: int, output_dir: str | Path,
                  make_pointer: Callable[[], Any], planner: Any, *, progress: bool = True,
                  settings: dict | None = None, **episode_kw: Any) -> list[dict]:
    """Every task x trial group x episode not yet in ``results.jsonl`` (see the module docstring); returns all the
    run's results (earlier ones included), in file order.

    ``settings`` (JSON-able: what the episodes depend on, the pointer, planner, world, HGM, motion and safety
    options) is kept in ``<output_dir>/settings.json``; a directory whose results were made with other settings is
    refused, so a resumed run never mixes two configurations' episodes.

    Raises:
        ConfigError: ``output_dir`` holds results of other settings.
    """
    from tqdm import tqdm

    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS_FILE
    if settings is not None:
        mine = json.loads(json.dumps(settings, default=str, sort_keys=True))
        kept = out / SETTINGS_FILE
        if kept.exists():
            theirs = json.loads(kept.read_text())
            if theirs != mine:
                diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
                raise ConfigError(f"{out}: its results were made with other settings ({', '.join(diff)} differ); "
                                  f"choose another --output_dir, or remove {out} to start again")
        elif path.exists() and read_results(path):
            raise ConfigError(f"{out}: it holds results of unknown settings (no {SETTINGS_FILE}); choose another "
                              "--output_dir, or remove it to start again")
        kept.write_text(json.dumps(mine, indent=1, sort_keys=True) + "\n")
    done = {(r["task"], r["seed"]) for r in read_results(path)}
    if path.exists() and path.read_bytes()[-1:] not in (b"", b"\n"):
        with path.open("a") as fh:
            fh.write("\n")  # end the line a kill cut, so that the next result starts its own
    todo = [(t, g, episode_seed(g, e)) for t in tasks for g in range(groups) for e in range(episodes)
            if (t, episode_seed(g, e)) not in done]
    pointer = None
    for t, g, seed in tqdm(todo, desc="twin episodes", disable=not progress):
        pointer = pointer or make_pointer()
        try:
            r = run_twin_episode(t, seed, pointer, planner, out_dir=out / t / f"seed{seed}", **episode_kw)
        except Exception as e:  # noqa: BLE001 - the run survives a failing episode; the error is recorded
            f = failure_from_exception(e)
            r = {"task": t, "seed": seed, "success": False, "reason": f"{f.stage}: {f.message}",
                 "failure": {"stage": str(f.stage), "error_type": f.error_type, "message": f.message}}
        r["group"] = g
        with path.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
    return read_results(path)


def summarize(results: list[dict], groups: int) -> dict[str, dict]:
    """task -> ``{"rates": per-group success %, "mean", "std", "episodes", "failures": stage -> count}``."""
    out: dict[str, dict] = {}
    for t in TWIN_TASKS:
        rs = [r for r in results if r["task"] == t]
        if not rs:
            continue
        rates = []
        for g in range(groups):
            rg = [r for r in rs if r.get("group", r["seed"] // 1000) == g]
            if rg:
                rates.append(100.0 * sum(r["success"] for r in rg) / len(rg))
        fails: dict[str, int] = {}
        for r in rs:
            if not r["success"]:
                stage = (r.get("failure") or {}).get("stage", "task check")
                fails[stage] = fails.get(stage, 0) + 1
        out[t] = {"rates": rates, "mean": float(np.mean(rates)), "std": float(np.std(rates)), "episodes": len(rs),
                  "failures": fails}
    return out


def table(summary: dict[str, dict], label: str) -> str:
    """A markdown table: the twin's row (mean +- std over trial groups) beside the paper's real-world rows."""
    tasks = [t for t in TWIN_TASKS if t in summary]
    lines = ["| method | " + " | ".join(tasks) + " |", "|---|" + "---|" * len(tasks),
             f"| {label} | " + " | ".join(f"{summary[t]['mean']:.1f} ± {summary[t]['std']:.1f}" for t in tasks) + " |"]
    for name, row in PAPER_REAL.items():
        lines.append(f"| {name} (paper, real arm) | " + " | ".join(f"{row[t]:.2f}" for t in tasks) + " |")
    lines.append("")
    lines.append("Failures (twin): " + "; ".join(
        f"{t}: " + (", ".join(f"{k} {v}" for k, v in summary[t]["failures"].items()) or "none") for t in tasks))
    return "\n".join(lines)


__all__ = ["PAPER_REAL", "RESULTS_FILE", "SETTINGS_FILE", "episode_seed", "read_results", "run_twin_episode",
           "run_twin_eval", "summarize", "table"]
