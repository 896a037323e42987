"""HiWE's object-points answer format, written by every pointer and read back by one parser.

The format (PointVLM's, from the paper: ``{object: (x0, y0), ..., (xn, yn)}``), several objects separated by
``;`` inside one pair of braces::

    {red block: (120, 88), (131, 90), (125, 97); target: (60, 140), (75, 150), (68, 160)}

Coordinates are pixels (u = column, v = row) of the image the pointer was given. Object names are free text
without ``:;{}()``. Other answer formats (RoboPoint tuples, Qwen boxes, Molmo XML) convert to the same
``dict[str, (N, 2) array]``.
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PointParseError

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TUPLE = re.compile(rf"\(\s*({_NUM}|nan|inf)\s*,\s*({_NUM}|nan|inf)\s*\)", re.IGNORECASE)
_ENTRY = re.compile(r"([^:;{}()\[\],\n][^:;{}()\[\]\n]*?)\s*:\s*([^;{}]*)")


def format_object_points(points: dict[str, np.ndarray]) -> str:
    """Write named points in the HiWE format (pixels rounded to integers)."""
    parts = []
    for name, pts in points.items():
        if any(ch in name for ch in ":;{}()"):
            raise ValueError(f"object name {name!r} may not contain any of :;{{}}()")
        tuples = ", ".join(f"({round(float(u))}, {round(float(v))})" for u, v in np.asarray(pts).reshape(-1, 2))
        parts.append(f"{name}: {tuples}")
    return "{" + "; ".join(parts) + "}"


def parse_object_points(text: str, image_size: tuple[int, int] | None = None, *, min_points: int = 1
                        ) -> dict[str, np.ndarray]:
    """Parse a HiWE object-points answer.

    Args:
        text: the answer; text around the braces (reasoning, code fences) is ignored.
        image_size: (width, height); when given, every point must lie inside the image.
        min_points: minimum points per object.

    Returns:
        object name -> (N, 2) float64 pixel coordinates (u, v), in the answer's order.

    Raises:
        PointParseError: no ``{...}`` block, an entry without points, a non-finite or out-of-image coordinate,
            a duplicated object, or fewer than ``min_points`` points for an object.
    """
    m = re.search(r"\{([^{}]*)\}", text, re.DOTALL)
    if m is None:
        raise PointParseError(f"no {{object: (x, y), ...}} block in the answer: {text[:200]!r}")
    body = m.group(1)
    out: dict[str, np.ndarray] = {}
    for entry in filter(None, (e.strip() for e in body.split(";"))):
        em = _ENTRY.fullmatch(entry)
        if em is None:
            raise PointParseError(f"cannot read object entry {entry!r}; expected 'name: (x, y), (x, y), ...'")
        name, rest = em.group(1).strip().strip("'\""), em.group(2)
        tuples = _TUPLE.findall(rest)
        leftover = _TUPLE.sub("", rest).replace(",", "").strip()
        if not tuples or leftover:
            raise PointParseError(f"object {name!r}: expected (x, y) pixel tuples, got {rest.strip()!r}")
        pts = np.array([[float(a), float(b)] for a, b in tuples])
        if not np.all(np.isfinite(pts)):
            raise PointParseError(f"object {name!r}: non-finite coordinate in {rest.strip()!r}")
        if name in out:
            raise PointParseError(f"object {name!r} appears twice")
        if len(pts) < min_points:
            raise PointParseError(f"object {name!r}: {len(pts)} point(s), at least {min_points} required")
        if image_size is not None:
            w, h = image_size
            bad = (pts[:, 0] < -0.5) | (pts[:, 0] > w - 0.5) | (pts[:, 1] < -0.5) | (pts[:, 1] > h - 0.5)
            if bad.any():
                raise PointParseError(f"object {name!r}: point {pts[bad][0].tolist()} outside the {w}x{h} image")
        out[name] = pts
    if not out:
        raise PointParseError("the answer names no object")
    return out
