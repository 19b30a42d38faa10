"""Tasks and limits of one's own in the fused step: a part with a compiled law runs inside the
one compiled call (called by its address), a part in Python takes the step through the parts.

Oracles: the same controller's parts applied one by one (the compiled assembly, each added
law's own call, the solver, the post-solve law), and proxsuite's controller on the same states.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpwipe._compiled import Layout
from qpwipe.control._jit import compiled
from qpwipe.control.added import assemble_added
from qpwipe.control.assembly import assemble, finish
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.control.parameters import Scalar, offsets
from qpwipe.control.qp import ActiveSetSolver
from qpwipe.control.qp.fused_step import PART_SLOTS, TABLE_SIZE
from qpwipe.control.solver import SolverSettings, SolveStatus
from qpwipe.control.tasks.task import ROWS_SIGNATURE, TASK_FIELDS, Task
from qpwipe.robot.state import RobotState
from tests.test_limits import JointOneAccelerationCap, PythonJointOneAccelerationCap
from tests.test_tasks import ElbowDamping, PythonElbowDamping

TORQUE_TOLERANCE_NM = 1e-6
"""Largest torque difference between the active-set and proxsuite controllers [N m]."""


def _closed_loop(ctrl: Controller, count: int):
    """``count`` states of a perfect-model plant driven by ``ctrl`` from home, joint 4
    moving at 0.5 rad/s (the elbow task has work to do), each yielded before ``ctrl`` steps
    on it and the plant integrates the QP's joint accelerations (semi-implicit Euler)."""
    q = ctrl.robot.q_home.copy()
    dq = np.zeros(7)
    dq[3] = 0.5
    for _ in range(count):
        state = RobotState.from_values(q, dq)
        yield state
        if ctrl.diagnostics.status is not SolveStatus.SOLVED:
            raise AssertionError(f"cycle {ctrl.diagnostics.cycle}: {ctrl.diagnostics.status}")
        dq = dq + ctrl.dt * ctrl.solver.result.x[:7]
        q = q + ctrl.dt * dq


def _controller(robot, *, solver: str = "active_set", python: bool = False) -> Controller:
    task, limit = (PythonElbowDamping, PythonJointOneAccelerationCap) if python else (
        ElbowDamping, JointOneAccelerationCap)
    # proxsuite solved tight (its default eps_abs 1e-8 allows 1e-6 N m here)
    settings = (SolverSettings(name=solver, eps_abs=1e-12) if solver == "proxsuite"
                else SolverSettings(name=solver))
    ctrl = Controller(robot, ControllerConfig(solver=settings),
                      tasks=[task(weight=0.05, kd=4.0)], limits=[limit(0.5)])
    pose = robot.tool_pose(robot.q_home)
    # a sideways step of the tool that joint 1 cannot follow within the cap
    ctrl.tracking.set_reference(pose.translation + np.array([0.0, 0.05, 0.0]),
                                rotation=pose.rotation)
    return ctrl


def _one_by_one(ctrl: Controller, state: RobotState) -> SolveStatus:
    terms = ctrl.terms
    pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
    assemble(state.q, state.dq, state.f_ext, terms.pinocchio_addresses, terms.buffer,
             ctrl.parts_buffer, ctrl.problem.buffer)
    assemble_added(ctrl._extra_tasks, ctrl._limit_rows, terms, ctrl.problem, state, ctrl.dt)
    result = ctrl.solver.solve(ctrl.problem)
    if result.status is SolveStatus.SOLVED:
        finish(result.x, ctrl.parts_buffer, ctrl.problem.buffer, terms.buffer,
               ctrl._command_buffer, ctrl._active)
    return result.status


