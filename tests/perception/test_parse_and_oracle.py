"""The HiWE object-points format round-trips and rejects malformed answers; the oracle spreads its points."""

import numpy as np
import pytest

from hiwe.errors import PointParseError
from hiwe.perception.oracle import spread_points
from hiwe.perception.parse import format_object_points, parse_object_points


def test_round_trip():
    pts = {"red block": np.array([[10, 20], [30, 40], [50, 60]]), "target": np.array([[1, 2], [3, 4], [5, 6]])}
    text = format_object_points(pts)
    assert text == "{red block: (10, 20), (30, 40), (50, 60); target: (1, 2), (3, 4), (5, 6)}"
    back = parse_object_points(text, (256, 256))
    assert list(back) == ["red block", "target"]
    for k in pts:
        assert np.array_equal(back[k], pts[k])


def test_tolerates_surrounding_text_and_floats():
    out = parse_object_points("Sure! The points are:\n```\n{cup: (1.5, 2.25), (3,4),(5 , 6)}\n```", (10, 10))
    assert out["cup"].shape == (3, 2) and out["cup"][0, 1] == 2.25


@pytest.mark.parametrize(
    "text, match",
    [
        ("no braces here", "no {object"),
        ("{cup (1, 2)}", "cannot read"),
        ("{cup: 1, 2}", "expected \\(x, y\\)"),
        ("{cup: (1, 2), (3)}", "expected \\(x, y\\)"),
        ("{cup: (nan, 2)}", "non-finite"),
        ("{cup: (1, 2); cup: (3, 4)}", "twice"),
        ("{cup: (300, 2)}", "outside"),
        ("{}", "names no object"),
    ],
)
def test_malformed_answers_raise_typed_errors(text, match):
    with pytest.raises(PointParseError, match=match):
        parse_object_points(text, (256, 256))


def test_min_points():
    with pytest.raises(PointParseError, match="at least 3"):
        parse_object_points("{cup: (1, 2), (3, 4)}", min_points=3)


def test_spread_points_are_distinct_and_inside_the_mask():
    mask = np.zeros((64, 64), bool)
    mask[20:40, 10:50] = True
    pts = spread_points(mask, 5)
    assert len(pts) == 5 and len({tuple(p) for p in pts}) == 5
    assert all(mask[int(v), int(u)] for u, v in pts)
    # Spread: the points span most of the (eroded) mask, not the centre three times.
    assert np.ptp(pts[:, 0]) > 25 and np.ptp(pts[:, 1]) > 10
