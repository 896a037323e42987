"""Every pointing-answer format: real-format examples convert to pixels of the original image; malformed ones
raise PointParseError."""

import numpy as np
import pytest

from hiwe.errors import ConfigError, PointParseError
from hiwe.perception.formats import (
    CoordFrame,
    box_points,
    detect_format,
    format_robopoint,
    parse_answer,
    parse_hiwe,
    parse_molmo,
    parse_qwen2,
    parse_qwen_json,
    parse_robopoint,
)
from hiwe.perception.vlm import clean_name, fill_prompt, in_image, smart_resize

SIZE = (640, 480)  # (width, height) of the original image


def test_coord_frames_convert_to_original_pixels():
    assert np.allclose(CoordFrame("norm1").to_pixels([[0.5, 0.25]], SIZE), [[320, 120]])
    assert np.allclose(CoordFrame("norm1000").to_pixels([[500, 250]], SIZE), [[320, 120]])
    assert np.allclose(CoordFrame("percent").to_pixels([[50, 25]], SIZE), [[320, 120]])
    assert np.allclose(CoordFrame("pixel").to_pixels([[3, 4]], SIZE), [[3, 4]])
    # Qwen2.5-VL: pixels of the processor-resized image (644 x 476 for a 640 x 480 image) scale back.
    assert np.allclose(CoordFrame("pixel", (644, 476)).to_pixels([[644, 238]], SIZE), [[640, 240]])
    with pytest.raises(ValueError):
        CoordFrame("inches")


def test_hiwe_format_in_the_prompted_coordinates():
    out = parse_hiwe("{red block: (500, 500), (250, 750); target: (0, 1000)}", SIZE, CoordFrame("norm1000"))
    assert out.format == "hiwe"
    assert np.allclose(out.points["red block"], [[320, 240], [160, 360]])
    assert np.allclose(out.points["target"], [[0, 480]])


def test_robopoint_normalised_floats_integer_pixels_and_boxes():
    # RoboPoint's README answer style.
    out = parse_robopoint("[(0.461, 0.527), (0.498, 0.521), (0.506, 0.580)]", SIZE)
    assert np.allclose(out.points["object"][0], [0.461 * 640, 0.527 * 480])
    assert out.points["object"].shape == (3, 2) and not out.boxes
    ints = parse_robopoint("[(120, 88), (131, 90)]", SIZE)
    assert np.allclose(ints.points["object"], [[120, 88], [131, 90]])
    box = parse_robopoint("[(0.1, 0.2, 0.3, 0.4)]", SIZE, name="cup")
    assert np.allclose(box.boxes["cup"], [[64, 96, 192, 192]])
    assert np.allclose(box.all_points()["cup"][0], [128, 144])  # the box's centre comes first
    # Integer pixels of a resized image the model saw scale back too.
    scaled = parse_robopoint("[(32, 24)]", SIZE, pixel_size=(64, 48))
    assert np.allclose(scaled.points["object"], [[320, 240]])


def test_robopoint_writer_round_trips():
    pts = np.array([[320.0, 240.0], [64.0, 48.0]])
    assert np.allclose(parse_robopoint(format_robopoint(pts, SIZE), SIZE).points["object"], pts)


def test_qwen2_box_tokens_and_points():
    text = ("<|object_ref_start|>the red cup<|object_ref_end|><|box_start|>(100,200),(300,400)<|box_end|> and "
            "<|object_ref_start|>plate<|object_ref_end|><|box_start|>(500,500)<|box_end|>"
            "<|box_start|>(0,0),(1000,1000)<|box_end|>")
    out = parse_qwen2(text, SIZE)
    assert np.allclose(out.boxes["the red cup"], [[64, 96, 192, 192]])
    assert np.allclose(out.points["plate"], [[320, 240]])
    assert np.allclose(out.boxes["plate"], [[0, 0, 640, 480]])  # a box without its own ref takes the last one


def test_qwen25_json_in_resized_pixels_inside_a_fence():
    text = ('Here you go:\n```json\n[\n  {"bbox_2d": [322, 119, 644, 357], "label": "mug"},\n'
            '  {"point_2d": [161, 238], "label": "spoon"}\n]\n```')
    out = parse_qwen_json(text, SIZE, coords=CoordFrame("pixel", (644, 476)))
    assert np.allclose(out.boxes["mug"], [[320, 120, 640, 360]])
    assert np.allclose(out.points["spoon"], [[160, 240]])
    # Qwen3-VL writes the same JSON in 0-1000.
    q3 = parse_qwen_json('{"point_2d": [250, 500], "label": "spoon"}', SIZE, coords=CoordFrame("norm1000"))
    assert np.allclose(q3.points["spoon"], [[160, 240]])


