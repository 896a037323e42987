"""Every pointing-answer format HiWE reads, converted to named points in pixels of the *original* image.

Formats (specs/formats.md, "Point prediction"):

``hiwe``
    HiWE's own ``{object: (x, y), ...; other: (x, y), ...}`` (:mod:`hiwe.perception.parse`), in whatever
    coordinates the prompt asked for (``coords``).
``robopoint``
    RoboPoint's ``[(0.461, 0.527), (0.498, 0.521)]``: 2-tuples are points, 4-tuples boxes ``(x0, y0, x1, y1)``;
    floats are normalised to the image size, integers are pixels of the image the model saw.
``qwen2``
    Qwen2-VL grounding, ``<|object_ref_start|>cup<|object_ref_end|><|box_start|>(x1,y1),(x2,y2)<|box_end|>``
    (one tuple inside the box tokens is a point), coordinates in [0, 1000).
``qwen_json``
    Qwen2.5-VL / Qwen3-VL JSON, ``[{"bbox_2d": [x1, y1, x2, y2], "point_2d": [x, y], "label": "cup"}]``, often in a
    ```json fence. Qwen2.5-VL writes pixels of the processor-resized image (``coords=CoordFrame("pixel", (w, h))``
    with ``w, h = grid_w * 14, grid_h * 14``); Qwen3-VL writes 0-1000 (``CoordFrame("norm1000")``).
``molmo``
    ``<point x="61.5" y="40.6" alt="cup">cup</point>`` and ``<points x1=".." y1=".." x2=".." y2=".." alt="..">``,
    coordinates in percent.

Every parser returns a :class:`ParsedAnswer` (points and boxes per object, pixels of the original image, which
may lie outside it: a caller decides what to do with those) or raises :class:`~hiwe.errors.PointParseError`.
:func:`parse_answer` picks a parser by name, or detects the format (``"auto"``).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

import numpy as np

from hiwe.errors import ConfigError, PointParseError
from hiwe.perception.parse import parse_object_points

#: Coordinate kinds: pixels of an image of a given size, or fractions of the width/height on some scale.
COORD_KINDS = ("pixel", "norm1", "norm1000", "percent")
_SCALE = {"norm1": 1.0, "norm1000": 1000.0, "percent": 100.0}
#: Name given to the points of answers that name no object (RoboPoint tuples, unlabelled boxes).
DEFAULT_NAME = "object"


@dataclass(frozen=True)
class CoordFrame:
    """What a model's numbers mean, and how they map to pixels (u, v) of the original image.

    Attributes:
        kind: ``pixel`` (pixels of an image of size ``size``), ``norm1`` ([0, 1]), ``norm1000`` ([0, 1000]) or
            ``percent`` ([0, 100]) of the width and height.
        size: (width, height) of the image the ``pixel`` numbers refer to (Qwen2.5-VL: the processor-resized
            image); None = the original image.

    The conversion follows the package convention that normalised coordinates are u / W and v / H.
    """

    kind: str = "pixel"
    size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        if self.kind not in COORD_KINDS:
            raise ValueError(f"coordinate kind must be one of {COORD_KINDS}, got {self.kind!r}")
        if self.size is not None and (len(self.size) != 2 or min(self.size) <= 0):
            raise ValueError(f"size must be a positive (width, height), got {self.size!r}")

    def to_pixels(self, xy: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
        """(N, 2) model coordinates -> (N, 2) float pixels of an image of ``image_size`` = (width, height)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        w, h = image_size
        if self.kind == "pixel":
            if self.size is None:
                return xy.copy()
            return xy * np.array([w / self.size[0], h / self.size[1]])
        s = _SCALE[self.kind]
        return xy / s * np.array([w, h])

    def boxes_to_pixels(self, boxes: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
        """(M, 4) boxes (x0, y0, x1, y1) -> pixels, corners ordered so that x0 <= x1 and y0 <= y1."""
        b = np.asarray(boxes, dtype=float).reshape(-1, 4)
        p0 = self.to_pixels(b[:, :2], image_size)
        p1 = self.to_pixels(b[:, 2:], image_size)
        return np.concatenate([np.minimum(p0, p1), np.maximum(p0, p1)], axis=1)

    def describe(self, image_size: tuple[int, int] | None = None) -> str:
        """The coordinate convention in words, for a prompt."""
        if self.kind == "pixel":
            w, h = self.size or image_size or (None, None)
            dims = f" in this {w}x{h} image" if w else ""
            return f"x and y are integer pixel coordinates{dims} (x from the left edge, y from the top edge)"
        if self.kind == "norm1":
            return ("x and y are numbers between 0 and 1: the position as a fraction of the image width and height "
                    "(0 is the left or top edge, 1 the right or bottom edge)")
        top = "1000" if self.kind == "norm1000" else "100"
        return (f"x and y are integers from 0 to {top}: the position relative to the image width and height "
                f"(0 is the left or top edge, {top} the right or bottom edge)")


@dataclass(frozen=True)
class ParsedAnswer:
    """A parsed pointing answer, in pixels of the original image (possibly outside it).

    Attributes:
        points: object name -> (N, 2) float64 (u, v) pixels, in the answer's order.
        boxes: object name -> (M, 4) float64 boxes (u0, v0, u1, v1), pixels, u0 <= u1, v0 <= v1.
        format: the format it was read as.
    """

    points: dict[str, np.ndarray] = field(default_factory=dict)
    boxes: dict[str, np.ndarray] = field(default_factory=dict)
    format: str = ""

    def all_points(self, points_per_box: int = 5) -> dict[str, np.ndarray]:
        """Points per object, each box contributing :func:`box_points` (centre first); objects in answer order."""
        out: dict[str, list[np.ndarray]] = {}
        for name, pts in self.points.items():
            out.setdefault(name, []).append(pts)
        for name, boxes in self.boxes.items():
            for b in boxes:
                out.setdefault(name, []).append(box_points(b, points_per_box))
        return {k: np.concatenate(v) for k, v in out.items()}


def box_points(box: np.ndarray, n: int = 5) -> np.ndarray:
    """``n`` (1..5) points inside a box (u0, v0, u1, v1): its centre, then the centres of its four quarters."""
    u0, v0, u1, v1 = (float(x) for x in box)
    cu, cv, du, dv = (u0 + u1) / 2, (v0 + v1) / 2, (u1 - u0) / 4, (v1 - v0) / 4
    pts = [(cu, cv), (cu - du, cv - dv), (cu + du, cv - dv), (cu + du, cv + dv), (cu - du, cv + dv)]
    if not 1 <= n <= len(pts):
        raise ValueError(f"points per box must be 1..{len(pts)}, got {n}")
    return np.array(pts[:n])


def _finite(values: list[float], what: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(a)):
        raise PointParseError(f"{what}: non-finite coordinate in {values}")
    return a


def _add(store: dict[str, list], name: str, item: np.ndarray) -> None:
    store.setdefault(name, []).append(item)


def _add_point_or_box(points: dict[str, list], boxes: dict[str, list], name: str, vals: list[float],
                      frame: CoordFrame, image_size: tuple[int, int]) -> bool:
    """Add 2 numbers (x, y) in ``frame`` to ``points``, 4 (x0, y0, x1, y1) to ``boxes``, as pixels of the
    (W, H) image; False (nothing added) for any other count."""
    if len(vals) == 2:
        _add(points, name, frame.to_pixels(vals, image_size)[0])
    elif len(vals) == 4:
        _add(boxes, name, frame.boxes_to_pixels(vals, image_size)[0])
    else:
        return False
    return True


def _stack(store: dict[str, list], width: int) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, dtype=float).reshape(-1, width) for k, v in store.items()}