def test_compiled_parts_of_ones_own_run_in_the_fused_step(robot) -> None:
    """With a compiled task and a compiled limit added, the controller steps in the one call,
    and on every cycle its QP, solution, torque and every buffer equal the parts applied one
    by one, bit for bit; the cap binds on some cycles and the elbow rows are in H."""
    fused, parts = _controller(robot), _controller(robot)
    assert fused._fused is not None
    assert fused._fused.table.shape == (TABLE_SIZE + 2 * PART_SLOTS,)
    solver = parts.solver
    assert isinstance(solver, ActiveSetSolver) and isinstance(fused.solver, ActiveSetSolver)
    capped = 0
    for state in _closed_loop(fused, 300):
        np.copyto(parts.parts_buffer, fused.parts_buffer)
        np.copyto(solver.workspace, fused.solver.workspace)
        assert _one_by_one(parts, state) is SolveStatus.SOLVED
        tau = fused.step(state)
        assert fused.diagnostics.status is SolveStatus.SOLVED
        assert fused.diagnostics.build_time_us == 0.0  # no assembly apart from the call
        np.testing.assert_array_equal(parts.problem.buffer, fused.problem.buffer)
        np.testing.assert_array_equal(solver.result.x, fused.solver.result.x)
        np.testing.assert_array_equal(parts.command.tau_total, tau)
        for name in ("parts_buffer", "_command_buffer", "_active"):
            np.testing.assert_array_equal(getattr(parts, name), getattr(fused, name), name)
        elbow = fused.tasks["elbow"]
        np.testing.assert_array_equal(elbow.b, [-4.0 * state.dq[3]])
        row = fused.problem.C[7]
        np.testing.assert_array_equal(row, np.eye(8)[0])  # the cap's row is the QP's eighth
        assert abs(fused.solver.result.x[0]) <= 0.5 + 1e-9
        capped += abs(abs(fused.solver.result.x[0]) - 0.5) < 1e-9
    assert capped > 20


def test_the_fused_step_with_parts_of_ones_own_matches_proxsuite(robot) -> None:
    """The same states through the active-set controller (fused, its parts compiled), the one
    whose parts are in Python (stepping through the parts) and proxsuite's: the same torques."""
    driver = _controller(robot)
    states = []
    for state in _closed_loop(driver, 100):
        driver.step(state)
        states.append(state)
    runs = {}
    for key, solver, python in (("fused", "active_set", False), ("python", "active_set", True),
                                ("proxsuite", "proxsuite", False)):
        ctrl = _controller(robot, solver=solver, python=python)
        assert (ctrl._fused is not None) == (key == "fused")
        runs[key] = np.array([ctrl.step(state).copy() for state in states])
        if key == "fused":
            states = [RobotState.from_values(s.q, s.dq) for s in states]
        if key == "python":
            assert ctrl.diagnostics.build_time_us > 0.0  # the parts ran apart from the solve
    np.testing.assert_allclose(runs["fused"], runs["python"], atol=1e-12)
    np.testing.assert_allclose(runs["fused"], runs["proxsuite"], atol=TORQUE_TOLERANCE_NM)


def test_adding_and_removing_a_task_rebuilds_the_fused_call(robot) -> None:
    ctrl = Controller(robot)
    assert ctrl._fused is not None and ctrl._fused.table.shape == (TABLE_SIZE,)
    ctrl.add_task(ElbowDamping())
    assert ctrl._fused is not None and ctrl._fused.table.shape == (TABLE_SIZE + PART_SLOTS,)
    ctrl.add_task(PythonElbowDamping(name="python elbow"))
    assert ctrl._fused is None  # a Python part: the step runs through the parts
    ctrl.remove_task("python elbow")
    ctrl.remove_task("elbow")
    assert ctrl._fused is not None and ctrl._fused.table.shape == (TABLE_SIZE,)


GUARDED = Layout(*TASK_FIELDS, ("bound", ()))
_G = offsets(GUARDED)


@compiled(ROWS_SIGNATURE)
def guarded_rows(buffer, terms, q, dq, f_ext, dt, A, b, w) -> None:  # pragma: no cover
    if abs(dq[0]) > buffer[_G.bound]:
        raise ValueError("guarded task: |dq_1| beyond its bound")
    for k in range(A.shape[1]):
        A[0, k] = 0.0
    A[0, 0] = 1.0
    b[0] = 0.0
    w[0] = buffer[_G.weight]


class GuardedTask(Task):
    layout = GUARDED
    rows_function = guarded_rows
    bound = Scalar("Largest |dq_1| the law accepts [rad/s].", minimum=0.0)

    def __init__(self, bound: float) -> None:
        super().__init__("guarded", 0.01, rows=1)
        self.bound = bound


def test_an_error_a_compiled_law_raises_in_the_fused_step_reaches_the_caller(robot) -> None:
    ctrl = Controller(robot, tasks=[GuardedTask(bound=0.5)])
    assert ctrl._fused is not None
    ctrl.tracking.set_reference(robot.tool_pose(robot.q_home).translation)
    ctrl.step(RobotState.from_values(robot.q_home, np.full(7, 0.1)))
    assert ctrl.diagnostics.status is SolveStatus.SOLVED
    with pytest.raises(ValueError, match="guarded task"):
        ctrl.step(RobotState.from_values(robot.q_home, np.full(7, 0.6)))
    ctrl.step(RobotState.from_values(robot.q_home, np.full(7, 0.1)))  # and it steps again
    assert ctrl.diagnostics.status is SolveStatus.SOLVED
