"""The torque map against Pinocchio's RNEA, the post-solve torque and the safe torque against
the formulas written here."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpwipe.control.limits import TorqueBounds
from qpwipe.control.torque_map import COMMAND, solution_torque, torque_rows
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.limits import PANDA_LIMITS
from tests.conftest import random_configuration

DT = 1e-3


def test_the_torque_rows_are_the_inverse_dynamics_with_the_contact_force(robot) -> None:
    """``C x + d = rnea(q, dq, ddq) + J_lin^T f_fric - J_lin^T n f_n`` for any x."""
    rng = np.random.default_rng(8)
    model, data = robot.model, robot.model.createData()
    terms = DynamicsTerms(robot)
    C, d = np.zeros((9, 8)), np.zeros(7)
    for _ in range(25):
        q = random_configuration(robot, rng)
        dq = rng.uniform(-1, 1, 7)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        friction = rng.normal(size=3) * 4.0
        terms.update(q, dq)
        torque_rows(terms.buffer, n, friction, C, d)
        x = np.concatenate([rng.normal(size=7), [rng.uniform(0, 30)]])
        J = pin.computeFrameJacobian(model, data, q, robot.tool_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        expected = pin.rnea(model, data, q, dq, x[:7]) + J[:3].T @ friction - J[:3].T @ n * x[7]
        np.testing.assert_allclose(C[:7] @ x + d, expected, atol=1e-9)
        assert not C[7:].any()  # rows after the torque rows are not touched


def test_the_solution_torque_is_clipped_to_its_bounds_and_remembered() -> None:
    rng = np.random.default_rng(2)
    bounds = TorqueBounds(PANDA_LIMITS, DT)
    command = np.zeros(COMMAND.size)
    active = np.zeros((4, 7), dtype=bool)
    g = rng.normal(size=7) * 10
    bounds.update(g, np.zeros(7))
    C, d, x = rng.normal(size=(7, 8)), rng.normal(size=7), rng.normal(size=8)
    solution_torque(x, C, d, g, bounds.buffer, command, active)
    tau = np.clip(C @ x + d, bounds.lower, bounds.upper)
    views = COMMAND.views(command)
    np.testing.assert_allclose(views["tau_total"], tau, atol=1e-12)
    np.testing.assert_allclose(views["tau_without_gravity"], tau - g, atol=1e-12)
    np.testing.assert_array_equal(views["gravity"], g)
    np.testing.assert_allclose(bounds.tau_d_prev, tau - g, atol=1e-12)
    np.testing.assert_array_equal(active[0], tau >= bounds.upper - 1e-6)
    np.testing.assert_array_equal(active[1], tau <= bounds.lower + 1e-6)
    assert active[:2].any()  # random rows leave the 1 N m window somewhere
