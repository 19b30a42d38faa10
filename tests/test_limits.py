"""The hard limits' laws: the joint bounds by stepping joints with the most aggressive admissible
ddq and against a scalar formula written here, the torque window in closed form, and limits of
one's own on a controller (compiled and Python), met on every cycle."""

from __future__ import annotations

import numpy as np
import pytest

from qpwipe._compiled import Layout
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control._jit import compiled
from qpwipe.control.controller import Controller
from qpwipe.control.limits import (
    LIMIT_ROWS_SIGNATURE,
    Inequalities,
    JointAccelerationBounds,
    Limit,
    TorqueBounds,
)
from qpwipe.control.parameters import Scalar, offsets
from qpwipe.control.solver import QpsolversSolver, SolveStatus
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.limits import PANDA_LIMITS
from qpwipe.robot.state import RobotState

DT = 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_greedy_motion_never_crosses_position_or_velocity_limits(side: float) -> None:
    bounds = JointAccelerationBounds(PANDA_LIMITS, DT, position_margin_rad=0.0, velocity_margin=0.0)
    lim = PANDA_LIMITS
    q = (lim.q_min + lim.q_max) / 2
    dq = np.zeros(7)
    for _ in range(4000):
        lo, up = bounds.update(q, dq)
        assert np.all(lo <= up)
        ddq = up if side > 0 else lo  # push as hard as allowed toward one limit
        q_next = q + dq * DT + 0.5 * ddq * DT * DT
        dq = dq + ddq * DT
        q = q_next
        assert np.all(q <= lim.q_max + 1e-9) and np.all(q >= lim.q_min - 1e-9)
        assert np.all(np.abs(dq) <= lim.dq_max + 1e-9)
    # and the joints did get close to the limit they were pushed to
    target = lim.q_max if side > 0 else lim.q_min
    assert np.max(np.abs(q - target)) < 0.05


def test_joint_bounds_match_a_scalar_formula() -> None:
    L = PANDA_LIMITS
    bounds = JointAccelerationBounds(L, DT, position_margin_rad=0.02, velocity_margin=0.05,
                                     braking_fraction=0.5)
    rng = np.random.default_rng(4)
    for _ in range(200):
        q = rng.uniform(L.q_min - 0.01, L.q_max + 0.01)
        dq = rng.uniform(-1, 1, 7) * L.dq_max
        lo, up = bounds.update(q, dq)
        for j in range(7):
            qmax, qmin = L.q_max[j] - 0.02, L.q_min[j] + 0.02
            vmax, ab = L.dq_max[j] * 0.95, L.ddq_max[j] * 0.5
            d_up = qmax - q[j] - dq[j] * DT
            u = min((vmax - dq[j]) / DT, 2 * d_up / DT**2,
                    (np.sqrt(2 * ab * max(d_up, 0.0)) - dq[j]) / DT)
            d_lo = q[j] + dq[j] * DT - qmin
            lw = max((-vmax - dq[j]) / DT, -2 * d_lo / DT**2,
                     (-np.sqrt(2 * ab * max(d_lo, 0.0)) - dq[j]) / DT)
            assert up[j] == pytest.approx(u, rel=1e-9, abs=1e-6)
            assert lo[j] == pytest.approx(min(lw, u), rel=1e-9, abs=1e-6)


def test_state_beyond_a_limit_brakes_back() -> None:
    bounds = JointAccelerationBounds(PANDA_LIMITS, DT)
    q = PANDA_LIMITS.q_max + 0.01
    dq = np.full(7, 0.5)
    lo, up = bounds.update(q, dq)
    assert np.all(lo <= up)
    assert np.all(up < 0.0)  # every admissible acceleration brakes


def test_torque_window_combines_box_and_rate() -> None:
    tb = TorqueBounds(PANDA_LIMITS, DT, torque_margin=0.0, rate_margin=0.0)
    g = np.array([0.0, -30.0, 0.0, 20.0, 1.0, 2.0, 0.0])
    prev = np.array([0.0, 5.0, 0.0, 0.0, 0.0, 11.5, -11.9])
    lo, up = tb.update(g, prev)
    np.testing.assert_array_equal(tb.tau_d_prev, prev)
    tau_max = PANDA_LIMITS.tau_max
    expected_lo = np.maximum.reduce([-tau_max, g - tau_max, g + prev - 1.0])
    expected_up = np.minimum.reduce([tau_max, g + tau_max, g + prev + 1.0])
    # joint 6: the rate window (13.5 +- 1) left the 12 N m box; it is pulled onto the edge
    assert expected_lo[5] > expected_up[5]
    expected_lo = np.minimum(expected_lo, expected_up)
    np.testing.assert_allclose(lo, expected_lo)
    np.testing.assert_allclose(up, expected_up)
    # at rest, from zero commanded torque, the window is gravity +- 1 N m
    lo, up = tb.update(g, np.zeros(7))
    np.testing.assert_allclose(lo, g - 1.0)
    np.testing.assert_allclose(up, g + 1.0)


