"""LeRobot dataset v3.0, written with pyarrow (the lerobot package cannot be installed beside this project's stack;
specs/platform-notes.md) in the layout its loader reads, and read back.

Layout (specs/formats.md): ``meta/info.json``, ``meta/stats.json``, ``meta/tasks.parquet`` (indexed by ``task``,
with ``task_index``), ``meta/episodes/chunk-000/file-000.parquet`` (per episode its tasks, length, data file and
row range), ``data/chunk-000/file-NNN.parquet`` (one row per frame, one row group per episode, the Hugging Face
feature description under the schema metadata key ``huggingface``), and ``meta/hiwe_episodes.jsonl`` (this
project's own per-episode record: seed, source, keyframes, points, plan; lerobot ignores it).

Features per frame (``S`` = the recorded image size; float32 unless said):

- ``observation.images.<camera>``: image (S, S, 3), PNG bytes in the parquet;
- ``observation.depth.<camera>``: (S, S) metres, NaN invalid;
- ``observation.cameras.<camera>.K`` (9,) and ``.T_world_camera`` (16,): intrinsics and camera-to-world
  extrinsics, row-major (the wrist camera moves);
- ``observation.state``: (8,) the 7 arm joints (rad) and the finger width (m);
  ``observation.joint_velocities`` (7,) rad/s; ``observation.gripper_open`` (1,) 1 = open;
  ``observation.ee_pose`` (7,) TCP position (m, world frame) and quaternion (w, x, y, z);
- ``action``: (8,) the arm servos' joint set-points (rad) and the gripper command (1 = open);
- ``keyframe``: bool, the PerAct/RVT keyframes (:mod:`hiwe.demos.keyframes`);
- ``timestamp`` (s), ``frame_index``, ``episode_index``, ``index``, ``task_index`` (int64).
"""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from hiwe.demos.episode import Episode
from hiwe.errors import ConfigError
from hiwe.geometry.rotations import mat_to_quat, quat_to_mat

DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
#: episodes per data file
EPISODES_PER_FILE = 50
JOINTS = [f"joint{i}" for i in range(1, 8)]


def features(cameras: tuple[str, ...], size: int) -> dict:
    """The ``info.json`` features of episodes recorded with ``cameras`` at ``size`` pixels."""
    f: dict[str, dict] = {}
    for c in cameras:
        f[f"observation.images.{c}"] = {"dtype": "image", "shape": [size, size, 3],
                                        "names": ["height", "width", "channel"]}
        f[f"observation.depth.{c}"] = {"dtype": "float32", "shape": [size, size], "names": ["height", "width"],
                                       "info": {"unit": "m", "invalid": "NaN"}}
        f[f"observation.cameras.{c}.K"] = {"dtype": "float32", "shape": [9], "names": None}
        f[f"observation.cameras.{c}.T_world_camera"] = {"dtype": "float32", "shape": [16], "names": None}
    f["observation.state"] = {"dtype": "float32", "shape": [8], "names": [*JOINTS, "finger_width"]}
    f["observation.joint_velocities"] = {"dtype": "float32", "shape": [7], "names": JOINTS}
    f["observation.gripper_open"] = {"dtype": "float32", "shape": [1], "names": ["open"]}
    f["observation.ee_pose"] = {"dtype": "float32", "shape": [7], "names": ["x", "y", "z", "qw", "qx", "qy", "qz"]}
    f["action"] = {"dtype": "float32", "shape": [8], "names": [*JOINTS, "gripper_open"]}
    f["keyframe"] = {"dtype": "bool", "shape": [1], "names": None}
    for k in ("timestamp",):
        f[k] = {"dtype": "float32", "shape": [1], "names": None}
    for k in ("frame_index", "episode_index", "index", "task_index"):
        f[k] = {"dtype": "int64", "shape": [1], "names": None}
    return f


