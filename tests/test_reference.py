"""The pose reference: its checked and unchecked writes, and that the tracking task reads it
in place (the 1 kHz path writes no copy)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.behaviours.sinks import QPSink
from qpwipe.control.controller import Controller
from qpwipe.control.reference import PoseReference, hold_reference
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.state import RobotState


def test_set_checks_and_fills_every_array() -> None:
    rng = np.random.default_rng(1)
    ref = PoseReference()
    np.testing.assert_array_equal(ref.rotation, np.eye(3))
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R = np.asfortranarray(pin.exp3(rng.normal(size=3)))  # any memory order is accepted
    ref.set(p, v, a, R, w, dw)
    for got, want in ((ref.position, p), (ref.velocity, v), (ref.acceleration, a),
                      (ref.rotation, R), (ref.angular_velocity, w),
                      (ref.angular_acceleration, dw)):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(ref.spatial_velocity, np.concatenate([v, w]))
    np.testing.assert_array_equal(ref.spatial_acceleration, np.concatenate([a, dw]))
    ref.set(p)  # omitted rates are zero, the rotation is kept
    assert not ref.spatial_velocity.any() and not ref.spatial_acceleration.any()
    np.testing.assert_array_equal(ref.rotation, R)
    before = ref.buffer.copy()
    with pytest.raises(QpwipeValueError, match="rotation must be a rotation matrix"):
        ref.set(p, rotation=np.ones((3, 3)))
    with pytest.raises(QpwipeValueError, match=r"velocity must have shape \(3,\)"):
        ref.set(p, velocity=np.zeros(4))
    with pytest.raises(QpwipeValueError, match="angular_acceleration must be finite"):
        ref.set(p, angular_acceleration=np.array([0.0, np.inf, 0.0]))
    np.testing.assert_array_equal(ref.buffer, before)  # a refused value changes nothing


def test_copy_from_hold_and_copy() -> None:
    rng = np.random.default_rng(2)
    ref, other = PoseReference(), PoseReference()
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R = pin.exp3(rng.normal(size=3))
    ref.copy_from(p, v, a, R, w, dw)
    np.testing.assert_array_equal(ref.position, p)
    np.testing.assert_array_equal(ref.angular_acceleration, dw)
    other.copy(ref)
    np.testing.assert_array_equal(other.buffer, ref.buffer)
    ref.hold(np.array([0.4, 0.0, 0.3]), np.eye(3))
    np.testing.assert_array_equal(ref.position, [0.4, 0.0, 0.3])
    np.testing.assert_array_equal(ref.rotation, np.eye(3))
    assert not ref.spatial_velocity.any() and not ref.spatial_acceleration.any()
    with pytest.raises(ValueError, match="shape"):
        ref.copy_from(p, v, a, np.eye(2), w, dw)


def test_hold_reference_sets_a_pose_at_rest() -> None:
    rng = np.random.default_rng(5)
    point = rng.normal(size=3)
    R = pin.exp3(rng.normal(size=3))
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R_out = rng.normal(size=(3, 3))
    hold_reference(point, R, p, v, a, R_out, w, dw)
    np.testing.assert_array_equal(p, point)
    np.testing.assert_array_equal(R_out, R)
    for rate in (v, a, w, dw):
        np.testing.assert_array_equal(rate, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        hold_reference(np.zeros(4), R, p, v, a, R_out, w, dw)


def test_the_tracking_task_reads_the_reference_in_place(robot) -> None:
    """Writing the reference's arrays is what the next step tracks: the law's error is
    p_ref - p with the values written, with no call in between."""
    ctrl = Controller(robot)
    ref = ctrl.tracking.reference
    assert np.shares_memory(ref.buffer, ctrl.parts_buffer)
    pose = robot.tool_pose(robot.q_home)
    ref.position[:] = pose.translation + np.array([0.01, -0.02, 0.005])
    ref.rotation[:] = pose.rotation
    ctrl.step(RobotState.from_values(robot.q_home))
    np.testing.assert_allclose(ctrl.diagnostics.tracking_error[:3], [0.01, -0.02, 0.005],
                               atol=1e-12)
    np.testing.assert_allclose(ctrl.diagnostics.tracking_error[3:], 0.0, atol=1e-9)


def test_the_sink_copies_a_reference_into_the_tracking_task(robot) -> None:
    ctrl = Controller(robot)
    rng = np.random.default_rng(9)
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R = pin.exp3(rng.normal(size=3))
    sink = QPSink(ctrl, np.eye(3))
    sink.track(p, v, a, R, w, dw)
    ref = ctrl.tracking.reference
    for got, want in ((ref.position, p), (ref.velocity, v), (ref.acceleration, a),
                      (ref.rotation, R), (ref.angular_velocity, w),
                      (ref.angular_acceleration, dw)):
        np.testing.assert_array_equal(got, want)
    # the arrays a behaviour writes in place are the tracking task's own reference
    assert all(np.shares_memory(x, ref.buffer) for x in sink.reference)
