"""Pointing samples and their on-disk form: LLaVA/Qwen-VL conversation records plus the ground-truth masks.

A :class:`PointingSample` is an image, what the pointer is asked, and the mask of every object its answer must
name. :func:`write_dataset` turns samples into a directory that the usual vision-language fine-tuning scripts read
(one ``data.jsonl`` line per sample, ``{"id", "image", "conversations": [human, gpt]}``), with HiWE's extras beside
the conversation: the masks (for scoring and for drawing new answer points), the sample's kind, category, source and
split tags. :func:`read_dataset` reads it back. Layout::

    out_dir/manifest.json       {"format": "hiwe-pointing", "format_version": 1, "data_version", "counts", "sha256"}
    out_dir/data.jsonl          one record per sample
    out_dir/images/SSSS/NNNNNN.png    RGB, one file per distinct image (the samples of one view share it)
    out_dir/masks/SSSS/NNNNNN.npz     one bool (H, W) array per answer object, keyed by its name

``SSSS`` is the shard (``shard_size`` files each). Answers: HiWE's ``{object: (x, y), ...}`` text (:func:`hiwe.
perception.parse.format_object_points`), stored-image pixels, ``n_points`` per eroded mask (:func:`answer_points`).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.oracle import spread_points
from hiwe.perception.parse import format_object_points

FORMAT = "hiwe-pointing"
FORMAT_VERSION = 1
KINDS = ("task", "refer")
#: The question of a ``task`` sample (``{instruction}`` is replaced verbatim; the other braces are the answer form).
TASK_QUESTION = (
    "Instruction: {instruction}\n"
    "Point at each object in the image that the robot must interact with to carry out the instruction, with "
    "points spread over that object. Answer in exactly this form, on one line, in pixels of this image "
    "(x = column, y = row, origin top-left):\n"
    "{object name: (x, y), (x, y), (x, y); other object name: (x, y), (x, y), (x, y)}"
)


@dataclass(frozen=True, eq=False)
class PointingSample:
    """One pointing example: an RGB image, an instruction, and the mask of every object the answer must name.

    Compared by identity (it holds arrays); its arrays are read-only.

    Attributes:
        image: (H, W, 3) uint8 RGB.
        instruction: what the pointer is asked: a task instruction ("slide the block to target") or a referring
            instruction ("Point at the lime block.").
        targets: answer object name -> (H, W) bool mask (ground truth: labels and scoring only). A ``task``
            sample names every task-relevant object by its entity name; a ``refer`` sample its one object.
        kind: ``task`` or ``refer``.
        category: ``task``, or the referring category (``name``, ``color``, ``position``).
        source: where it came from ("put_block seed 1000003 front").
        tags: split membership, e.g. ``{"seeds": "test", "phrasing": "heldout", "combo": "seen",
            "appearance": "train"}``.
    """

    image: np.ndarray
    instruction: str
    targets: dict[str, np.ndarray]
    kind: str
    category: str
    source: str
    tags: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ConfigError(f"{self.source}: image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
        if self.kind not in KINDS:
            raise ConfigError(f"{self.source}: kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if not self.targets:
            raise ConfigError(f"{self.source}: a pointing sample needs at least one target")
        if not self.instruction.strip():
            raise ConfigError(f"{self.source}: empty instruction")
        targets = {}
        for name, m in self.targets.items():
            m = np.asarray(m)
            if m.shape != img.shape[:2] or m.dtype != bool:
                raise ConfigError(f"{self.source}: mask of {name!r} must be {img.shape[:2]} bool, got {m.shape} "
                                  f"{m.dtype}")
            if any(ch in name for ch in ":;{}()"):
                raise ConfigError(f"{self.source}: target name {name!r} may not contain any of :;{{}}()")
            m.setflags(write=False)
            targets[name] = m
        img.setflags(write=False)
        object.__setattr__(self, "image", img)
        object.__setattr__(self, "targets", targets)
        object.__setattr__(self, "tags", {str(k): str(v) for k, v in self.tags.items()})

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.image.shape[1], self.image.shape[0]


def question(sample: PointingSample) -> str:
    """The human turn's text (without the ``<image>`` tag): :data:`TASK_QUESTION` filled with a ``task``
    sample's instruction, a ``refer`` sample's instruction as it is."""
    if sample.kind == "task":
        return TASK_QUESTION.replace("{instruction}", sample.instruction.strip())
    return sample.instruction


def answer_points(sample: PointingSample, n: int = 5, rng: np.random.Generator | None = None,
                  erode: int = 2) -> dict[str, np.ndarray]:
    """``n`` pixels inside each target mask, spread out by farthest-point sampling over the eroded mask.

    Args:
        sample: the sample.
        n: points per object (fewer when a mask has fewer pixels).
        rng: picks the first point among the eroded mask's pixels; None starts at the pixel nearest the centroid
            (as the oracle pointer does).
        erode: erosion iterations first (keeps points off the silhouette); a mask that erosion would empty is
            used as it is.

    Returns:
        target name -> (min(n, pixels), 2) float64 integer pixel coordinates (u, v), in the targets' order.

    Raises:
        ConfigError: a target's mask is empty.
    """
    out = {}
    for name, mask in sample.targets.items():
        pts = spread_points(mask, n, erode, rng)
        if len(pts) == 0:
            raise ConfigError(f"{sample.source}: the mask of {name!r} is empty")
        out[name] = pts
    return out


# --- writing ----------------------------------------------------------------------------------------------------
def _rel(kind: str, index: int, shard_size: int, ext: str) -> str:
    return f"{kind}/{index // shard_size:04d}/{index:06d}.{ext}"


class DatasetWriter:
    """Writes a ``hiwe-pointing`` directory one sample at a time (:func:`write_dataset` in pieces)::

        with DatasetWriter(out_dir, version="v1") as w:
            for s in samples:
                w.add(s)
        manifest = w.manifest_path

    Args:
        out_dir: the directory (created; files of an earlier dataset there are overwritten, not removed).
        version: the data version recorded in the manifest (``data_version``).
        shard_size: image and mask files per sub-folder.
        n_points: answer points per object.
        seed: the answer points of sample ``i`` are drawn with ``default_rng([seed, i])``.

    The manifest is written by :meth:`close` (by leaving the ``with`` block without an error); a directory without
    one is unreadable, as it should be when writing failed half-way.
    """

    def __init__(self, out_dir: str | Path, *, version: str, shard_size: int = 1000, n_points: int = 5,
                 seed: int = 0) -> None:
        if shard_size < 1:
            raise ConfigError(f"shard_size must be >= 1, got {shard_size}")
        if n_points < 1:
            raise ConfigError(f"n_points must be >= 1, got {n_points}")
        self.root = Path(out_dir)
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "manifest.json").unlink(missing_ok=True)
        self.version, self.shard_size, self.n_points, self.seed = str(version), shard_size, n_points, seed
        self.manifest_path: Path | None = None
        self._images: dict[bytes, str] = {}
        self._digest = hashlib.sha256()
        self._n = 0
        self._kind, self._category, self._tags = Counter(), Counter(), {}
        self._file = open(self.root / "data.jsonl", "w", encoding="utf-8")  # closed by close()

    def add(self, s: PointingSample) -> None:
        """Write one sample (its image once per distinct image, its masks, its record)."""
        from PIL import Image

        i = self._n
        key = hashlib.sha1(s.image.tobytes() + repr(s.image.shape).encode()).digest()
        img_rel = self._images.get(key)
        if img_rel is None:
            img_rel = self._images[key] = _rel("images", len(self._images), self.shard_size, "png")
            (self.root / img_rel).parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(s.image).save(self.root / img_rel)
        mask_rel = _rel("masks", i, self.shard_size, "npz")
        (self.root / mask_rel).parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(self.root / mask_rel, **s.targets)
        answer = format_object_points(answer_points(s, self.n_points, np.random.default_rng([self.seed, i])))
        rec = {"id": f"{i:06d}", "image": img_rel,
               "conversations": [{"from": "human", "value": "<image>\n" + question(s)},
                                 {"from": "gpt", "value": answer}],
               "instruction": s.instruction, "masks": mask_rel, "kind": s.kind, "category": s.category,
               "source": s.source, "tags": s.tags}
        line = json.dumps(rec, ensure_ascii=False) + "\n"
        self._digest.update(line.encode("utf-8"))
        self._file.write(line)
        self._n += 1
        self._kind[s.kind] += 1
        self._category[s.category] += 1
        for k, v in s.tags.items():
            self._tags.setdefault(k, Counter())[v] += 1

    @property
    def counts(self) -> dict:
        """Samples so far: total, by kind, by category, by each tag's value; distinct images."""
        return {"samples": self._n, "images": len(self._images), "kind": dict(sorted(self._kind.items())),
                "category": dict(sorted(self._category.items())),
                "tags": {k: dict(sorted(c.items())) for k, c in sorted(self._tags.items())}}

    def close(self, extra: dict | None = None) -> Path:
        """Finish ``data.jsonl`` and write the manifest (``extra``: more entries, stored under ``generation``).
        Returns the manifest's path."""
        if self.manifest_path is not None:
            return self.manifest_path
        self._file.close()
        manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "data_version": self.version,
                    "counts": self.counts, "n_points": self.n_points, "shard_size": self.shard_size,
                    "sha256": self._digest.hexdigest()}
        if extra:
            manifest["generation"] = extra
        path = self.root / "manifest.json"
        path.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
        self.manifest_path = path
        return path

    def abort(self) -> None:
        """Stop without a manifest (the directory stays unreadable)."""
        self._file.close()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_dataset(out_dir: str | Path, samples: Iterable[PointingSample], *, version: str, shard_size: int = 1000,
                  n_points: int = 5, seed: int = 0, extra: dict | None = None) -> Path:
    """Write samples as a ``hiwe-pointing`` directory (streamed: ``samples`` may be a generator).

    Args:
        out_dir: the directory (created; files of an earlier dataset there are overwritten, not removed).
        samples: the samples.
        version: the data version recorded in the manifest (``data_version``).
        shard_size: image and mask files per sub-folder.
        n_points: answer points per object.
        seed: the answer points of sample ``i`` are drawn with ``default_rng([seed, i])``.
        extra: more manifest entries (generation settings and counts), stored under ``generation``.

    Returns:
        the manifest's path.
    """
    w = DatasetWriter(out_dir, version=version, shard_size=shard_size, n_points=n_points, seed=seed)
    try:
        for s in samples:
            w.add(s)
    except BaseException:
        w.abort()
        raise
    return w.close(extra)