# --- HiWE -------------------------------------------------------------------------------------------------------
def parse_hiwe(text: str, image_size: tuple[int, int], coords: CoordFrame | None = None) -> ParsedAnswer:
    """HiWE ``{object: (x, y), ...}`` in ``coords`` (default: pixels of the original image)."""
    coords = coords or CoordFrame()
    raw = parse_object_points(text)
    return ParsedAnswer(points={k: coords.to_pixels(v, image_size) for k, v in raw.items()}, format="hiwe")


# --- RoboPoint --------------------------------------------------------------------------------------------------
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RP_TUPLE = re.compile(r"\(\s*([^()]*?)\s*\)")


def parse_robopoint(text: str, image_size: tuple[int, int], *, name: str = DEFAULT_NAME,
                    pixel_size: tuple[int, int] | None = None) -> ParsedAnswer:
    """RoboPoint tuples: ``[(x, y), ...]`` points and ``(x0, y0, x1, y1)`` boxes, under one object ``name``.

    A tuple is normalised when any of its numbers is written with a decimal point (RoboPoint's rule), else
    integer pixels of the image the model saw (``pixel_size``, default the original image). Always give the real
    image size: RoboPoint's own parser defaults to 640x480.

    Raises:
        PointParseError: no tuple, a tuple that is not 2 or 4 numbers, a non-number inside a tuple.
    """
    points: dict[str, list] = {}
    boxes: dict[str, list] = {}
    tuples = _RP_TUPLE.findall(text)
    if not tuples:
        raise PointParseError(f"no (x, y) tuples in the answer: {text[:200]!r}")
    num = re.compile(rf"^{_NUM}$")
    for body in tuples:
        parts = [p.strip() for p in body.split(",")]
        if not all(num.match(p) for p in parts):
            raise PointParseError(f"tuple ({body}) holds something other than numbers")
        vals = _finite([float(p) for p in parts], "RoboPoint answer")
        normalised = any(("." in p) or ("e" in p.lower()) for p in parts)
        frame = CoordFrame("norm1") if normalised else CoordFrame("pixel", pixel_size)
        if not _add_point_or_box(points, boxes, name, vals, frame, image_size):
            raise PointParseError(f"tuple ({body}) has {len(vals)} numbers; points have 2, boxes 4")
    return ParsedAnswer(points=_stack(points, 2), boxes=_stack(boxes, 4), format="robopoint")


