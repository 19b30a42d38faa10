"""The compiled 1 kHz path (qpwipe.control._kernels) against independent computations.

The fused assembly is checked cycle by cycle against the tasks' generic Python path over a run
with integrators, the wrench filter and the friction feedforward active; the post-solve kernel
against numpy formulas; ``log3`` against Pinocchio, including the angles where the formula
changes (near 0 and near pi).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.behaviours.sinks import QPSink
from qpwipe.control import _kernels
from qpwipe.control.controller import Controller
from qpwipe.errors import InvalidStateError
from qpwipe.robot import dynamics, rotations, state_check
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration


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


def _contact_controller(robot, q: np.ndarray) -> Controller:
    ctrl = Controller(robot)
    ctrl.set_task_weight("tracking", 2.5)
    ctrl.set_task_weight("posture", 0.01)
    ctrl.set_task_weight("force", 0.7)
    pose = robot.tool_pose(q)
    board = pin.exp3(np.array([0.1, -0.2, 0.3]))
    ctrl.tracking.set_reference(pose.translation + 0.01, board[:, 0] * 0.1,
                                rotation=pose.rotation)
    ctrl.enter_contact(board, 8.0)
    return ctrl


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


def test_hold_reference_sets_a_pose_at_rest() -> None:
    rng = np.random.default_rng(5)
    point = rng.normal(size=3)
    R = pin.exp3(rng.normal(size=3))
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R_out = rng.normal(size=(3, 3))
    _kernels.hold_reference(point, R, p, v, a, R_out, w, dw)
    np.testing.assert_array_equal(p, point)
    np.testing.assert_array_equal(R_out, R)
    for rate in (v, a, w, dw):
        np.testing.assert_array_equal(rate, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        _kernels.hold_reference(np.zeros(4), R, p, v, a, R_out, w, dw)
    with pytest.raises(ValueError, match="shape"):
        _kernels.hold_reference(point, np.eye(4), p, v, a, R_out, w, dw)


def test_scatter_writes_the_given_slots_only() -> None:
    buffer = np.arange(10.0)
    _kernels.scatter(buffer, np.array([7, 2, 9]), np.array([-1.0, -2.0, -3.0]))
    np.testing.assert_array_equal(buffer, [0, 1, -2, 3, 4, 5, 6, -1, 8, -3])
    with pytest.raises(IndexError, match="outside the buffer"):
        _kernels.scatter(buffer, np.array([10]), np.array([1.0]))
    with pytest.raises(IndexError, match="outside the buffer"):
        _kernels.scatter(buffer, np.array([0, -1]), np.array([1.0, 1.0]))
    np.testing.assert_array_equal(buffer, [0, 1, -2, 3, 4, 5, 6, -1, 8, -3])  # none written
    with pytest.raises(ValueError, match="as many indices as values"):
        _kernels.scatter(buffer, np.array([1, 2]), np.array([1.0]))


@pytest.mark.slow
def test_fused_assembly_equals_the_generic_path_on_every_cycle_of_a_run(robot) -> None:
    """Integrators, the wrench filter and the friction feedforward advance alike in both
    paths; the QP and the integrator states agree on each of 300 cycles. Gains, weights and
    references changed through the API halfway reach the compiled path (it reads the tasks'
    packed storage, the generic path their attributes)."""
    rng = np.random.default_rng(11)
    q = random_configuration(robot, rng, margin=0.3)
    dq = np.zeros(7)
    fused, generic = _contact_controller(robot, q), _contact_controller(robot, q)
    board = fused.tracking.selection_rotation
    n = board[:, 2]
    fed_forward = 0
    for cycle in range(300):
        # pressing 8-12 N along -n, sliding friction along +x of the board, noise
        pressing = 10.0 + 2.0 * math.sin(cycle * 0.05)
        f = np.zeros(6)
        f[:3] = -pressing * n + 0.5 * pressing * board[:, 0] + rng.normal(size=3) * 0.3
        f[3:] = rng.normal(size=3) * 0.1
        state = RobotState.from_values(q, dq, f, t=cycle * 1e-3)
        if cycle == 150:
            for ctrl in (fused, generic):
                ctrl.set_task_gains("tracking", kp_pos=500.0, kd_rot=30.0, ki_pos=40.0)
                ctrl.set_task_gains("force", kp_force=0.8, ki_force=12.0, kd_normal=15.0)
                ctrl.set_task_gains("posture", kp=10.0, kd=4.0)
                ctrl.set_task_weight("posture", 0.02)
                ctrl.set_task_weight("regularization", 1e-5)
                ctrl.force.set_desired_force(11.0)
                ctrl.posture.set_reference(q + 0.05)
        expected = generic.build_problem_generic(state)
        fused.step(state)
        for name in ("H", "g", "C", "l", "u", "lb", "ub"):
            np.testing.assert_allclose(getattr(fused.problem, name), getattr(expected, name),
                                       rtol=1e-10, atol=1e-9, err_msg=f"{name} cycle {cycle}")
        np.testing.assert_allclose(fused.tracking._integral, generic.tracking._integral,
                                   rtol=1e-12, atol=1e-15)
        assert fused.force._integral == pytest.approx(generic.force._integral, abs=1e-12)
        assert fused.force.reference_force_n == pytest.approx(
            generic.force.reference_force_n, abs=1e-12)
        np.testing.assert_allclose(fused._wrench, generic._wrench, atol=1e-12)
        np.testing.assert_allclose(fused._friction_force, generic._friction_force, atol=1e-12)
        fed_forward += bool(np.any(fused._friction_force))
        # the rate limiter's memory follows the fused controller's command
        generic.tau_d_prev[:] = fused.tau_d_prev
        q = q + dq * 1e-3
        dq = np.clip(dq + rng.normal(size=7) * 0.02, -0.3, 0.3)
    assert fed_forward > 250, "the friction feedforward was not exercised"


def test_finish_matches_numpy_formulas(robot) -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        q = random_configuration(robot, rng, margin=0.3)
        ctrl = _contact_controller(robot, q)
        f = np.zeros(6)
        f[:3] = -9.0 * ctrl.force.normal
        state = RobotState.from_values(q, rng.uniform(-0.5, 0.5, 7), f)
        ctrl.step(state)
        if ctrl.diagnostics.safe_fallback:
            continue
        x = ctrl.solver.result.x
        P, tb = ctrl.problem, ctrl.torque_bounds
        tau = np.clip(P.C @ x + ctrl._d, tb.lower, tb.upper)
        np.testing.assert_allclose(ctrl.command.tau_total, tau, atol=1e-12)
        np.testing.assert_allclose(ctrl.command.tau_without_gravity, tau - ctrl.terms.g,
                                   atol=1e-12)
        np.testing.assert_allclose(ctrl.tau_d_prev, tau - ctrl.terms.g, atol=1e-12)
        r = ctrl._A7 @ x[:7] - ctrl._b7
        res = ctrl.diagnostics.task_residuals
        assert res["tracking"] == pytest.approx(np.linalg.norm(r[:6]) / math.sqrt(2.5))
        assert res["force"] == pytest.approx(
            math.hypot(x[7] - ctrl.force.reference_force_n, r[6] / math.sqrt(0.7)))
        assert res["posture"] == pytest.approx(np.linalg.norm(x[:7] - ctrl.posture.b))
        assert res["regularization"] == pytest.approx(np.linalg.norm(x))
        diag = ctrl.diagnostics
        np.testing.assert_array_equal(diag.torque_upper_active, tau >= tb.upper - 1e-6)
        np.testing.assert_array_equal(diag.torque_lower_active, tau <= tb.lower + 1e-6)
        np.testing.assert_array_equal(diag.acceleration_upper_active, x[:7] >= P.ub[:7] - 1e-6)
        np.testing.assert_array_equal(diag.acceleration_lower_active, x[:7] <= P.lb[:7] + 1e-6)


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


def test_the_sink_copies_a_reference_into_the_tracking_task(robot) -> None:
    ctrl = Controller(robot)
    rng = np.random.default_rng(9)
    p, v, a, w, dw = (rng.normal(size=3) for _ in range(5))
    R = pin.exp3(rng.normal(size=3))
    QPSink(ctrl, np.eye(3)).track(p, v, a, R, w, dw)
    t = ctrl.tracking
    for got, want in ((t.p_ref, p), (t.v_ref, v), (t.a_ref, a), (t.R_ref, R), (t.w_ref, w),
                      (t.dw_ref, dw)):
        np.testing.assert_array_equal(got, want)
    assert t.has_reference


@pytest.mark.slow
def test_compiled_trajectory_sampling_equals_the_python_path() -> None:
    """PathTrajectory's compiled trapezoid-over-circle/line sampling against the Python
    profile and path code it replaces, before, during and after the motion."""
    from qpwipe.motion import CircularPath, PathTrajectory, RectilinearPath, TrapezoidalProfile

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
        dynamics.frame_terms(*terms.pinocchio_views, np.zeros(6), terms.buffer)
    with pytest.raises(ValueError, match="TERMS buffer"):
        dynamics.frame_terms(*terms.pinocchio_views, np.zeros(7), terms.buffer[:-1])
    ctrl = Controller(robot)
    q, z7, z6 = robot.q_home, np.zeros(7), np.zeros(6)
    buffers = [ctrl.terms.buffer, ctrl._params, ctrl.problem.buffer, ctrl._work]
    for k in range(len(buffers)):
        short = list(buffers)
        short[k] = short[k][:-1]
        with pytest.raises(ValueError, match="PARAMS"):
            _kernels.assemble(q, z7, z6, *ctrl.terms.pinocchio_views, *short)
    with pytest.raises(ValueError, match=r"f_ext \(6,\)"):
        _kernels.assemble(q, z7, z7, *ctrl.terms.pinocchio_views, *buffers)
    x = np.zeros(8)
    with pytest.raises(ValueError, match=r"x \(8,\)"):
        _kernels.finish(x[:7], ctrl._params, ctrl.problem.buffer, ctrl._work, ctrl.terms.buffer,
                        ctrl._command_buffer, ctrl._active)
    with pytest.raises(ValueError, match="COMMAND"):
        _kernels.finish(x, ctrl._params, ctrl.problem.buffer, ctrl._work, ctrl.terms.buffer,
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
    t = ctrl.tracking
    assert np.shares_memory(behaviour.reference_position, t.p_ref)
    assert np.linalg.norm(t.p_ref - robot.tool_pose(robot.q_home).translation) < 0.01
    assert np.any(t.v_ref != 0.0)  # the approach has started moving the reference
    impedance = WipingBehaviour(ImpedanceController(robot))
    impedance.step(state)
    assert not np.shares_memory(impedance.reference_position,
                                impedance.controller.position_target)