# --- reading ----------------------------------------------------------------------------------------------------
def read_manifest(directory: str | Path) -> dict:
    """The manifest of a ``hiwe-pointing`` directory, checked.

    Raises:
        ConfigError: no manifest, not JSON, another format, or an unknown ``format_version``.
    """
    path = Path(directory) / "manifest.json"
    if not path.is_file():
        raise ConfigError(f"{directory} is not a hiwe-pointing dataset: no {path.name}")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not JSON ({e.msg})") from None
    if not isinstance(manifest, dict):
        raise ConfigError(f"{path}: expected a JSON object")
    if manifest.get("format") != FORMAT:
        raise ConfigError(f"{path}: format must be {FORMAT!r}, got {manifest.get('format')!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{path}: unknown format_version {manifest.get('format_version')!r}; this reader reads "
                          f"version {FORMAT_VERSION}")
    return manifest


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _sample(root: Path, rec: dict, where: str, cache: dict[str, np.ndarray]) -> PointingSample:
    if not isinstance(rec, dict):
        raise ValueError("not a JSON object")
    missing = [k for k in ("image", "masks", "instruction", "kind", "category", "source") if k not in rec]
    if missing:
        raise ValueError(f"missing {', '.join(missing)}")
    img_path, mask_path = root / rec["image"], root / rec["masks"]
    for p in (img_path, mask_path):
        if not p.is_file():
            raise FileNotFoundError(f"{where}: file {p} is missing")
    image = cache.get(rec["image"])
    if image is None:
        cache.clear()  # the samples of one view are consecutive: keep one image, shared by them
        image = cache[rec["image"]] = _read_png(img_path)
        image.setflags(write=False)
    with np.load(mask_path, allow_pickle=False) as z:
        targets = {k: z[k] for k in z.files}
    return PointingSample(image=image, instruction=rec["instruction"], targets=targets, kind=rec["kind"],
                          category=rec["category"], source=rec["source"], tags=dict(rec.get("tags") or {}))