def format_robopoint(points: np.ndarray, image_size: tuple[int, int], decimals: int = 3) -> str:
    """Write (N, 2) pixels as a RoboPoint answer (normalised floats), e.g. for training data."""
    w, h = image_size
    pts = np.asarray(points, dtype=float).reshape(-1, 2) / np.array([w, h])
    return "[" + ", ".join(f"({u:.{decimals}f}, {v:.{decimals}f})" for u, v in pts) + "]"


# --- Qwen2-VL ---------------------------------------------------------------------------------------------------
_Q2_REF = re.compile(r"<\|object_ref_start\|>(.*?)<\|object_ref_end\|>", re.DOTALL)
_Q2_BOX = re.compile(r"<\|box_start\|>(.*?)<\|box_end\|>", re.DOTALL)
_Q2_TUPLE = re.compile(rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)")


def parse_qwen2(text: str, image_size: tuple[int, int], *, coords: CoordFrame | None = None,
                name: str = DEFAULT_NAME) -> ParsedAnswer:
    """Qwen2-VL grounding tokens; each box takes the name of the nearest ``<|object_ref_start|>`` before it.

    ``<|box_start|>(x1,y1),(x2,y2)<|box_end|>`` is a box, ``<|box_start|>(x,y)<|box_end|>`` a point; coordinates
    are 0-1000 (``coords`` overrides).

    Raises:
        PointParseError: no box tokens, an unclosed ``<|box_start|>``, a box that is not 1 or 2 (x, y) tuples.
    """
    coords = coords or CoordFrame("norm1000")
    if text.count("<|box_start|>") != text.count("<|box_end|>"):
        raise PointParseError(f"unbalanced <|box_start|>/<|box_end|> tokens in {text[:200]!r}")
    matches = list(_Q2_BOX.finditer(text))
    if not matches:
        raise PointParseError(f"no <|box_start|>...<|box_end|> in the answer: {text[:200]!r}")
    refs = [(m.end(), m.group(1).strip()) for m in _Q2_REF.finditer(text)]
    points: dict[str, list] = {}
    boxes: dict[str, list] = {}
    for m in matches:
        label = next((r for end, r in reversed(refs) if end <= m.start()), "") or name
        body = m.group(1)
        tuples = _Q2_TUPLE.findall(body)
        if _Q2_TUPLE.sub("", body).replace(",", "").strip():
            raise PointParseError(f"box for {label!r}: expected (x, y) tuples, got {body.strip()!r}")
        vals = _finite([float(x) for t in tuples for x in t], f"box for {label!r}")
        if not _add_point_or_box(points, boxes, label, vals, coords, image_size):  # 1 (x, y) tuple or 2
            raise PointParseError(f"box for {label!r} has {len(tuples)} tuples; a point has 1, a box 2")
    return ParsedAnswer(points=_stack(points, 2), boxes=_stack(boxes, 4), format="qwen2")


