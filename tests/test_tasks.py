"""Each task's law against an independent computation (Pinocchio, finite differences, closed
forms written here), the Task base's contract, and the one source of the defaults."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe._compiled import Layout
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS, ControllerConfig
from qpwipe.control.parameters import Scalar, offsets
from qpwipe.control.tasks import (
    FORCE_INDEX,
    ROWS_SIGNATURE,
    TASK_FIELDS,
    CartesianTrackingTask,
    NormalForceTask,
    PostureTask,
    RegularizationTask,
    Task,
)
from qpwipe.control.tasks.force import force_variable_bounds
from qpwipe.control.tasks.task import accumulate_rows, is_rows_function, rows_residual
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration

DT = 1e-3


def _tool_acceleration(robot: RobotModel, q, dq, ddq) -> np.ndarray:
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, q, dq, ddq)
    pin.updateFramePlacements(model, data)
    return pin.getFrameClassicalAcceleration(
        model, data, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    ).vector


def _cases(robot: RobotModel, n: int = 15):
    rng = np.random.default_rng(11)
    for _ in range(n):
        q = random_configuration(robot, rng)
        dq = rng.uniform(-1, 1, 7)
        state = RobotState.from_values(q, dq, rng.normal(size=6) * 5)
        terms = DynamicsTerms(robot)
        terms.update(q, dq)
        yield rng, state, terms


def _weighted_residual(objective, x: np.ndarray) -> np.ndarray:
    A, b, w = objective
    return np.sqrt(w) * (A @ x - b)


def test_tracking_rows_are_the_weighted_acceleration_error(robot) -> None:
    """``sqrt(w) (A x - b)`` is the per-axis error between Pinocchio's tool acceleration for
    ``ddq`` and the PD law written here, linear axes in the selection frame."""
    for rng, state, terms in _cases(robot):
        task = CartesianTrackingTask(weight=1.7, kp_pos=400, kd_pos=40, kp_rot=100, kd_rot=20,
                                     ki_pos=0.0)
        p_ref = terms.position + rng.normal(size=3) * 0.01
        v_ref, a_ref = rng.normal(size=3), rng.normal(size=3)
        R_ref = pin.exp3(rng.normal(size=3) * 0.1) @ terms.rotation
        w_ref, dw_ref = rng.normal(size=3), rng.normal(size=3)
        task.set_reference(p_ref, v_ref, a_ref, R_ref, w_ref, dw_ref)
        S = pin.exp3(rng.normal(size=3))
        weights = rng.uniform(0, 2, 6)
        weights[2] = 0.0
        task.set_selection(S, weights)
        objective = task.compute_qp_objective(terms, state, DT)
        ddq = rng.normal(size=7)
        x = np.concatenate([ddq, [3.0]])
        acc = _tool_acceleration(robot, state.q, state.dq, ddq)
        v = terms.J @ state.dq
        a_des = a_ref + 400 * (p_ref - terms.position) + 40 * (v_ref - v[:3])
        alpha_des = dw_ref + 100 * pin.log3(R_ref @ terms.rotation.T) + 20 * (w_ref - v[3:])
        expected = np.sqrt(1.7 * weights) * np.concatenate(
            [S.T @ (acc[:3] - a_des), acc[3:] - alpha_des])
        np.testing.assert_allclose(_weighted_residual(objective, x), expected, atol=1e-8)
        assert np.all(objective.A[:, FORCE_INDEX] == 0.0)
        np.testing.assert_allclose(task.error[:3], p_ref - terms.position, atol=1e-15)
        np.testing.assert_allclose(task.error[3:], pin.log3(R_ref @ terms.rotation.T),
                                   atol=1e-10)


def test_tracking_error_rate_is_minus_the_jacobian_by_finite_differences(robot) -> None:
    """d/dt of the law's error along a motion is -J dq (reference fixed at the current pose)."""
    eps = 1e-6
    for _, state, terms in _cases(robot, 10):
        task = CartesianTrackingTask()
        task.set_reference(terms.position, rotation=terms.rotation)
        task.compute_qp_objective(terms, state, DT)
        e0 = task.error.copy()
        moved = DynamicsTerms(robot)
        moved.update(state.q + eps * state.dq, state.dq)
        task.compute_qp_objective(moved, state, DT)
        np.testing.assert_allclose((task.error - e0) / eps, -(terms.J @ state.dq), atol=3e-5)


def test_tracking_integral_acts_on_the_selected_axes_and_saturates(robot) -> None:
    _, state, terms = next(iter(_cases(robot, 1)))
    task = CartesianTrackingTask(ki_pos=100.0, position_integral_limit_m_s2=0.015)
    error = np.array([0.01, 0.01, 0.01])
    task.set_reference(terms.position + error, rotation=terms.rotation)
    task.set_selection(np.eye(3), np.array([1, 1, 0, 1, 1, 1.0]))
    for cycle in range(1, 21):
        task.compute_qp_objective(terms, state, DT)
        expected = min(cycle * 100 * DT * 0.01, 0.015)
        np.testing.assert_allclose(task.integral, [expected, expected, 0.0], atol=1e-15)
    task.reset()
    assert not task.integral.any()


