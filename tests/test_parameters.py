"""Parameter buffers: the attributes are the slots the compiled laws read, checked when set,
laid out next to each part; the controller's parts share its one buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpwipe._compiled import Layout
from qpwipe.control.assembly import PARTS
from qpwipe.control.controller import Controller
from qpwipe.control.parameters import Array, Flag, Parameters, Scalar, offsets
from qpwipe.control.tasks import NormalForceTask
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.state import RobotState


class _Gains(Parameters):
    layout = Layout(("kp", ()), ("on", ()), ("target", (3,)))
    kp = Scalar("A gain.", minimum=0.0)
    on = Flag("A switch.")
    target = Array("A vector.")


def test_fields_read_and_write_their_slots() -> None:
    g = _Gains()
    g.kp = 2.5
    g.on = True
    g.target = [1.0, 2.0, 3.0]  # type: ignore[assignment]
    np.testing.assert_array_equal(g.buffer, [2.5, 1.0, 1.0, 2.0, 3.0])
    assert g.kp == 2.5 and g.on is True
    view = g.target
    g.target = np.zeros(3)
    assert g.target is view and not view.any()  # assigning copies into the same storage
    assert offsets(_Gains.layout) == (0, 1, 2) and offsets(_Gains.layout).target == 2


@pytest.mark.parametrize("value", ["1", None, True, math.nan, math.inf, -1.0])
def test_a_scalar_refuses_what_is_not_a_finite_number_in_range(value: object) -> None:
    g = _Gains()
    with pytest.raises(QpwipeValueError, match="kp must be"):
        g.kp = value  # type: ignore[assignment]
    assert g.kp == 0.0


def test_an_array_refuses_a_wrong_shape_or_non_numbers() -> None:
    g = _Gains()
    with pytest.raises(QpwipeValueError, match=r"target must have shape \(3,\), got \(2,\)"):
        g.target = np.zeros(2)
    with pytest.raises(QpwipeValueError, match="target must be an array of numbers"):
        g.target = ["a", "b", "c"]  # type: ignore[assignment]
    with pytest.raises(QpwipeValueError, match="target must be finite"):
        g.target = np.array([0.0, np.nan, 0.0])


def test_class_definitions_that_would_misplace_a_slot_are_refused() -> None:
    with pytest.raises(TypeError, match="must start with"):
        class _Reordered(_Gains):  # a base class's field would move to another slot
            layout = Layout(("on", ()), ("kp", ()), ("target", (3,)))

    with pytest.raises((TypeError, RuntimeError)) as info:
        class _Undeclared(Parameters):
            layout = Layout(("kp", ()))
            kd = Scalar()
    # Python 3.11 wraps an error of __set_name__ in a RuntimeError
    error = info.value if isinstance(info.value, TypeError) else info.value.__cause__
    assert "kd is not a field of _Undeclared.layout" in str(error)


def test_a_part_takes_the_buffer_it_is_given() -> None:
    root = np.zeros(20)
    g = _Gains(root[10:15])
    g.kp = 7.0
    assert root[10] == 7.0
    assert g.field_slots(_Gains.target, root) == range(12, 15)
    with pytest.raises(ValueError, match="C-contiguous float64 buffer of 5 elements"):
        _Gains(np.zeros(4))
    with pytest.raises(ValueError, match="not a view of that buffer"):
        g.field_slots(_Gains.kp, np.zeros(20))


def test_the_controllers_parts_live_in_its_buffer(robot) -> None:
    ctrl = Controller(robot)
    views = PARTS.views(ctrl.parts_buffer)
    parts = {"tracking": ctrl.tracking, "force": ctrl.force, "posture": ctrl.posture,
             "regularization": ctrl.regularization, "joint_bounds": ctrl.acceleration_bounds,
             "torque_bounds": ctrl.torque_bounds, "friction": ctrl.friction}
    for name, part in parts.items():
        assert part.buffer.ctypes.data == views[name].ctypes.data, name
        assert part.buffer.size == views[name].size, name
    # the values survived: the configuration's gains, the limits, the period
    cfg = ctrl.config
    assert ctrl.tracking.kp_pos == cfg.kp_pos and ctrl.force.max_force_n == cfg.max_force_n
    assert ctrl.dt == cfg.dt and ctrl.posture.kp_posture == cfg.kp_posture
    np.testing.assert_array_equal(ctrl.posture.q_ref, robot.q_home)
    np.testing.assert_allclose(ctrl.torque_bounds.max_step,
                               robot.limits.dtau_max * cfg.dt * (1 - cfg.rate_margin))


def test_a_gain_set_between_two_steps_is_what_the_next_step_uses(robot) -> None:
    """The same state and reference, with kp_pos changed through the attribute: the tracking
    rows' targets change by exactly the gain change times the error."""
    ctrl = Controller(robot)
    state = RobotState.from_values(robot.q_home)
    pose = robot.tool_pose(robot.q_home)
    ctrl.tracking.ki_pos = 0.0
    ctrl.tracking.set_reference(pose.translation + np.array([0.01, 0.0, 0.0]),
                                rotation=pose.rotation)
    ctrl.step(state)
    before = ctrl.tracking.b.copy()
    ctrl.tracking.kp_pos = 100.0
    ctrl.step(state)
    np.testing.assert_allclose(before - ctrl.tracking.b, [800.0 * 0.01, 0, 0, 0, 0, 0],
                               atol=1e-9)


def test_a_task_outside_a_controller_keeps_its_own_buffer() -> None:
    task = NormalForceTask(kp_force=0.3)
    assert task.kp_force == 0.3 and task.buffer.size == NormalForceTask.layout.size + 2 * 10
    task.set_gains(ki_force=5.0)
    assert task.ki_force == 5.0
    task.activate()
    assert task.active and task.buffer[NormalForceTask.active.offset] == 1.0