# --- Qwen2.5-VL / Qwen3-VL JSON ---------------------------------------------------------------------------------
_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.DOTALL | re.IGNORECASE)


def _json_payload(text: str):
    m = _FENCE.search(text)
    body = m.group(1) if m else text
    starts = [i for i in (body.find("["), body.find("{")) if i >= 0]
    if not starts:
        raise PointParseError(f"no JSON in the answer: {text[:200]!r}")
    try:
        obj, _ = json.JSONDecoder().raw_decode(body[min(starts):])
    except json.JSONDecodeError as e:
        raise PointParseError(f"invalid JSON in the answer ({e.msg} at char {e.pos}): {text[:200]!r}") from None
    return obj


def parse_qwen_json(text: str, image_size: tuple[int, int], *, coords: CoordFrame | None = None,
                    name: str = DEFAULT_NAME) -> ParsedAnswer:
    """Qwen2.5-VL / Qwen3-VL JSON: a list (or one object) of ``{"bbox_2d"|"point_2d": [...], "label": ...}``.

    ``coords``: Qwen2.5-VL writes pixels of the processor-resized image, ``CoordFrame("pixel", (grid_w * 14,
    grid_h * 14))``; Qwen3-VL writes ``CoordFrame("norm1000")``. Default: pixels of the original image.

    Raises:
        PointParseError: no or invalid JSON, an item without ``bbox_2d``/``point_2d``, wrong lengths, non-numbers.
    """
    coords = coords or CoordFrame()
    obj = _json_payload(text)
    items = obj if isinstance(obj, list) else [obj]
    if not items:
        raise PointParseError("the JSON answer is an empty list")
    points: dict[str, list] = {}
    boxes: dict[str, list] = {}
    for item in items:
        if not isinstance(item, dict):
            raise PointParseError(f"JSON item {item!r} is not an object with bbox_2d/point_2d")
        label = str(item.get("label") or name).strip() or name
        if "point_2d" not in item and "bbox_2d" not in item:
            raise PointParseError(f"JSON item {item!r} has neither bbox_2d nor point_2d")
        for key, n, store in (("point_2d", 2, points), ("bbox_2d", 4, boxes)):
            if key not in item:
                continue
            v = item[key]
            if not isinstance(v, (list, tuple)) or len(v) != n or not all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                raise PointParseError(f"{label!r}: {key} must be {n} numbers, got {v!r}")
            vals = _finite(list(v), f"{label!r} {key}")
            conv = coords.to_pixels(vals, image_size)[0] if n == 2 else coords.boxes_to_pixels(vals, image_size)[0]
            _add(store, label, conv)
    return ParsedAnswer(points=_stack(points, 2), boxes=_stack(boxes, 4), format="qwen_json")


# --- Molmo ------------------------------------------------------------------------------------------------------
_MOLMO_TAG = re.compile(r"<(points?)\b([^>]*)>(.*?)</\1>|<(points?)\b([^>]*)/>", re.DOTALL | re.IGNORECASE)
_ATTR = re.compile(r'([A-Za-z_][\w-]*)\s*=\s*"([^"]*)"')


