"""Public pointing benchmarks read in their own formats: RoboRefIt (VL-Grasp) and Where2Place (RoboPoint).

RoboRefIt: ``data/final_dataset/{train,testA,testB}/roborefit_{split}.json``, a list of ``{text, bbox, rgb_path,
depth_path, mask_path}`` whose paths (Windows backslashes) are relative to ``data/``; masks are binarised with
``> 0`` over all channels, as VL-Grasp's loader does. Give the dataset's root, its ``data/`` or its
``final_dataset/`` directory.

Where2Place: a directory with ``point_questions.jsonl`` (``{question_id, image, text, category}`` per line),
``images/<image>`` and ``masks/<NN>.jpg`` (the question's index, two digits, as RoboPoint's scorer reads them);
mask pixels count as inside above half intensity (RoboPoint weighs points by the grey value of the JPEG mask).
RoboPoint's answer-format sentence is removed from the question: each pointer asks in its own format.

Samples are :class:`~hiwe.perception.refer.ReferringSample` s; images are read lazily, one sample at a time.
Depth is not read (pointing needs RGB only): the frame's depth is NaN and its intrinsics nominal.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.refer import ReferringSample
from hiwe.types import CameraFrame

ROBOREFIT_SPLITS = ("train", "testA", "testB")
#: The tail RoboPoint appends to every Where2Place question (the answer-format instruction).
_ROBOPOINT_TAIL = re.compile(r"\s*Your answer should be formatted as .*$", re.DOTALL | re.IGNORECASE)


def image_frame(rgb: np.ndarray, mask: np.ndarray, name: str = "image") -> CameraFrame:
    """A CameraFrame for a plain image: NaN depth, nominal intrinsics, the target mask as entity ``target``."""
    h, w = mask.shape
    if rgb.shape[:2] != (h, w):
        raise ConfigError(f"{name}: image is {rgb.shape[1]}x{rgb.shape[0]} but its mask {w}x{h}")
    K = np.array([[float(w), 0.0, (w - 1) / 2], [0.0, float(w), (h - 1) / 2], [0.0, 0.0, 1.0]])
    seg = np.where(mask, 0, -1).astype(np.int32)
    return CameraFrame(name=name, rgb=np.ascontiguousarray(rgb[..., :3], dtype=np.uint8),
                       depth=np.full((h, w), np.nan, np.float32), K=K, T_world_camera=np.eye(4),
                       segmentation=seg, id_to_name={0: "target"})


def from_pointing(sample, camera: str = "front") -> ReferringSample:
    """A :class:`~hiwe.perception.lite.samples.PointingSample` as a benchmark sample: a referring sample (one
    target, its expression) or a task instruction scored per named object (``targets``); the frame is the image
    with NaN depth and nominal intrinsics, its segmentation (read only by the PRIVILEGED oracle) the answer masks."""
    from hiwe.perception.lite.pointer import refer_expression

    names = list(sample.targets)
    h, w = sample.image.shape[:2]
    seg = np.full((h, w), -1, np.int32)
    for i, n in enumerate(names):
        seg[sample.targets[n]] = i
    K = np.array([[float(w), 0.0, (w - 1) / 2], [0.0, float(w), (h - 1) / 2], [0.0, 0.0, 1.0]])
    frame = CameraFrame(name=camera, rgb=np.ascontiguousarray(sample.image, dtype=np.uint8),
                        depth=np.full((h, w), np.nan, np.float32), K=K, T_world_camera=np.eye(4), segmentation=seg,
                        id_to_name=dict(enumerate(names)))
    union = np.any(np.stack([sample.targets[n] for n in names]), axis=0)
    task = sample.kind == "task"
    return ReferringSample(frame=frame, expression=sample.instruction if task else
                           (refer_expression(sample.instruction) or sample.instruction),
                           instruction=sample.instruction, mask=union, target=names[0], category=sample.category,
                           source=sample.source, targets=dict(sample.targets) if task else None)


def _read_rgb(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _read_mask(path: Path, threshold: float) -> np.ndarray:
    """(H, W) bool: the mean over channels above ``threshold`` (0-255 scale)."""
    from PIL import Image

    with Image.open(path) as im:
        if im.mode == "1":
            im = im.convert("L")
        elif im.mode in ("P", "PA", "LA", "RGBA", "CMYK", "YCbCr"):
            im = im.convert("RGB")
        a = np.asarray(im).astype(float)
    if a.ndim == 3:
        a = a.mean(axis=-1)
    return a > threshold


# --- RoboRefIt --------------------------------------------------------------------------------------------------
def _roborefit_root(path: Path) -> Path:
    """The ``final_dataset`` directory under ``path`` (the dataset root, ``data/`` or itself)."""
    for cand in (path, path / "final_dataset", path / "data" / "final_dataset"):
        if any((cand / s / f"roborefit_{s}.json").is_file() for s in ROBOREFIT_SPLITS):
            return cand
    raise ConfigError(f"{path} holds no RoboRefIt split: expected final_dataset/<split>/roborefit_<split>.json "
                      f"with split one of {', '.join(ROBOREFIT_SPLITS)}")


def _resolve(rel: str, bases: Sequence[Path]) -> Path:
    rel_path = Path(str(rel).replace("\\", "/"))
    for base in bases:
        p = base / rel_path
        if p.is_file():
            return p
    raise ConfigError(f"RoboRefIt file {rel!r} not found under {', '.join(str(b) for b in bases)}")


def read_roborefit(path: str | Path, splits: Sequence[str] = ("testA", "testB"), limit: int | None = None
                   ) -> Iterator[ReferringSample]:
    """RoboRefIt samples of ``splits`` (category = split), images and masks read as they are yielded.

    Args:
        path: the dataset root, its ``data/`` directory, or ``final_dataset/``.
        splits: which splits (``train``, ``testA``, ``testB``).
        limit: at most this many samples per split.

    Raises:
        ConfigError: no such split, a record without text/paths, a missing file, image and mask of different size.
    """
    root = _roborefit_root(Path(path).expanduser())
    bases = [root.parent, root, root.parent.parent]
    for split in splits:
        if split not in ROBOREFIT_SPLITS:
            raise ConfigError(f"RoboRefIt split must be one of {', '.join(ROBOREFIT_SPLITS)}, got {split!r}")
        ann = root / split / f"roborefit_{split}.json"
        if not ann.is_file():
            raise ConfigError(f"RoboRefIt split {split!r} missing: no {ann}")
        records = json.loads(ann.read_text(encoding="utf-8"))
        if not isinstance(records, list):
            raise ConfigError(f"{ann}: expected a JSON list of samples")
        for i, rec in enumerate(records[:limit] if limit is not None else records):
            if not isinstance(rec, dict) or not all(k in rec for k in ("text", "rgb_path", "mask_path")):
                raise ConfigError(f"{ann} sample {i}: needs text, rgb_path and mask_path")
            rgb_path = _resolve(rec["rgb_path"], bases)
            mask = _read_mask(_resolve(rec["mask_path"], bases), 0.0)
            text = str(rec["text"]).strip()
            yield ReferringSample(frame=image_frame(_read_rgb(rgb_path), mask, f"roborefit/{split}/{i}"),
                                  expression=text, instruction=text, mask=mask, target="target", category=split,
                                  source=str(rgb_path))


# --- Where2Place ------------------------------------------------------------------------------------------------
def read_where2place(path: str | Path, limit: int | None = None,
                     questions: str = "point_questions.jsonl") -> Iterator[ReferringSample]:
    """Where2Place samples (category = the question's category), read as they are yielded.

    Raises:
        ConfigError: no question file, a question without image/text, a missing image or mask.
    """
    root = Path(path).expanduser()
    qfile = root / questions
    if not qfile.is_file():
        raise ConfigError(f"{root} is not a Where2Place directory: no {questions}")
    lines = [ln for ln in qfile.read_text(encoding="utf-8").splitlines() if ln.strip()]
    for idx, line in enumerate(lines[:limit] if limit is not None else lines):
        try:
            q = json.loads(line)
        except json.JSONDecodeError as e:
            raise ConfigError(f"{qfile} line {idx + 1}: not JSON ({e.msg})") from None
        if "image" not in q or "text" not in q:
            raise ConfigError(f"{qfile} line {idx + 1}: needs image and text")
        img = next((p for p in (root / "images" / q["image"], root / q["image"]) if p.is_file()), None)
        qid = q.get("question_id", idx)
        mask_file = next((p for p in (root / "masks" / f"{idx:02d}.jpg", root / "masks" / f"{qid}.jpg",
                                      root / "masks" / f"{qid}.png") if p.is_file()), None)
        if img is None or mask_file is None:
            raise ConfigError(f"{qfile} line {idx + 1}: image {q['image']!r} or mask masks/{idx:02d}.jpg missing")
        mask = _read_mask(mask_file, 127.5)
        text = _ROBOPOINT_TAIL.sub("", str(q["text"])).strip()
        yield ReferringSample(frame=image_frame(_read_rgb(img), mask, f"where2place/{qid}"), expression=text,
                              instruction=text, mask=mask, target="target", category=str(q.get("category", "all")),
                              source=str(img))
