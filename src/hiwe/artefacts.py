"""The files an episode leaves on disk, written in one place for ``hiwe run``, ``hiwe eval`` and the reference runner.

In ``out_dir``: :data:`POINTS_FILE` (the pointer's answer drawn on its camera image), :data:`VIDEO_FILE` (the front
camera, :data:`VIDEO_FPS` frames per second) and :data:`RESULT_FILE` (the episode's record as JSON), each only
when there is something to write.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from hiwe.outcome import EpisodeResult

POINTS_FILE, VIDEO_FILE, RESULT_FILE = "points.png", "episode.mp4", "result.json"
VIDEO_FPS = 20


def _field(artefacts: Any, name: str) -> Any:
    """``artefacts.name`` of an :class:`~hiwe.outcome.EpisodeArtefacts`; None when absent."""
    return getattr(artefacts, name, None) if artefacts is not None else None


def episode_record(result: EpisodeResult, config: dict) -> dict:
    """The ``result.json`` content of ``hiwe run`` for ``result`` (``config``: the run's options as plain data),
    without its ``artefacts`` (:func:`write_episode_artefacts` adds them)."""
    return {
        "task": result.task, "seed": result.seed, "instruction": result.instruction, "success": result.success,
        "failed_stage": result.failed_stage, "failure_reason": result.failure_reason,
        "error_type": result.failure.error_type if result.failure is not None else "",
        "timings_s": result.timings_s, "sim_time_s": result.sim_time_s, "config": config, "info": result.info,
    }


def write_episode_artefacts(
    out_dir: str | Path,
    artefacts: Any = None,
    *,
    record: dict | None = None,
    video_frames: Sequence[np.ndarray] | None = None,
    points: bool = True,
    written: dict[str, str] | None = None,
) -> dict[str, str]:
    """Write an episode's files into ``out_dir`` (created when missing).

    Args:
        out_dir: the episode's directory.
        artefacts: the agent's :class:`~hiwe.outcome.EpisodeArtefacts`, or
            None; its ``pointed`` answer drawn on its ``observation``'s camera gives :data:`POINTS_FILE`.
        record: when given, written as :data:`RESULT_FILE` (indented JSON) with ``"artefacts"`` set to the returned
            paths.
        video_frames: (H, W, 3) uint8 front-camera frames; when there are any, :data:`VIDEO_FILE`.
        points: write the points picture.
        written: files the caller already wrote into ``out_dir`` (name -> path, e.g. ``{"recording": ...}``), listed
            with the others.

    Returns:
        ``{"points_picture": path, "video": path}`` and ``written``, each key only when its file was written (paths as
        strings).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, str] = dict(written or {})
    pointed, observation = _field(artefacts, "pointed"), _field(artefacts, "observation")
    if points and pointed is not None and observation is not None:
        from hiwe.viz import draw_points

        draw_points(observation.cameras[pointed.camera], pointed).save(out / POINTS_FILE)
        paths["points_picture"] = str(out / POINTS_FILE)
    if video_frames:
        from hiwe.viz import VideoRecorder

        rec = VideoRecorder(fps=VIDEO_FPS)
        rec.frames = list(video_frames)
        paths["video"] = str(rec.save(out / VIDEO_FILE))
    if record is not None:
        (out / RESULT_FILE).write_text(json.dumps(record | {"artefacts": paths}, indent=2, default=float))
    return paths
