"""The composition: the compiled assembly's QP is the sum of the laws applied one by one, and
the torque after the solve is the post-solve law's, on every cycle of a run."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.control.controller import Controller
from qpwipe.control.tasks.force import force_variable_bounds
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration
from tests.test_limits import JointOneAccelerationCap, PythonJointOneAccelerationCap
from tests.test_tasks import ElbowDamping, PythonElbowDamping


def _controller(robot, q: np.ndarray) -> Controller:
    ctrl = Controller(
        robot,
        tasks=[ElbowDamping(weight=0.02), PythonElbowDamping(name="elbow, in Python")],
        limits=[JointOneAccelerationCap(50.0), PythonJointOneAccelerationCap(60.0, "cap2")],
    )
    ctrl.set_task_weight("tracking", 2.5)
    ctrl.set_task_weight("posture", 0.01)
    ctrl.set_task_weight("force", 0.7)
    pose = robot.tool_pose(q)
    board = pin.exp3(np.array([0.1, -0.2, 0.3]))
    ctrl.tracking.set_reference(pose.translation + 0.01, board[:, 0] * 0.1,
                                rotation=pose.rotation)
    ctrl.enter_contact(board, 8.0, np.array([1.0, 0.8, 0.0, 1.0, 1.0, 0.5]))
    return ctrl


def _one_by_one(ctrl: Controller, state: RobotState) -> dict[str, np.ndarray]:
    """The QP from each part's own Python method, summed here in numpy."""
    terms = DynamicsTerms(ctrl.robot)
    terms.update(state.q, state.dq)
    H, g = np.zeros((8, 8)), np.zeros(8)
    for task in ctrl.tasks.values():
        A, b, w = task.compute_qp_objective(terms, state, ctrl.dt)
        H += A.T @ (w[:, None] * A)
        g -= A.T @ (w * b)
    lb, ub = np.zeros(8), np.zeros(8)
    lb[:7], ub[:7] = ctrl.acceleration_bounds.update(state.q, state.dq)
    lb[7], ub[7] = force_variable_bounds(ctrl.force.buffer)
    normal = ctrl.force.normal
    friction = ctrl.friction.update(state.f_ext, normal, ctrl.tracking.reference.velocity,
                                    ctrl.force.active)
    J_lin = terms.J[:3]
    d = terms.h + J_lin.T @ friction
    C = [np.column_stack([terms.M, -(J_lin.T @ normal)])]
    lo, up = ctrl.torque_bounds.update(terms.g)
    l, u = [lo - d], [up - d]  # noqa: E741
    for limit in ctrl.limits.values():
        rows = limit.compute_qp_inequalities(terms, state, ctrl.dt)
        C.append(rows.C)
        l.append(rows.l)
        u.append(rows.u)
    return {"H": H, "g": g, "C": np.vstack(C), "l": np.concatenate(l),
            "u": np.concatenate(u), "lb": lb, "ub": ub}


