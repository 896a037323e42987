"""Pointer ``lite``: the small learned pointer of :mod:`hiwe.perception.lite.model`, from a checkpoint.

It sees only the RGB image and the instruction. The instruction decides which objects of its vocabulary are
asked for (relevance above ``threshold``); a referring question "Point at <expression>." asks for the one object
the expression names, and the expression itself conditions the heatmap (a pointer trained on referring data only,
e.g. RoboRefIt, has no task vocabulary: every instruction is such an expression). The image decides where each one
is: its heatmap, upsampled to the image; the connected pixels above 0.9 of the peak form the object's region, and
``n_points`` points are spread over it (:func:`region_points`). An object whose heatmap peak stays under
``presence`` is taken as not in view. It never reads task metadata, masks or simulator state. The answer is
written in HiWE's ``{object: (x, y), ...}`` text and parsed back, like every pointer's.

Checkpoints (:func:`save_checkpoint` / :func:`load_checkpoint`) are one ``torch.save`` file: the format name and
version, the vocabulary, the network's sizes, its weights, and how it was made (command, data version, metrics).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import ConfigError, PointingError
from hiwe.perception.oracle import spread_points
from hiwe.perception.parse import format_object_points, parse_object_points
from hiwe.types import CameraFrame, ObjectPoints2D

FORMAT = "hiwe-lite-pointer"
#: checkpoint format versions this code reads
FORMAT_VERSIONS = (1,)
#: the checkpoint shipped with the package (``hiwe train pointer`` wrote it; see its ``made_by``)
SHIPPED = Path(__file__).parent / "weights" / "lite_pointer.pt"


def save_checkpoint(path: str | Path, net: Any, *, made_by: dict, extra: dict | None = None) -> Path:
    """Write ``net`` (a :class:`~hiwe.perception.lite.model.LitePointNet`) and ``made_by`` (command, data version,
    metrics) to ``path`` (atomically: a temporary file renamed). ``extra``: more entries (optimizer state, ...)."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {"format": FORMAT, "format_version": FORMAT_VERSIONS[-1], "vocab": list(net.vocab),
            "net_config": net.config.as_dict(), "state_dict": net.state_dict(), "made_by": dict(made_by),
            "words": None if net.text.known is None else sorted(net.text.known)}
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(blob | (extra or {}), tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path) -> tuple[Any, dict]:
    """``(network in eval mode, the checkpoint's entries)`` from ``path``.

    Raises:
        ConfigError: no such file, not a lite-pointer checkpoint, or a format version this code does not know.
    """
    import torch

    from hiwe.perception.lite.model import LiteNetConfig, LitePointNet

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"lite pointer checkpoint {path} does not exist (train one: hiwe train pointer --help)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
        raise ConfigError(f"lite pointer checkpoint {path} cannot be read: {type(e).__name__}: {e}") from e
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise ConfigError(f"{path} is not a lite pointer checkpoint (format {FORMAT!r} expected)")
    if blob.get("format_version") not in FORMAT_VERSIONS:
        raise ConfigError(f"{path}: checkpoint format version {blob.get('format_version')!r} is not one this hiwe "
                          f"reads ({', '.join(map(str, FORMAT_VERSIONS))}); retrain it or use a matching hiwe")
    net = LitePointNet(blob["vocab"], LiteNetConfig(**blob["net_config"]))
    net.load_state_dict(blob["state_dict"])
    net.text.known = frozenset(blob["words"]) if blob.get("words") else None
    net.eval()
    return net, blob


#: a referring question (``hiwe point-eval``'s "Point at the lime block."): one object, named by the expression
REFER = re.compile(r"^\s*point at (?P<expression>.+?)\s*\.?\s*$", re.IGNORECASE)


def refer_expression(instruction: str) -> str | None:
    """The expression of a referring question ("Point at the lime block." -> "the lime block"), else None."""
    m = REFER.match(instruction)
    return m.group("expression") if m else None


def region_points(prob: np.ndarray, n: int, level: float = 0.9) -> np.ndarray:
    """(n, 2) pixel points (u, v) spread over the top of an (H, W) probability map.

    The region is the connected set of pixels at or above ``level`` times the peak that holds the peak; the points
    are spread over it by farthest-point sampling from its centre (eroded by a pixel, as long as that leaves
    ``n``), like the oracle over a mask. Measured on the test scenes (the shipped checkpoint): 98.4 % of such points
    fall inside their object, spread over 0.89 of the oracle's extent; a region at half the peak spreads wider but
    misses more (80 % at 0.7), and the skills that read an object's extent (a box lid's hinge, a jenga brick's face)
    need the spread. Fewer points when the region is tiny, (0, 2) when it is empty."""
    from scipy import ndimage

    region = prob >= level * float(prob.max())
    labels, _ = ndimage.label(region)
    top = labels[np.unravel_index(int(np.argmax(prob)), prob.shape)]
    if top:
        region = labels == top
    pts = spread_points(region, n, erode=1)
    return pts if len(pts) >= n else spread_points(region, n, erode=0)


