"""The compiled functions below the controller (rotations, state checks, trajectory
sampling) against independent computations, and the shape checks at every compiled entry
point; ``log3`` against Pinocchio, including the angles where the formula changes (near 0 and
near pi). The controller's laws have their own test modules (test_tasks, test_limits,
test_friction, test_torque_map, test_assembly).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.behaviours.sinks import QPSink
from qpwipe.control.assembly import assemble, finish
from qpwipe.control.controller import Controller
from qpwipe.errors import InvalidStateError
from qpwipe.robot import dynamics, rotations, state_check
from qpwipe.robot.state import RobotState


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return pin.exp3(axis / np.linalg.norm(axis) * angle)


def test_log3_matches_pinocchio_over_all_angles() -> None:
    rng = np.random.default_rng(3)
    angles = np.concatenate([
        [0.0, 1e-12, 1e-9, 1e-6, 9e-5, 1.1e-4, 1e-3],
        rng.uniform(0.0, math.pi, 300),
        math.pi - np.array([2e-3, 1.1e-3, 9e-4, 1e-4, 1e-6]),
    ])
    out = np.zeros(3)
    for angle in angles:
        R = _rotation(rng.normal(size=3), float(angle))
        theta = rotations.log3(R, out)
        np.testing.assert_allclose(out, pin.log3(R), atol=1e-9, err_msg=f"angle {angle}")
        assert theta == pytest.approx(np.linalg.norm(pin.log3(R)), abs=1e-9)


def test_log3_at_exactly_pi_gives_a_valid_rotation_vector() -> None:
    """At pi the axis sign is arbitrary; exp3 of the result must give R back."""
    out = np.zeros(3)
    rng = np.random.default_rng(4)
    axes = [np.eye(3)[i] for i in range(3)] + [rng.normal(size=3) for _ in range(50)]
    for axis in axes:
        R = _rotation(axis, math.pi)
        theta = rotations.log3(R, out)
        assert theta == pytest.approx(math.pi, abs=1e-9)
        np.testing.assert_allclose(pin.exp3(out), R, atol=1e-9)


@pytest.mark.slow
def test_rotation_slerp_matches_pinocchio_over_all_angles() -> None:
    """``R_start @ exp3(f * rotvec)`` against Pinocchio, with angles from 1e-9 rad (the
    series branch) to just below pi, and fractions over [0, 1]."""
    rng = np.random.default_rng(5)
    out = np.empty((3, 3))
    for k in range(3000):
        R_start = pin.exp3(rng.normal(size=3))
        angle = [1e-9, 5e-5, 1e-4, 2e-4, 0.3, 2.0, math.pi - 1e-6][k % 7]
        axis = rng.normal(size=3)
        rotvec = axis / np.linalg.norm(axis) * angle
        fraction = float(rng.uniform(0.0, 1.0)) if k % 5 else float(k % 2)
        rotations.rotation_slerp_into(R_start, rotvec, fraction, out)
        np.testing.assert_allclose(out, R_start @ pin.exp3(fraction * rotvec), rtol=0,
                                   atol=2e-15)
        np.testing.assert_allclose(out.T @ out, np.eye(3), rtol=0, atol=2e-15)
    with pytest.raises(ValueError, match="rotvec"):
        rotations.rotation_slerp_into(np.eye(3), np.zeros(4), 0.5, out)


def test_read_only_state_arrays_are_accepted(robot) -> None:
    """States decoded from a robot's packets are read-only views; step takes them as they are."""
    ctrl = Controller(robot)
    pose = robot.tool_pose(robot.q_home)
    ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
    arrays = []
    for values in (robot.q_home, np.zeros(7), np.zeros(6)):
        a = np.array(values, dtype=float)
        a.flags.writeable = False
        arrays.append(a)
    tau = ctrl.step(RobotState(t=0.0, q=arrays[0], dq=arrays[1], f_ext=arrays[2]))
    np.testing.assert_allclose(tau, ctrl.terms.g, atol=0.5)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("q", np.zeros(7, dtype=np.int64), "float64"),
        ("dq", np.zeros(14)[::2], "contiguous"),
        ("f_ext", np.zeros(6, dtype=np.float32), "float64"),
        ("q", np.zeros(6), r"shape \(7,\)"),
    ],
)
def test_state_arrays_of_the_wrong_kind_are_rejected_by_name(robot, field, value, message):
    ctrl = Controller(robot)
    state = RobotState.from_values(robot.q_home)
    setattr(state, field, value)
    with pytest.raises(InvalidStateError, match=message) as info:
        ctrl.step(state)
    assert field in str(info.value)