def hf_features(feats: dict) -> dict:
    """The Hugging Face ``datasets`` feature description (``Features.to_dict()``) that lerobot builds from
    ``feats``: images as ``Image``, shape (1,) as ``Value``, 1-D as a fixed-length ``List``, 2-D as ``Array2D``."""
    out = {}
    for k, ft in feats.items():
        shape = tuple(ft["shape"])
        if ft["dtype"] == "image":
            out[k] = {"_type": "Image"}
        elif shape == (1,):
            out[k] = {"dtype": ft["dtype"], "_type": "Value"}
        elif len(shape) == 1:
            out[k] = {"feature": {"dtype": ft["dtype"], "_type": "Value"}, "length": shape[0], "_type": "List"}
        elif len(shape) == 2:
            out[k] = {"shape": list(shape), "dtype": ft["dtype"], "_type": "Array2D"}
        else:
            raise ConfigError(f"feature {k}: shape {shape} has no writer here")
    return out


def _png(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


def _columns(ep: Episode, episode_index: int, start: int, task_index: int) -> dict[str, np.ndarray | list]:
    n = len(ep)
    quat = np.array([mat_to_quat(T[:3, :3]) for T in ep.ee_pose])
    key = np.zeros(n, bool)
    key[ep.keyframes] = True
    cols: dict[str, np.ndarray | list] = {}
    for c in ep.cameras:
        cols[f"observation.images.{c}"] = [{"bytes": _png(im), "path": None} for im in ep.rgb[c]]
        cols[f"observation.depth.{c}"] = ep.depth[c].astype(np.float32)
        cols[f"observation.cameras.{c}.K"] = np.repeat(ep.K[c].reshape(1, 9), n, 0).astype(np.float32)
        cols[f"observation.cameras.{c}.T_world_camera"] = ep.T_world_camera[c].reshape(n, 16).astype(np.float32)
    cols["observation.state"] = np.column_stack([ep.joint_positions, ep.finger_width]).astype(np.float32)
    cols["observation.joint_velocities"] = ep.joint_velocities.astype(np.float32)
    cols["observation.gripper_open"] = ep.gripper_open.astype(np.float32)
    cols["observation.ee_pose"] = np.column_stack([ep.ee_pose[:, :3, 3], quat]).astype(np.float32)
    cols["action"] = np.column_stack([ep.action_joints, ep.action_gripper_open]).astype(np.float32)
    cols["keyframe"] = key
    cols["timestamp"] = ep.time.astype(np.float32)
    cols["frame_index"] = np.arange(n, dtype=np.int64)
    cols["episode_index"] = np.full(n, episode_index, np.int64)
    cols["index"] = np.arange(start, start + n, dtype=np.int64)
    cols["task_index"] = np.full(n, task_index, np.int64)
    return cols


def _arrow(values, ft: dict):
    import pyarrow as pa

    if ft["dtype"] == "image":
        return pa.array(values, pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
    arr = np.asarray(values)
    flat = pa.array(arr.reshape(-1))
    for dim in reversed(ft["shape"][1:] if tuple(ft["shape"]) != (1,) else []):
        flat = pa.FixedSizeListArray.from_arrays(flat, dim)
    if len(ft["shape"]) >= 1 and tuple(ft["shape"]) != (1,):
        flat = pa.FixedSizeListArray.from_arrays(flat, ft["shape"][0])
    return flat


class _Stats:
    """Running min, max, mean, std and count of one feature over frames: per element for vectors, per channel in
    [0, 1] for images (shape (3, 1, 1), as lerobot computes them), one value for depth maps (NaN ignored)."""

    def __init__(self) -> None:
        self.n, self.lo, self.hi, self.s, self.ss = 0, None, None, 0.0, 0.0

    def add(self, values: np.ndarray, kind: str) -> None:
        v = np.asarray(values, np.float64)
        if kind == "image":
            v = v.reshape(-1, 3) / 255.0
        elif kind == "depth":
            v = v.reshape(-1, 1)
            v = v[np.isfinite(v[:, 0])]
        else:
            v = v.reshape(len(v), -1)
        self.n += len(v)
        if not len(v):
            return
        lo, hi = v.min(0), v.max(0)
        self.lo = lo if self.lo is None else np.minimum(self.lo, lo)
        self.hi = hi if self.hi is None else np.maximum(self.hi, hi)
        self.s, self.ss = self.s + v.sum(0), self.ss + (v * v).sum(0)

    def result(self, kind: str, frames: int) -> dict:
        mean = self.s / max(self.n, 1)
        std = np.sqrt(np.maximum(self.ss / max(self.n, 1) - mean * mean, 0.0))
        shape = (3, 1, 1) if kind == "image" else (1, 1) if kind == "depth" else (-1,)
        return {k: np.asarray(x, float).reshape(shape).tolist() for k, x in
                (("min", self.lo), ("max", self.hi), ("mean", mean), ("std", std))} | {"count": [frames]}


def _kind(key: str, ft: dict) -> str:
    return "image" if ft["dtype"] == "image" else "depth" if key.startswith("observation.depth.") else "vector"


def write_lerobot(episodes: Iterable[Episode], root: str | Path, *, robot_type: str = "panda") -> Path:
    """Write ``episodes`` (same cameras, size and fps; read one at a time) as one LeRobot v3.0 dataset at ``root``
    (replaced when complete).

    Raises:
        ConfigError: no episodes, or episodes recorded differently.
    """
    from hiwe.deps import require

    pa = require("pyarrow", "demos")
    pq = require("pyarrow.parquet", "demos")
    out = Path(root)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tasks: dict[str, int] = {}
    ep_rows: list[dict] = []
    own: list[dict] = []
    first = feats = hf = stats = writer = None
    start = 0
    for idx, ep in enumerate(episodes):
        if first is None:
            first = ep
            feats = features(ep.cameras, ep.image_size)
            hf = json.dumps({"info": {"features": hf_features(feats)}})
            stats = {k: _Stats() for k, ft in feats.items() if ft["dtype"] != "bool"}
        if (ep.cameras, ep.image_size, ep.fps) != (first.cameras, first.image_size, first.fps):
            raise ConfigError(f"episode {ep.task}/{ep.seed} was recorded with other cameras, size or fps than "
                              f"{first.task}/{first.seed}")
        file_index = idx // EPISODES_PER_FILE
        if idx % EPISODES_PER_FILE == 0:
            if writer is not None:
                writer.close()
            writer = None
        cols = _columns(ep, idx, start, tasks.setdefault(ep.instruction, len(tasks)))
        for k, acc in stats.items():
            kind = _kind(k, feats[k])
            acc.add(ep.rgb[k.rsplit(".", 1)[1]] if kind == "image" else cols[k], kind)
        table = pa.table({k: _arrow(cols[k], feats[k]) for k in feats}).replace_schema_metadata({"huggingface": hf})
        if writer is None:
            path = tmp / DATA_PATH.format(chunk_index=0, file_index=file_index)
            path.parent.mkdir(parents=True, exist_ok=True)
            writer = pq.ParquetWriter(str(path), table.schema, compression="snappy")
        writer.write_table(table)  # one row group per episode
        ep_rows.append({"episode_index": idx, "tasks": [ep.instruction], "length": len(ep),
                        "data/chunk_index": 0, "data/file_index": file_index,
                        "dataset_from_index": start, "dataset_to_index": start + len(ep),
                        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        own.append({"episode_index": idx, "task": ep.task, "seed": ep.seed, "source": ep.source,
                    "keyframes": ep.keyframes, "artefacts": ep.artefacts})
        start += len(ep)
    if first is None:
        raise ConfigError("no episodes to write")
    writer.close()
    meta = tmp / "meta"
    (meta / "episodes" / "chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), meta / "episodes" / "chunk-000" / "file-000.parquet")
    names = list(tasks)
    task_table = pa.table({"task_index": pa.array([tasks[t] for t in names], pa.int64()),
                           "task": pa.array(names, pa.string())})
    pandas_meta = {"index_columns": ["task"], "column_indexes": [], "columns": [
        {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
         "metadata": None},
        {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.3.3"}
    pq.write_table(task_table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), meta / "tasks.parquet")
    (meta / "stats.json").write_text(json.dumps({k: acc.result(_kind(k, feats[k]), start)
                                                 for k, acc in stats.items()}))
    size_mb = sum(p.stat().st_size for p in (tmp / "data").rglob("*.parquet")) / 2**20
    info = {"codebase_version": "v3.0", "robot_type": robot_type, "total_episodes": len(ep_rows),
            "total_frames": start, "total_tasks": len(tasks), "chunks_size": 1000,
            "data_files_size_in_mb": max(100, int(np.ceil(size_mb))), "video_files_size_in_mb": 200,
            "fps": first.fps, "splits": {"train": f"0:{len(ep_rows)}"}, "data_path": DATA_PATH,
            "video_path": None, "features": feats}
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    (meta / "hiwe_episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in own))
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def read_lerobot(root: str | Path) -> list[Episode]:
    """The episodes of a dataset :func:`write_lerobot` wrote (images decoded, matrices rebuilt).

    Raises:
        ConfigError: not a LeRobot v3 dataset of this writer's features.
    """
    import pyarrow.parquet as pq
    from PIL import Image

    root = Path(root)
    info_file = root / "meta" / "info.json"
    if not info_file.is_file():
        raise ConfigError(f"{root} is not a LeRobot dataset (no meta/info.json)")
    info = json.loads(info_file.read_text())
    if info.get("codebase_version") != "v3.0":
        raise ConfigError(f"{root}: codebase_version {info.get('codebase_version')!r}, this reader reads v3.0")
    cams = tuple(k.split(".", 2)[2] for k in info["features"] if k.startswith("observation.images."))
    own = [json.loads(x) for x in (root / "meta" / "hiwe_episodes.jsonl").read_text().splitlines()]
    eps_meta = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    out = []
    for em, hm in zip(eps_meta, own):
        path = root / info["data_path"].format(chunk_index=em["data/chunk_index"], file_index=em["data/file_index"])
        t = pq.read_table(path).to_pydict()
        rows = [i for i, e in enumerate(t["episode_index"]) if e == em["episode_index"]]

        def col(k: str, rows=rows, t=t) -> np.ndarray:
            return np.array([t[k][i] for i in rows])

        ee = col("observation.ee_pose")
        pose = np.array([np.eye(4) for _ in rows])
        pose[:, :3, :3] = [quat_to_mat(q) for q in ee[:, 3:]]
        pose[:, :3, 3] = ee[:, :3]
        state, action, n = col("observation.state"), col("action"), len(rows)
        out.append(Episode(
            task=hm["task"], seed=hm["seed"], instruction=em["tasks"][0], source=hm["source"], fps=info["fps"],
            cameras=cams,
            rgb={c: np.stack([np.asarray(Image.open(io.BytesIO(t[f"observation.images.{c}"][i]["bytes"])))
                              for i in rows]) for c in cams},
            depth={c: col(f"observation.depth.{c}").astype(np.float32) for c in cams},
            K={c: col(f"observation.cameras.{c}.K")[0].reshape(3, 3).astype(np.float64) for c in cams},
            T_world_camera={c: col(f"observation.cameras.{c}.T_world_camera").reshape(n, 4, 4) for c in cams},
            time=col("timestamp").astype(np.float64), joint_positions=state[:, :7], finger_width=state[:, 7],
            joint_velocities=col("observation.joint_velocities"), gripper_open=col("observation.gripper_open") > 0.5,
            ee_pose=pose, action_joints=action[:, :7], action_gripper_open=action[:, 7] > 0.5,
            keyframes=[int(i) for i in np.flatnonzero(col("keyframe"))], artefacts=hm["artefacts"]))
    return out