def test_bad_margins_raise() -> None:
    with pytest.raises(QpwipeValueError, match="velocity_margin"):
        JointAccelerationBounds(PANDA_LIMITS, DT, velocity_margin=1.5)
    with pytest.raises(QpwipeValueError, match="rate_margin"):
        TorqueBounds(PANDA_LIMITS, DT, rate_margin=-0.1)
    with pytest.raises(QpwipeValueError, match="dt"):
        TorqueBounds(PANDA_LIMITS, 0.0)


# A limit of one's own: |ddq_1| <= cap, as one two-sided row, compiled or in Python.
CAP = Layout(("cap", ()))
_C = offsets(CAP)


@compiled(LIMIT_ROWS_SIGNATURE)
def cap_rows(buffer, terms, q, dq, f_ext, dt, C, l, u) -> None:  # noqa: E741 # pragma: no cover
    for k in range(C.shape[1]):
        C[0, k] = 0.0
    C[0, 0] = 1.0
    l[0] = -buffer[_C.cap]
    u[0] = buffer[_C.cap]


class JointOneAccelerationCap(Limit):
    layout = CAP
    rows_function = cap_rows
    cap = Scalar("Largest |ddq_1| [rad/s^2].", minimum=0.0)

    def __init__(self, cap: float, name: str = "cap") -> None:
        super().__init__(name, rows=1)
        self.cap = cap


class PythonJointOneAccelerationCap(JointOneAccelerationCap):
    rows_function = None

    def compute_qp_inequalities(self, terms, state, dt) -> Inequalities:
        self.C[:] = 0.0
        self.C[0, 0] = 1.0
        self.l[0], self.u[0] = -self.cap, self.cap
        return Inequalities(self.C, self.l, self.u)


@pytest.mark.parametrize("kind", [JointOneAccelerationCap, PythonJointOneAccelerationCap])
def test_a_limit_of_ones_own_holds_on_every_cycle(robot, kind) -> None:
    """Joint 1 is asked to track a sideways step of the tool it cannot follow within the cap:
    the solution's ddq_1 stays within it on every cycle, and the rows are the QP's eighth."""
    cap = 0.5
    ctrl = Controller(robot, limits=[kind(cap)])
    free = Controller(robot)
    assert ctrl.problem.n_in == 8 and ctrl.limits["cap"].rows == 1
    plant = PinocchioBackend(robot)
    state = plant.read()
    pose = robot.tool_pose(robot.q_home)
    at_cap, free_peak = 0, 0.0
    for ctrl_ in (ctrl, free):
        ctrl_.tracking.set_reference(pose.translation + np.array([0.0, 0.05, 0.0]),
                                     rotation=pose.rotation)
    for _ in range(300):
        ctrl.step(state)
        free.step(state)
        assert ctrl.diagnostics.status is SolveStatus.SOLVED
        ddq_1 = ctrl.solver.result.x[0]
        assert abs(ddq_1) <= cap + 1e-6
        at_cap += abs(ddq_1) > cap - 1e-3
        free_peak = max(free_peak, abs(free.solver.result.x[0]))
        np.testing.assert_array_equal(ctrl.problem.C[7, :], np.eye(8)[0])
        plant.write(ctrl.command)
        state = plant.read()
    assert at_cap > 20  # the cap was active ...
    assert free_peak > 2.0 * cap  # ... and without it the same states ask for more


def test_limits_are_added_and_removed_by_name(robot) -> None:
    ctrl = Controller(robot)
    state = RobotState.from_values(robot.q_home)
    ctrl.add_limit(JointOneAccelerationCap(0.1))
    assert ctrl.problem.n_in == 8 and ctrl.solver.n_in == 8  # type: ignore[attr-defined]
    ctrl.step(state)
    assert ctrl.diagnostics.status is SolveStatus.SOLVED
    with pytest.raises(QpwipeValueError, match="a limit named 'cap' already exists"):
        ctrl.add_limit(JointOneAccelerationCap(0.2))
    ctrl.add_limit(PythonJointOneAccelerationCap(0.2, name="cap2"))
    assert ctrl.problem.n_in == 9
    ctrl.step(state)
    assert isinstance(ctrl.remove_limit("cap"), JointOneAccelerationCap)
    assert ctrl.problem.n_in == 8 and list(ctrl.limits) == ["cap2"]
    ctrl.step(state)
    assert ctrl.diagnostics.status is SolveStatus.SOLVED
    with pytest.raises(QpwipeValueError, match="no limit 'cap'"):
        ctrl.remove_limit("cap")
    with pytest.raises(QpwipeValueError, match="must be a Limit"):
        ctrl.add_limit(object())  # type: ignore[arg-type]
    given = Controller(robot, solver=QpsolversSolver(8, 7, "daqp"))
    with pytest.raises(QpwipeValueError, match="fixed size"):
        given.add_limit(JointOneAccelerationCap(0.1))
    with pytest.raises(QpwipeValueError, match="n_in=7"):
        Controller(robot, solver=QpsolversSolver(8, 7, "daqp"),
                   limits=[JointOneAccelerationCap(0.1)])