def test_the_assembled_qp_is_the_sum_of_the_laws_applied_one_by_one(robot) -> None:
    """Over 300 cycles with the integrators, the wrench filter and the friction feedforward
    running, gains changed halfway, two added tasks and two added limits: H, g, C, l, u, lb,
    ub of the step equal the laws applied one by one from the same state, and so does every
    part's state after them."""
    rng = np.random.default_rng(11)
    q = random_configuration(robot, rng, margin=0.3)
    dq = np.zeros(7)
    ctrl = _controller(robot, q)
    board = ctrl.tracking.selection_rotation.copy()
    n = board[:, 2]
    fed_forward = 0
    buffers = [ctrl.parts_buffer] + [t.buffer for t in ctrl.tasks.values()][4:] + [
        limit.buffer for limit in ctrl.limits.values()]
    for cycle in range(300):
        pressing = 10.0 + 2.0 * math.sin(cycle * 0.05)
        f = np.zeros(6)
        f[:3] = -pressing * n + 0.5 * pressing * board[:, 0] + rng.normal(size=3) * 0.3
        f[3:] = rng.normal(size=3) * 0.1
        state = RobotState.from_values(q, dq, f, t=cycle * 1e-3)
        if cycle == 150:
            ctrl.set_task_gains("tracking", kp_pos=500.0, kd_rot=30.0, ki_pos=40.0)
            ctrl.set_task_gains("force", kp_force=0.8, ki_force=12.0, kd_normal=15.0)
            ctrl.set_task_gains("posture", kp_posture=10.0, kd_posture=4.0)
            ctrl.set_task_weight("posture", 0.02)
            ctrl.set_task_weight("regularization", 1e-5)
            ctrl.force.set_desired_force(11.0)
            ctrl.posture.set_reference(q + 0.05)
        before = [b.copy() for b in buffers]
        ctrl.step(state)
        stepped = ctrl.problem.copy()
        after = [b.copy() for b in buffers]
        for buffer, copy in zip(buffers, before, strict=True):
            buffer[...] = copy
        expected = _one_by_one(ctrl, state)
        for name, value in expected.items():
            got = getattr(stepped, name)
            scale = max(1.0, float(np.abs(value).max()))
            np.testing.assert_allclose(got, value, rtol=0, atol=1e-12 * scale,
                                       err_msg=f"{name} cycle {cycle}")
        # every part's state advanced alike (the torque memory is the solve's, not a law's)
        for name in ("tracking", "force", "friction"):
            part = getattr(ctrl, name)
            np.testing.assert_allclose(part.buffer[:type(part).layout.size],
                                       after[0][_slice(ctrl, part)][:type(part).layout.size],
                                       rtol=0, atol=1e-12, err_msg=f"{name} cycle {cycle}")
        fed_forward += bool(np.any(ctrl.friction.force))
        for buffer, copy in zip(buffers, after, strict=True):
            buffer[...] = copy
        q = q + dq * 1e-3
        dq = np.clip(dq + rng.normal(size=7) * 0.02, -0.3, 0.3)
    assert fed_forward > 250, "the friction feedforward was not exercised"
    assert abs(ctrl.tracking.integral).max() > 0.0 and ctrl.force.integral != 0.0


def _slice(ctrl: Controller, part) -> slice:
    start = (part.buffer.ctypes.data - ctrl.parts_buffer.ctypes.data) // 8
    return slice(start, start + part.buffer.size)


def test_the_torque_and_residuals_after_the_solve(robot) -> None:
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(50):
        q = random_configuration(robot, rng, margin=0.3)
        ctrl = _controller(robot, q)
        f = np.zeros(6)
        f[:3] = -9.0 * ctrl.force.normal
        state = RobotState.from_values(q, rng.uniform(-0.5, 0.5, 7), f)
        ctrl.step(state)
        if ctrl.diagnostics.safe_fallback:
            continue
        checked += 1
        x = ctrl.solver.result.x
        P, tb = ctrl.problem, ctrl.torque_bounds
        d = tb.lower - P.l[:7]  # l = tau_lo - d
        tau = np.clip(P.C[:7] @ x + d, tb.lower, tb.upper)
        np.testing.assert_allclose(ctrl.command.tau_total, tau, atol=1e-9)
        np.testing.assert_allclose(ctrl.command.tau_without_gravity, tau - ctrl.terms.g,
                                   atol=1e-9)
        np.testing.assert_allclose(ctrl.tau_d_prev, tau - ctrl.terms.g, atol=1e-9)
        res = ctrl.diagnostics.task_residuals
        for name, task in ctrl.tasks.items():
            in_use = task.w > 0.0
            expected = np.linalg.norm((task.A @ x - task.b)[in_use])
            assert res[name] == pytest.approx(expected, rel=1e-9, abs=1e-12), name
        assert ctrl.diagnostics.commanded_force_n == x[7]
        assert ctrl.diagnostics.force_error_n == ctrl.force.error[0]
        diag = ctrl.diagnostics
        np.testing.assert_array_equal(diag.torque_upper_active, tau >= tb.upper - 1e-6)
        np.testing.assert_array_equal(diag.torque_lower_active, tau <= tb.lower + 1e-6)
        np.testing.assert_array_equal(diag.acceleration_upper_active, x[:7] >= P.ub[:7] - 1e-6)
        np.testing.assert_array_equal(diag.acceleration_lower_active, x[:7] <= P.lb[:7] + 1e-6)
    assert checked >= 40