def test_state_codes(robot) -> None:
    sc = state_check
    lo, hi = robot.limits.q_min.copy(), robot.limits.q_max.copy()
    q, z6 = robot.q_home.copy(), np.zeros(6)
    assert sc.check_state(q, np.zeros(7), z6, lo, hi, 0.0) == sc.STATE_OK
    bad = z6.copy()
    bad[4] = np.inf
    assert sc.check_state(q, np.zeros(7), bad, lo, hi, 0.0) == sc.STATE_NOT_FINITE
    huge = np.full(7, 1e308)  # finite, though their sum is not
    assert sc.check_state(q, huge, z6, lo, hi, 0.0) == sc.STATE_OK
    q2 = q.copy()
    q2[3] = hi[3] + 1e-9
    assert sc.check_state(q2, np.zeros(7), z6, lo, hi, 0.0) == sc.STATE_BEYOND_LIMIT
    for t in (math.nan, math.inf, -math.inf):
        assert sc.check_state(q, np.zeros(7), z6, lo, hi, t) == sc.STATE_NOT_FINITE
    assert sc.check_state(q, np.zeros(7), z6, lo[:6], hi, 0.0) == sc.STATE_BAD_SHAPE
    dq = np.zeros(7)
    lim = robot.limits
    assert sc.limit_breach(q, dq, lim.q_min, lim.q_max, lim.dq_max) == sc.LIMITS_OK
    dq[6] = -lim.dq_max[6] * 1.01
    assert (sc.limit_breach(q, dq, lim.q_min, lim.q_max, lim.dq_max)
            == sc.LIMIT_VELOCITY)
    assert (sc.limit_breach(q2, dq, lim.q_min, lim.q_max, lim.dq_max)
            == sc.LIMIT_POSITION)


