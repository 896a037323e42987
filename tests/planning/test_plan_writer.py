"""The one plan writer (``move_line``), planning errors' ``step`` / ``line``, and the one workspace check."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from hiwe.errors import OutOfWorkspaceError, PlanningError, PlanParseError, PlanValidationError
from hiwe.geometry.rotations import gripper_rotation
from hiwe.planning.protocol import move_line, parse_plan, plan_to_json, plan_to_text, yaw_for
from hiwe.types import GripperCommand, Waypoint, Workspace

WS = Workspace()


def _scripted_lines(rng: np.random.Generator) -> list[str]:
    """A plan written the way the rules skills and the task reference solutions write theirs."""
    lines = ["open"]
    for k in range(6):
        p = rng.uniform([0.1, -0.4, 0.0], [0.7, 0.4, 0.5])
        kind = k % 3
        if kind == 0:
            lines.append(move_line(p, approach="down", yaw=float(rng.uniform(-90, 90)), decimals=3, note="named"))
        elif kind == 1:
            lines.append(move_line(p, approach=rng.normal(size=3), closing=rng.normal(size=3), linear=True))
        else:
            lines.append(move_line(p, linear=bool(rng.integers(2))))
    lines += [move_line([0.4, 0.1, 0.03], approach="down", yaw=0.0, linear=True, grasp="red block"), "close"]
    return lines


@pytest.mark.parametrize("seed", range(5))
def test_scripted_lines_parse_and_round_trip_through_both_forms(seed):
    lines = _scripted_lines(np.random.default_rng(seed))
    plan = parse_plan("\n".join(lines), WS, object_names=["red block"])
    assert len(plan.steps) == len(lines) and plan.steps[0] is GripperCommand.OPEN
    assert isinstance(plan.steps[-2], Waypoint) and plan.steps[-2].grasp == "red block"
    for written in (plan_to_text(plan), plan_to_json(plan)):
        again = parse_plan(written, WS, object_names=["red block"])
        assert len(again.steps) == len(plan.steps)
        for a, b in zip(plan.steps, again.steps):
            if isinstance(a, GripperCommand):
                assert a is b
                continue
            assert np.array_equal(a.position, b.position) and a.yaw_deg == b.yaw_deg
            assert a.linear == b.linear and a.grasp == b.grasp
            assert (a.approach is None) == (b.approach is None)
            if a.approach is not None:
                assert np.allclose(a.approach, b.approach, atol=1e-12)


def test_move_line_writes_the_position_and_the_yaw_from_the_closing_direction():
    line = move_line(np.array([0.45, -0.00004, 0.2]), approach=np.array([0.0, 0.0, -2.0]), closing=[1.0, 0.0, 0.0])
    wp = parse_plan(line, WS).waypoints[0]
    assert np.array_equal(wp.position, [0.45, 0.0, 0.2]) and not np.signbit(wp.position[1])  # no "-0.0000"
    assert np.allclose(wp.approach, [0, 0, -1])
    assert wp.yaw_deg == pytest.approx(yaw_for(np.array([0, 0, -1.0]), np.array([1.0, 0, 0])), abs=0.05)
    assert np.allclose(gripper_rotation(wp.approach, wp.yaw_deg)[:, 0], [1, 0, 0], atol=1e-3)  # closes along x
    assert parse_plan(move_line([0.3, 0.0, 0.1]), WS).waypoints[0].approach is None


def test_move_line_quotes_names_that_hold_double_quotes():
    line = move_line([0.4, 0.0, 0.05], approach="down", grasp='the "red" block')
    plan = parse_plan(line + "\nclose", WS)
    assert plan.waypoints[0].grasp == 'the "red" block'


def test_planning_errors_carry_step_and_line_from_the_constructor():
    err = PlanValidationError("why", step=3, line=7)
    assert (err.step, err.line, str(err)) == (3, 7, "why")
    bare = PlanningError("no plan")
    assert bare.step is None and bare.line is None
    copy = pickle.loads(pickle.dumps(err))  # errors cross process boundaries in evaluation runs
    assert type(copy) is PlanValidationError and (copy.step, copy.line, str(copy)) == (3, 7, "why")


def test_parser_errors_say_where():
    with pytest.raises(PlanParseError) as info:
        parse_plan("open\n\nmove 0.4 0.1 banana", WS)
    assert (info.value.step, info.value.line) == (2, 3)
    with pytest.raises(PlanParseError) as info:
        parse_plan('{"steps": [{"gripper": "open"}, {"move": [0.4, 0.1]}]}', WS)
    assert (info.value.step, info.value.line) == (2, None)


@pytest.mark.parametrize(
    ("point", "axis"),
    [((0.4, 0.0, 0.1), None), ((0.75, 0.45, 0.6), None), ((0.76, 0.0, 0.1), 0), ((0.4, -0.5, 0.1), 1),
     ((0.4, 0.0, 0.7), 2), ((0.0, 9.0, 9.0), 0), ((0.4, float("nan"), 0.1), 1)],
)
def test_one_workspace_check_serves_the_box_and_the_parser(point, axis):
    assert WS.outside_axis(np.array(point)) == axis
    assert WS.contains(np.array(point)) == (axis is None)
    assert WS.outside_axis(np.array(WS.low), tol=0.0) is None  # borders are inside
    if axis is None or not np.isfinite(point).all():
        return
    with pytest.raises(OutOfWorkspaceError) as info:
        parse_plan(move_line(point), WS)
    assert info.value.step == 1