def test_molmo_point_and_points_tags_in_percent():
    text = ('<point x="50.0" y="25.0" alt="cup">cup</point> '
            '<points x1="10" y1="10" x2="90.5" y2="50" alt="apples">apples</points>')
    out = parse_molmo(text, SIZE)
    assert np.allclose(out.points["cup"], [[320, 120]])
    assert np.allclose(out.points["apples"], [[64, 48], [579.2, 240]])


@pytest.mark.parametrize("text, fmt", [
    ("{cup: (1, 2)}", "hiwe"),
    ("[(0.5, 0.5)]", "robopoint"),
    ("<|box_start|>(1,2)<|box_end|>", "qwen2"),
    ('[{"point_2d": [1, 2]}]', "qwen_json"),
    ('<point x="1" y="2">a</point>', "molmo"),
    ("I cannot see that.", None),
])
def test_format_detection(text, fmt):
    assert detect_format(text) == fmt


def test_auto_parse_dispatches_with_the_family_coordinates():
    coords = CoordFrame("pixel", (644, 476))
    out = parse_answer('```json\n[{"point_2d": [322, 238], "label": "cup"}]\n```', SIZE, coords=coords)
    assert out.format == "qwen_json" and np.allclose(out.points["cup"], [[320, 240]])
    assert np.allclose(parse_answer("{cup: (322, 238)}", SIZE, coords=coords).points["cup"], [[320, 240]])


@pytest.mark.parametrize("fmt, text, match", [
    ("hiwe", "{cup (1, 2)}", "cannot read"),
    ("hiwe", "the cup is on the left", "no \\{object"),
    ("robopoint", "no tuples at all", "no \\(x, y\\)"),
    ("robopoint", "[(0.1, 0.2, 0.3)]", "3 numbers"),
    ("robopoint", "[(0.1, abc)]", "other than numbers"),
    ("qwen2", "<|box_start|>(1,2),(3,4)", "unbalanced"),
    ("qwen2", "a cup", "no <\\|box_start"),
    ("qwen2", "<|box_start|>(1,2),(3,4),(5,6)<|box_end|>", "3 tuples"),
    ("qwen2", "<|box_start|>left side<|box_end|>", "expected \\(x, y\\)"),
    ("qwen_json", "no json here", "no JSON"),
    ("qwen_json", '[{"bbox_2d": [1, 2, 3, 4], "label": "cup"', "invalid JSON"),
    ("qwen_json", '[{"label": "cup"}]', "neither bbox_2d nor point_2d"),
    ("qwen_json", '[{"bbox_2d": [1, 2, 3], "label": "cup"}]', "4 numbers"),
    ("qwen_json", '[{"point_2d": ["a", 2]}]', "2 numbers"),
    ("qwen_json", "[]", "empty list"),
    ("qwen_json", "[3]", "not an object"),
    ("molmo", "the cup", "no <point>"),
    ("molmo", '<point x="abc" y="2">cup</point>', "not numbers"),
    ("molmo", '<points alt="x">x</points>', "no x1/y1"),
    ("auto", "I am not sure where it is.", "no points in any known format"),
    ("auto", "   ", "empty"),
])
def test_malformed_answers_raise_typed_errors(fmt, text, match):
    with pytest.raises(PointParseError, match=match):
        parse_answer(text, SIZE, fmt)


def test_unknown_format_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown answer format"):
        parse_answer("{cup: (1, 2)}", SIZE, "llava")


def test_box_points_lie_inside_the_box():
    pts = box_points(np.array([10, 20, 50, 100]), 5)
    assert np.allclose(pts[0], [30, 60]) and len(pts) == 5
    assert np.all((pts[:, 0] > 10) & (pts[:, 0] < 50) & (pts[:, 1] > 20) & (pts[:, 1] < 100))


def test_smart_resize_matches_the_transformers_processor():
    tf = pytest.importorskip("transformers.models.qwen2_vl.image_processing_pil_qwen2_vl")
    for h, w in [(480, 640), (256, 256), (100, 130), (20, 30), (3000, 4000), (56, 5000)]:
        assert smart_resize(h, w, 28, 3136, 12845056) == tuple(tf.smart_resize(h, w, 28, 3136, 12845056))


def test_prompt_helpers():
    p = fill_prompt("Do {instruction} with {n_points} points in {x: (u, v)}; {coordinates}.", " lift it ", 3, "0-1000")
    assert p == "Do lift it with 3 points in {x: (u, v)}; 0-1000."
    assert clean_name("cup (red): left") == "cup red left" and clean_name("{}") == "object"
    assert in_image(np.array([[0, 0], [639.4, 479.4], [639.6, 0], [-0.6, 3]]), SIZE).tolist() == [
        True, True, False, False]
