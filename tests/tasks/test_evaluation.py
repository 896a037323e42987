"""Evaluation: named predicates, success when all hold, a reason from the failing ones, extras as stored."""

import pytest

from hiwe.outcome import Evaluation


def test_judge_names_predicates_and_joins_the_failing_reasons_in_order():
    ev = Evaluation.judge([("a", True, "a failed"), ("b", False, "b failed"), ("c", False, "c failed")], x_m=0.5)
    assert ev.predicates == {"a": True, "b": False, "c": False}
    assert ev.success is False
    assert ev.reason == "b failed; c failed"
    assert ev.extras == {"x_m": 0.5}


def test_success_needs_every_predicate_and_says_nothing():
    ev = Evaluation.judge([("a", True, "a failed"), ("b", True, "b failed")])
    assert ev.success is True and ev.reason == ""


def test_an_empty_why_is_left_out_of_the_reason():
    ev = Evaluation.judge([("a", False, "a failed"), ("b", False, ""), ("c", False, "c failed")])
    assert ev.reason == "a failed; c failed" and not ev.success


def test_info_is_the_extras_then_the_reason_and_the_predicates_and_a_fresh_dict():
    ev = Evaluation.judge([("a", False, "no")], lifted_m=0.01, grasped=False)
    info = ev.info
    assert list(info) == ["lifted_m", "grasped", "reason", "predicates"] and info["reason"] == "no"
    assert info["predicates"] == {"a": False}
    info["extra"] = 1
    assert "extra" not in ev.info


def test_predicates_are_plain_bools_and_at_least_one_is_required():
    import numpy as np

    ev = Evaluation({"a": np.bool_(True)})
    assert type(ev.predicates["a"]) is bool
    with pytest.raises(ValueError):
        Evaluation({})