def iter_dataset(directory: str | Path, *, strict: bool = False) -> Iterator[PointingSample]:
    """The samples of a ``hiwe-pointing`` directory, one at a time (images and masks read as they are yielded).

    Args:
        directory: written by :func:`write_dataset`.
        strict: raise on the first bad record, and at the end on a ``data.jsonl`` whose checksum differs from the
            manifest's; otherwise bad records are counted and skipped, one warning sums them up at the end, and a
            checksum mismatch is a warning.

    Raises:
        ConfigError: no manifest or data file, another format or format version; with ``strict``, a malformed
            record or one whose image or mask file is missing (the message names the file and the line).
    """
    root = Path(directory)
    manifest = read_manifest(root)
    data = root / "data.jsonl"
    if not data.is_file():
        raise ConfigError(f"{root} is not a complete hiwe-pointing dataset: no {data.name}")
    problems: list[str] = []
    raw = data.read_bytes()
    checksum_ok = hashlib.sha256(raw).hexdigest() == manifest.get("sha256")
    checksum_msg = f"{data}: sha256 differs from the manifest's (edited or truncated since it was written)"
    if not checksum_ok and not strict:
        warnings.warn(checksum_msg, stacklevel=2)
    skipped = 0
    cache: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(raw.decode("utf-8", errors="replace").splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{data} line {lineno}"
        try:
            sample = _sample(root, json.loads(line), where, cache)
        except FileNotFoundError as e:
            if strict:
                raise ConfigError(str(e)) from None
            problems.append(str(e))
        except (ValueError, TypeError, KeyError, OSError) as e:  # JSONDecodeError and ConfigError are ValueErrors
            msg = f"{where}: malformed record ({type(e).__name__}: {e})"
            if strict:
                raise ConfigError(msg) from None
            problems.append(msg)
        else:
            yield sample
            continue
        skipped += 1
    if not checksum_ok and strict:
        raise ConfigError(checksum_msg)
    if skipped:
        shown = "; ".join(problems[:3]) + (f"; and {len(problems) - 3} more" if len(problems) > 3 else "")
        warnings.warn(f"{root}: skipped {skipped} bad record(s): {shown}", stacklevel=2)


def read_dataset(directory: str | Path, *, strict: bool = False) -> list[PointingSample]:
    """Every sample of a ``hiwe-pointing`` directory (see :func:`iter_dataset`; samples of one view share their
    image array)."""
    return list(iter_dataset(directory, strict=strict))