def parse_molmo(text: str, image_size: tuple[int, int], *, coords: CoordFrame | None = None,
                name: str = DEFAULT_NAME) -> ParsedAnswer:
    """Molmo XML: ``<point x y alt>text</point>`` and ``<points x1 y1 x2 y2 ... alt>text</points>``, in percent.

    Raises:
        PointParseError: no point tag, a missing or non-numeric coordinate, x_i without its y_i.
    """
    coords = coords or CoordFrame("percent")
    points: dict[str, list] = {}
    found = False
    for m in _MOLMO_TAG.finditer(text):
        found = True
        tag = (m.group(1) or m.group(4)).lower()
        attrs = dict(_ATTR.findall(m.group(2) if m.group(1) else m.group(5)))
        inner = (m.group(3) or "").strip()
        label = (attrs.get("alt") or inner or name).strip()
        pairs: list[tuple[str, str]] = []
        if tag == "point":
            pairs = [(attrs.get("x", ""), attrs.get("y", ""))]
        else:
            i = 1
            while f"x{i}" in attrs or f"y{i}" in attrs:
                pairs.append((attrs.get(f"x{i}", ""), attrs.get(f"y{i}", "")))
                i += 1
            if not pairs:
                raise PointParseError(f"<points> for {label!r} has no x1/y1 attributes")
        for xs, ys in pairs:
            try:
                vals = _finite([float(xs), float(ys)], f"point for {label!r}")
            except ValueError:
                raise PointParseError(f"point for {label!r}: x={xs!r} y={ys!r} are not numbers") from None
            _add(points, label, coords.to_pixels(vals, image_size)[0])
    if not found:
        raise PointParseError(f"no <point>/<points> tag in the answer: {text[:200]!r}")
    return ParsedAnswer(points=_stack(points, 2), format="molmo")


# --- dispatch ---------------------------------------------------------------------------------------------------
FORMATS = ("hiwe", "robopoint", "qwen2", "qwen_json", "molmo")


def detect_format(text: str) -> str | None:
    """The format an answer looks like, or None."""
    if "<|box_start|>" in text:
        return "qwen2"
    if re.search(r"<points?\b", text, re.IGNORECASE):
        return "molmo"
    if re.search(r'"(?:bbox_2d|point_2d)"', text):
        return "qwen_json"
    if re.search(r"\{[^{}]*:\s*\(", text):
        return "hiwe"
    if re.search(r"\(\s*" + _NUM + r"\s*,", text):
        return "robopoint"
    return None


def parse_answer(text: str, image_size: tuple[int, int], fmt: str = "auto", *, coords: CoordFrame | None = None,
                 name: str = DEFAULT_NAME) -> ParsedAnswer:
    """Parse a pointing answer in format ``fmt`` (one of :data:`FORMATS`, or ``auto`` to detect it).

    Args:
        text: the model's answer.
        image_size: (width, height) of the original image.
        fmt: the format name, or ``auto``.
        coords: the coordinate frame of ``hiwe`` and ``qwen_json`` answers (what the prompt or the model family
            uses); ``qwen2`` and ``molmo`` answers keep their own (0-1000, percent), RoboPoint its float/int rule
            (integers as pixels of ``coords.size`` when that is a pixel frame).
        name: the object name for answers that name none.

    Raises:
        PointParseError: nothing recognisable, or the format's own errors.
        ConfigError: an unknown format name.
    """
    if not isinstance(text, str) or not text.strip():
        raise PointParseError("the answer is empty")
    if fmt == "auto":
        fmt = detect_format(text) or ""
        if not fmt:
            raise PointParseError(f"no points in any known format ({', '.join(FORMATS)}) in {text[:200]!r}")
    if fmt == "hiwe":
        return parse_hiwe(text, image_size, coords)
    if fmt == "robopoint":
        px = coords.size if coords is not None and coords.kind == "pixel" else None
        return parse_robopoint(text, image_size, name=name, pixel_size=px)
    if fmt == "qwen2":
        return parse_qwen2(text, image_size, name=name)
    if fmt == "qwen_json":
        return parse_qwen_json(text, image_size, coords=coords, name=name)
    if fmt == "molmo":
        return parse_molmo(text, image_size, name=name)
    raise ConfigError(f"unknown answer format {fmt!r}; valid: auto, {', '.join(FORMATS)}")
