"""The ``lerobot`` source reader: robot observations from a LeRobot v3 dataset (the layout Open X-Embodiment and
SIMPLER conversions are published in), read with pyarrow (the lerobot package cannot live in this environment).

Layout read (specs/formats.md): ``meta/info.json`` (``codebase_version`` v3.x, ``fps``, ``features``,
``data_path``, ``video_path``), ``meta/tasks.parquet`` (the task strings, indexed by ``task``, with
``task_index``), ``meta/episodes/*/*.parquet`` (per episode its video file and ``from_timestamp`` for each video
key) and ``data/chunk-*/file-*.parquet`` (one row per frame: ``episode_index``, ``frame_index``, ``task_index``,
``timestamp``, and image features as ``struct<bytes, path>``). Video features are decoded from their mp4 with
imageio's ffmpeg plugin at ``round((from_timestamp + timestamp) * fps)``.

What a frame becomes:

- a **vqa** record, the question ``question`` ("What task is the robot performing?") answered by the frame's task
  string: language supervision on robot images;
- and, where ``points`` names a JSONL file of annotations ``{"episode_index", "frame_index", "instruction",
  "points": {object: [[u, v], ...]}}`` (pixels of that camera's image), a **point** record per annotation.
  LeRobot datasets carry no pointing labels of their own; such annotations come from the user.

Frames: every ``stride``-th frame of each episode, starting with the first (``stride: 0`` = the first frame only).
Each chosen frame is written once as a PNG under ``cache_dir`` (the mixture's ``images/<source>/``), which the
records point to.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.pointvlm.records import ReadReport, Record

DEFAULT_QUESTION = "What task is the robot performing?"


def _info(root: Path) -> dict:
    file = root / "meta" / "info.json"
    if not file.is_file():
        raise ConfigError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    info = json.loads(file.read_text(encoding="utf-8"))
    if not str(info.get("codebase_version", "")).startswith("v3"):
        raise ConfigError(f"{root}: LeRobot codebase_version {info.get('codebase_version')!r}; this reader reads v3")
    return info


def _camera(info: dict, camera: str | None) -> tuple[str, str]:
    visual = {k: f["dtype"] for k, f in info.get("features", {}).items() if f.get("dtype") in ("image", "video")}
    if not visual:
        raise ConfigError("the LeRobot dataset has no image or video feature")
    key = camera or next(iter(visual))
    if key not in visual:
        raise ConfigError(f"LeRobot camera {key!r} is not a feature; it has {', '.join(visual)}")
    return key, visual[key]


def _annotations(file: str | None, report: ReadReport) -> dict[tuple[int, int], list[dict]]:
    out: dict[tuple[int, int], list[dict]] = {}
    if not file:
        return out
    path = Path(file).expanduser()
    if not path.is_file():
        raise ConfigError(f"lerobot points file {path} does not exist")
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines()):
        if not line.strip():
            continue
        try:
            a = json.loads(line)
            key = (int(a["episode_index"]), int(a["frame_index"]))
            pts = {str(n): np.asarray(p, float).reshape(-1, 2) for n, p in a["points"].items()}
            if not pts or not all(len(p) for p in pts.values()) or not str(a["instruction"]).strip():
                raise ValueError("empty points or instruction")
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            report.skip("malformed annotation", f"{path.name} line {i + 1}: {type(e).__name__}")
            continue
        out.setdefault(key, []).append({"instruction": str(a["instruction"]).strip(), "points": pts})
    return out


class _Videos:
    """Decodes frames of the dataset's mp4 files (one open reader per file)."""

    def __init__(self, root: Path, info: dict, key: str) -> None:
        import pyarrow.parquet as pq

        self.root, self.info, self.key, self.readers = root, info, key, {}
        self.episodes: dict[int, dict] = {}
        for f in sorted((root / "meta" / "episodes").glob("*/*.parquet")):
            for row in pq.read_table(f).to_pylist():
                self.episodes[int(row["episode_index"])] = row

    def frame(self, episode: int, timestamp: float) -> np.ndarray:
        import imageio.v2 as imageio

        ep = self.episodes[episode]
        chunk, file = ep[f"videos/{self.key}/chunk_index"], ep[f"videos/{self.key}/file_index"]
        path = self.root / self.info["video_path"].format(video_key=self.key, chunk_index=chunk, file_index=file)
        if path not in self.readers:
            self.readers[path] = imageio.get_reader(str(path), format="FFMPEG")
        index = round((float(ep[f"videos/{self.key}/from_timestamp"]) + timestamp) * float(self.info["fps"]))
        return np.asarray(self.readers[path].get_data(index))[..., :3]

    def close(self) -> None:
        for r in self.readers.values():
            r.close()


def read_lerobot(path, name: str, report: ReadReport, *, n_points: int = 5, camera: str | None = None,
                 stride: int = 0, question: str = DEFAULT_QUESTION, points: str | None = None,
                 cache_dir: str | None = None) -> Iterator[Record]:
    """Records of a LeRobot v3 dataset (see the module docstring). ``n_points`` is unused (the
    annotations' points are taken as given)."""
    import pyarrow.parquet as pq
    from PIL import Image

    root = Path(path).expanduser()
    info = _info(root)
    key, dtype = _camera(info, camera)
    tasks_file = root / "meta" / "tasks.parquet"
    if not tasks_file.is_file():
        raise ConfigError(f"{root}: no meta/tasks.parquet")
    rows = pq.read_table(tasks_file).to_pylist()  # the pandas index "task" is stored as a column
    tasks = {int(r["task_index"]): str(r.get("task", r.get("__index_level_0__"))) for r in rows}
    notes = _annotations(points, report)
    cache = Path(cache_dir or root / ".hiwe_frames").expanduser() / name
    cache.mkdir(parents=True, exist_ok=True)
    videos = _Videos(root, info, key) if dtype == "video" else None
    try:
        for file in sorted((root / "data").glob("chunk-*/file-*.parquet")):
            columns = ["episode_index", "frame_index", "task_index", "timestamp"] + ([key] if videos is None else [])
            for row in pq.read_table(file, columns=columns).to_pylist():
                ep, fr = int(row["episode_index"]), int(row["frame_index"])
                wanted = fr == 0 if stride == 0 else fr % stride == 0
                if not wanted and (ep, fr) not in notes:
                    continue
                rid = f"ep{ep:06d}_f{fr:06d}"
                try:
                    if videos is None:
                        cell = row[key] or {}
                        rgb = np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB"))
                    else:
                        rgb = videos.frame(ep, float(row["timestamp"]))
                except Exception as e:  # noqa: BLE001 - an undecodable frame is a corrupt image
                    report.skip("corrupt image", f"{file.name} {rid}: {type(e).__name__}")
                    continue
                image = cache / f"{rid}.png"
                Image.fromarray(rgb).save(image)
                size = (rgb.shape[1], rgb.shape[0])
                task = tasks.get(int(row["task_index"]))
                if wanted and task:
                    report["kept"] += 1
                    yield Record(id=rid, source=name, image=str(image), image_size=size, kind="vqa",
                                 turns=[(question, task)])
                elif wanted:
                    report.skip("malformed record", f"{rid}: task_index {row['task_index']} not in tasks.parquet")
                for k, note in enumerate(notes.get((ep, fr), [])):
                    report["kept"] += 1
                    yield Record(id=f"{rid}#{k}", source=name, image=str(image), image_size=size,
                                 instruction=note["instruction"], points=note["points"])
    finally:
        if videos is not None:
            videos.close()