@pytest.mark.slow
def test_compiled_trajectory_sampling_equals_the_python_path() -> None:
    """PathTrajectory's compiled trapezoid-over-circle/line sampling against the Python
    profile and path code it replaces, before, during and after the motion."""
    from qpwipe.motion import (
        CircularPath,
        PathTrajectory,
        RectilinearPath,
        TrapezoidalProfile,
    )

    rng = np.random.default_rng(21)
    compiled, generic = (np.zeros(3) for _ in range(3)), (np.zeros(3) for _ in range(3))
    cp, cv, ca = compiled
    gp, gv, ga = generic
    for case in range(40):
        if case % 2:
            path = CircularPath(rng.uniform(0.3, 0.6, 3), rng.uniform(0.02, 0.2),
                                normal=rng.normal(size=3))
            q_i, q_f = 0.0, path.length * rng.uniform(0.5, 3.0)
        else:
            path = RectilinearPath(rng.normal(size=3), rng.normal(size=3))
            q_i, q_f = (0.0, path.length) if case % 4 else (path.length, 0.0)
        profile = TrapezoidalProfile(q_i, q_f, rng.uniform(0.5, 5.0))
        traj = PathTrajectory(path, profile, t_start=rng.uniform(-1.0, 1.0))
        assert traj._compiled is not None
        for t in rng.uniform(traj.t_start - 0.5, traj.t_end + 0.5, 50):
            traj.sample_into(float(t), cp, cv, ca)
            s, ds, dds = profile.sample_scalar(float(t) - traj.t_start)
            path.evaluate_into(s, ds, dds, gp, gv, ga)
            for got, want in ((cp, gp), (cv, gv), (ca, ga)):
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_compiled_calls_reject_arrays_of_the_wrong_shape(robot) -> None:
    """The compiled functions do not check bounds; their entry points check shapes first."""
    from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
    from qpwipe.robot.dynamics import DynamicsTerms

    path = CircularPath(np.array([0.5, 0.0, 0.1]), 0.1)
    traj = PathTrajectory(path, TrapezoidalProfile(0.0, path.length, 2.0))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        traj.sample_into(0.5, np.zeros(2), np.zeros(3), np.zeros(3))
    sink = QPSink(Controller(robot), np.eye(3))
    z3 = np.zeros(3)
    with pytest.raises(ValueError, match="shape"):
        sink.track(z3, z3, z3, np.eye(2), z3, z3)
    terms = DynamicsTerms(robot)
    with pytest.raises(ValueError, match=r"size|dq"):  # pinocchio rejects it first
        terms.update(robot.q_home, np.zeros(6))
    with pytest.raises(ValueError, match=r"dq of shape \(7,\)"):
        dynamics.frame_terms(terms.pinocchio_addresses, np.zeros(6), terms.buffer)
    with pytest.raises(ValueError, match="TERMS buffer"):
        dynamics.frame_terms(terms.pinocchio_addresses, np.zeros(7), terms.buffer[:-1])
    ctrl = Controller(robot)
    q, z7, z6 = robot.q_home, np.zeros(7), np.zeros(6)
    buffers = [ctrl.terms.buffer, ctrl.parts_buffer, ctrl.problem.buffer]
    for k in range(len(buffers)):
        short = list(buffers)
        short[k] = short[k][:-1]
        with pytest.raises(ValueError, match="PARTS"):
            assemble(q, z7, z6, ctrl.terms.pinocchio_addresses, *short)
    with pytest.raises(ValueError, match=r"f_ext \(6,\)"):
        assemble(q, z7, z7, ctrl.terms.pinocchio_addresses, *buffers)
    x = np.zeros(8)
    with pytest.raises(ValueError, match=r"x \(8,\)"):
        finish(x[:7], ctrl.parts_buffer, ctrl.problem.buffer, ctrl.terms.buffer,
               ctrl._command_buffer, ctrl._active)
    with pytest.raises(ValueError, match="COMMAND"):
        finish(x, ctrl.parts_buffer, ctrl.problem.buffer, ctrl.terms.buffer,
               ctrl._command_buffer[:-1], ctrl._active)
    lim = robot.limits
    assert (state_check.limit_breach(np.zeros(6), np.zeros(7), lim.q_min, lim.q_max, lim.dq_max)
            == state_check.LIMITS_BAD_SHAPE)


def test_the_behaviour_faults_on_a_state_the_compiled_checks_cannot_read(robot) -> None:
    """An int array where floats belong: the controller's check names it, the task faults."""
    from qpwipe.behaviours.wiping import Phase, WipingBehaviour

    behaviour = WipingBehaviour(Controller(robot))
    behaviour.step(RobotState.from_values(robot.q_home))
    bad = RobotState.from_values(robot.q_home)
    bad.q = np.zeros(7, dtype=np.int64)
    with pytest.raises(InvalidStateError, match="float64"):
        behaviour.step(bad)
    assert behaviour.phase is Phase.FAULT and "state rejected" in str(behaviour.fault_reason)


def test_the_behaviour_writes_the_qp_reference_in_place(robot) -> None:
    """With the QP controller the behaviour's reference arrays are the tracking task's own (no
    copy per cycle); with the impedance baseline they are separate and copied by track()."""
    from qpwipe.baselines.impedance import ImpedanceController
    from qpwipe.behaviours.wiping import WipingBehaviour

    ctrl = Controller(robot)
    behaviour = WipingBehaviour(ctrl)
    state = RobotState.from_values(robot.q_home)
    for cycle in range(20):
        state.t = cycle * 1e-3
        behaviour.step(state)
    ref = ctrl.tracking.reference
    assert np.shares_memory(behaviour.reference_position, ref.position)
    assert np.linalg.norm(ref.position - robot.tool_pose(robot.q_home).translation) < 0.01
    assert np.any(ref.velocity != 0.0)  # the approach has started moving the reference
    impedance = WipingBehaviour(ImpedanceController(robot))
    impedance.step(state)
    assert not np.shares_memory(impedance.reference_position,
                                impedance.controller.position_target)