def test_force_rows_follow_the_pi_law_and_damp_the_normal(robot) -> None:
    for rng, state, terms in _cases(robot):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        task = NormalForceTask(weight=2.0, kp_force=0.5, ki_force=20.0, kd_normal=15.0,
                               normal_weight=0.5)
        task.set_desired_force(10.0)
        task.activate(n)
        state.f_ext[:3] = -n * 7.0 + np.cross(n, rng.normal(size=3))  # presses with 7 N
        A, b, w = task.compute_qp_objective(terms, state, DT)
        assert task.measured_force_n == pytest.approx(7.0)
        f_ref = 10.0 + 0.5 * 3.0 + 20.0 * DT * 3.0
        assert task.reference_force_n == pytest.approx(f_ref)
        np.testing.assert_allclose(w, [2.0, 0.5])
        x = np.concatenate([rng.normal(size=7), [4.0]])
        assert (A @ x - b)[0] == pytest.approx(4.0 - f_ref)
        acc = _tool_acceleration(robot, state.q, state.dq, x[:7])
        v_n = n @ (terms.J[:3] @ state.dq)
        assert (A @ x - b)[1] == pytest.approx(n @ acc[:3] + 15.0 * v_n, abs=1e-8)
        np.testing.assert_allclose(task.error, [3.0, v_n], atol=1e-12)


def test_force_weight_zero_keeps_the_normal_row(robot) -> None:
    _, state, terms = next(iter(_cases(robot, 1)))
    task = NormalForceTask(weight=0.0, normal_weight=0.8)
    task.activate(np.array([0.0, 0.0, 1.0]))
    A, _, w = task.compute_qp_objective(terms, state, DT)
    np.testing.assert_array_equal(w, [0.0, 0.8])
    np.testing.assert_allclose(A[1, :7], terms.J[2], atol=1e-15)


def test_force_admittance_asks_a_normal_velocity_per_newton(robot) -> None:
    _, state, terms = next(iter(_cases(robot, 1)))
    task = NormalForceTask(kd_normal=10.0, admittance_m_s_per_n=0.002)
    n = np.array([0.0, 0.0, 1.0])
    task.set_desired_force(8.0)
    task.activate(n)
    state.f_ext[:] = 0.0  # error 8 N: v_cmd = -0.016 m/s (into the board)
    _, b, _ = task.compute_qp_objective(terms, state, DT)
    v_n = n @ terms.twist[:3]
    assert b[1] == pytest.approx(10.0 * (-0.016 - v_n) - n @ terms.drift[:3])


def test_force_anti_windup_inactive_rows_and_bounds(robot) -> None:
    _, state, terms = next(iter(_cases(robot, 1)))
    task = NormalForceTask(ki_force=1000.0, force_integral_limit_n=5.0, max_force_n=30.0)
    *_, w = task.compute_qp_objective(terms, state, DT)
    assert not w.any() and task.reference_force_n == 0.0  # inactive: no contribution
    assert force_variable_bounds(task.buffer) == (0.0, 0.0)
    task.set_desired_force(10.0)
    task.activate(np.array([0.0, 0.0, 1.0]))
    assert force_variable_bounds(task.buffer) == (0.0, 30.0)
    state.f_ext[:] = 0.0  # no contact force measured: the error stays at 10 N
    for _ in range(200):
        task.compute_qp_objective(terms, state, DT)
    assert task.integral == pytest.approx(5.0)  # clamped
    assert task.reference_force_n == pytest.approx(10.0 + task.kp_force * 10.0 + 5.0)
    task.set_desired_force(25.0)  # f_ref saturates at 30 N: the integral freezes
    task.integral = 0.0
    for _ in range(50):
        task.compute_qp_objective(terms, state, DT)
    assert task.reference_force_n == 30.0 and task.integral == pytest.approx(0.0)
    task.deactivate()
    assert task.integral == 0.0 and not task.active
    with pytest.raises(QpwipeValueError, match="max_force_n"):
        task.set_desired_force(31.0)
    with pytest.raises(QpwipeValueError, match="normal"):
        task.set_normal(np.zeros(3))


def test_posture_and_regularization_rows(robot) -> None:
    for rng, state, terms in _cases(robot, 5):
        q_ref = random_configuration(robot, rng)
        task = PostureTask(q_ref, weight=0.3, kp_posture=25.0, kd_posture=10.0)
        A, b, w = task.compute_qp_objective(terms, state, DT)
        x = rng.normal(size=8)
        np.testing.assert_allclose(A @ x - b, x[:7] - (25.0 * (q_ref - state.q) - 10.0 * state.dq))
        np.testing.assert_array_equal(w, 0.3)
        np.testing.assert_allclose(task.error, q_ref - state.q)
        A, b, w = RegularizationTask(weight=2e-6).compute_qp_objective(terms, state, DT)
        np.testing.assert_allclose(A @ x - b, x)
        np.testing.assert_array_equal(w, 2e-6)