def relevance_probs(net: Any, instruction: str) -> np.ndarray:
    """(V,) probability that ``instruction`` asks for each of ``net``'s vocabulary names."""
    import torch

    with torch.no_grad():
        return torch.sigmoid(net.relevance_logits([instruction]))[0].numpy()


def heatmap_probs(net: Any, image: Any, instruction: str, names: list[str], size: tuple[int, int]) -> np.ndarray:
    """(len(names), H, W) probability that each pixel of an (H, W) = ``size`` image is on each named object;
    ``image`` is the network's input, a (1, 3, S, S) tensor in [0, 1] (:func:`hiwe.perception.lite.model.preprocess`
    makes it from an RGB image)."""
    import torch
    import torch.nn.functional as F

    from hiwe.perception.lite.model import select_features

    with torch.no_grad():
        feats = select_features(net.encode_image(image), [0] * len(names))
        logits = net.heatmaps(feats, [instruction] * len(names), names)
        up = F.interpolate(logits[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]
        return torch.sigmoid(up).numpy()


class LitePointer:
    """The lite pointer (see the module docstring).

    Args:
        checkpoint: the checkpoint file (default: the shipped one).
        n_points: points per object (>= 3).
        threshold: relevance probability above which an object is asked for.
        presence: heatmap peak probability below which an asked-for object counts as not in view.
        threads: torch CPU threads (0: leave torch's setting).
    """

    name = "lite"

    @classmethod
    def from_config(cls, config: Any, relevant_objects: tuple[str, ...] = ()) -> LitePointer:
        """Build from the stage's :class:`~hiwe.perception.config.PointerConfig` (``n_points``, ``lite``);
        ``relevant_objects`` (task metadata) is never read."""
        lite = config.lite
        return cls(lite.checkpoint, n_points=config.n_points, threshold=lite.threshold, presence=lite.presence,
                   threads=lite.threads)

    def __init__(self, checkpoint: str | Path | None = None, *, n_points: int = 5, threshold: float = 0.5,
                 presence: float = 0.5, threads: int = 0) -> None:
        if n_points < 3:
            raise ConfigError(f"the lite pointer answers at least 3 points per object, got n_points={n_points}")
        import torch

        if threads:
            torch.set_num_threads(int(threads))
        self.checkpoint = Path(checkpoint) if checkpoint else SHIPPED
        self.net, self.meta = load_checkpoint(self.checkpoint)
        self.n_points, self.threshold, self.presence = n_points, float(threshold), float(presence)

    def relevant(self, instruction: str) -> dict[str, float]:
        """Vocabulary name -> probability that ``instruction`` asks for it (all names, in vocabulary order)."""
        return {n: float(v) for n, v in zip(self.net.vocab, relevance_probs(self.net, instruction))}

    def heatmaps(self, rgb: np.ndarray, instruction: str, names: list[str]) -> np.ndarray:
        """(len(names), H, W) probability that each image pixel is on each named object (image size of ``rgb``)."""
        from hiwe.perception.lite.model import preprocess

        return heatmap_probs(self.net, preprocess(rgb, self.net.config.image_size), instruction, names, rgb.shape[:2])

    def point(self, frame: CameraFrame, instruction: str) -> ObjectPoints2D:
        """Named points on ``frame`` for every object ``instruction`` asks for that is in view.

        Raises:
            PointingError: the instruction asks for nothing the pointer knows, or nothing asked for is in view.
        """
        expression = refer_expression(instruction)
        if expression is None and not self.net.vocab:  # a referring-only pointer (trained on RoboRefIt, say)
            expression = instruction.strip().rstrip(".")
        rel = {} if expression is not None else self.relevant(instruction)
        names = [expression] if expression is not None else [n for n, p in rel.items() if p >= self.threshold]
        if not names:
            best = max(rel, key=rel.get) if rel else None
            raise PointingError(f"lite pointer: the instruction {instruction!r} names nothing it knows (most likely "
                                f"{best!r} at p = {rel.get(best, 0.0):.2f} < {self.threshold}); it knows "
                                f"{', '.join(self.net.vocab)}")
        probs = self.heatmaps(frame.rgb, instruction, names)
        points, missing = {}, []
        for name, prob in zip(names, probs):
            peak = float(prob.max())
            if peak < self.presence:
                missing.append(f"{name} (peak {peak:.2f})")
                continue
            pts = region_points(prob, self.n_points)
            if len(pts):
                points[name] = pts
        if not points:
            raise PointingError(f"lite pointer: none of {names} is in view in camera {frame.name}: "
                                f"{', '.join(missing)}")
        text = format_object_points(points)
        return ObjectPoints2D(camera=frame.name, points=parse_object_points(text, frame.size), raw_text=text)