def test_accumulated_rows_are_the_least_squares_terms() -> None:
    """H += A^T W A (upper triangle), g -= A^T W b, against numpy; residual over the rows in
    use."""
    rng = np.random.default_rng(3)
    A, b, w = rng.normal(size=(5, 8)), rng.normal(size=5), np.array([1.0, 0.0, 2.5, 0.3, 1e-3])
    A[2, 4] = 0.0
    H, g = np.eye(8), np.ones(8)
    accumulate_rows(H, g, A, b, w)
    expected_H = np.eye(8) + A.T @ np.diag(w) @ A
    np.testing.assert_allclose(np.triu(H), np.triu(expected_H), atol=1e-12)
    np.testing.assert_allclose(g, 1.0 - A.T @ (w * b), atol=1e-12)
    x = rng.normal(size=8)
    rows = np.flatnonzero(w)
    assert rows_residual(A, b, w, x) == pytest.approx(np.linalg.norm((A @ x - b)[rows]))


def test_gains_change_by_name_and_unknown_gains_raise() -> None:
    task = CartesianTrackingTask()
    task.set_gains(kp_pos=100.0)
    assert task.kp_pos == 100.0
    with pytest.raises(QpwipeValueError, match="no gain 'kp'"):
        task.set_gains(kp=1.0)
    with pytest.raises(QpwipeValueError, match="kp_pos must be >= 0"):
        task.kp_pos = -1.0
    with pytest.raises(QpwipeValueError, match="rotation"):
        task.set_reference(np.zeros(3), rotation=np.ones((3, 3)))
    with pytest.raises(QpwipeValueError, match="position"):
        task.set_reference(np.array([np.nan, 0, 0]))
    with pytest.raises(QpwipeValueError, match="axis_weights must be >= 0"):
        task.set_selection(np.eye(3), -np.ones(6))


def test_the_tasks_defaults_and_gain_names_are_the_configs() -> None:
    """One source of defaults: every gain of a task is a ControllerConfig field of the same
    name, with the task's constructor default equal to the config's default."""
    config = {f.name: f.default for f in dataclasses.fields(ControllerConfig)}
    tasks = [CartesianTrackingTask(), NormalForceTask(), PostureTask(np.zeros(7))]
    for task in tasks:
        for name in task.gain_names:
            assert name in config, f"{type(task).__name__}.{name} is not a config field"
            assert getattr(task, name) == config[name], name
        assert task.weight == config[f"{task.name}_weight"]
    assert RegularizationTask().weight == DEFAULTS.regularization_weight


# A task of one's own, with a compiled law and without one (the same row): ddq_4 = -kd dq_4.
ELBOW = Layout(*TASK_FIELDS, ("kd", ()))
_E = offsets(ELBOW)


@compiled(ROWS_SIGNATURE)
def elbow_rows(buffer, terms, q, dq, f_ext, dt, A, b, w) -> None:  # pragma: no cover
    for k in range(A.shape[1]):
        A[0, k] = 0.0
    A[0, 3] = 1.0
    b[0] = -buffer[_E.kd] * dq[3]
    w[0] = buffer[_E.weight]


class ElbowDamping(Task):
    layout = ELBOW
    rows_function = elbow_rows
    gain_names = ("kd",)
    kd = Scalar("Damping [1/s].", minimum=0.0)

    def __init__(self, name: str = "elbow", weight: float = 0.01, kd: float = 5.0) -> None:
        super().__init__(name, weight, rows=1)
        self.kd = kd


class PythonElbowDamping(ElbowDamping):
    rows_function = None

    def compute_jacobian(self, terms, state) -> np.ndarray:
        A = np.zeros((1, 8))
        A[0, 3] = 1.0
        return A

    def compute_target(self, terms, state, dt) -> np.ndarray:
        return np.array([-self.kd * state.dq[3]])


def test_a_task_of_ones_own_compiled_or_python_makes_the_same_rows(robot) -> None:
    for rng, state, terms in _cases(robot, 3):
        compiled_rows = ElbowDamping(weight=0.02, kd=4.0).compute_qp_objective(terms, state, DT)
        python_rows = PythonElbowDamping(weight=0.02, kd=4.0).compute_qp_objective(
            terms, state, DT)
        for ours, theirs in zip(compiled_rows, python_rows, strict=True):
            np.testing.assert_array_equal(ours, theirs)
        x = rng.normal(size=8)
        assert ElbowDamping(kd=4.0).residual(x) == 0.0  # no rows computed yet: weight 0
        assert compiled_rows.b[0] == -4.0 * state.dq[3]
    assert is_rows_function(elbow_rows) and not is_rows_function(math.sqrt)


def test_a_task_without_a_law_says_what_to_implement(robot) -> None:
    class Bare(Task):
        pass

    _, state, terms = next(iter(_cases(robot, 1)))
    with pytest.raises(NotImplementedError, match="compute_jacobian and compute_target"):
        Bare("bare", 1.0, rows=2).compute_qp_objective(terms, state, DT)
    with pytest.raises(QpwipeValueError, match="rows must be an int >= 1"):
        Bare("bare", 1.0, rows=0)
