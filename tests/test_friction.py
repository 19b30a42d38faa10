"""The friction feedforward's law against the formulas written here: the filter's step
response, the direction, the cap, and when nothing is fed forward."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.control.friction import FrictionFeedforward
from qpwipe.errors import QpwipeValueError

DT = 1e-3
N = np.array([0.0, 0.0, 1.0])


def _wrench(pressing_n: float, tangential: np.ndarray) -> np.ndarray:
    """The wrench the robot applies (Franka's sign): pressing along -n, friction in-plane."""
    f = np.zeros(6)
    f[:3] = -pressing_n * N + tangential
    return f


def test_the_filter_has_the_first_order_step_response() -> None:
    """From a first sample w0, a constant input f gives w_k = f + (1 - alpha)^k (w0 - f) with
    alpha = 1 - exp(-2 pi f_c dt)."""
    ff = FrictionFeedforward(DT, wrench_filter_hz=30.0)
    alpha = 1.0 - math.exp(-2.0 * math.pi * 30.0 * DT)
    first, later = _wrench(10.0, np.zeros(3)), _wrench(20.0, np.array([3.0, 0.0, 0.0]))
    ff.update(first, N, np.zeros(3), active=False)
    np.testing.assert_array_equal(ff.wrench, first)  # the first sample as it is
    for k in range(1, 60):
        ff.update(later, N, np.zeros(3), active=False)
        np.testing.assert_allclose(ff.wrench, later + (1 - alpha) ** k * (first - later),
                                   rtol=1e-12, atol=1e-12)
    ff.reset()
    ff.update(first, N, np.zeros(3), active=False)
    np.testing.assert_array_equal(ff.wrench, first)
    unfiltered = FrictionFeedforward(DT, wrench_filter_hz=0.0)
    unfiltered.update(first, N, np.zeros(3), active=False)
    unfiltered.update(later, N, np.zeros(3), active=False)
    np.testing.assert_array_equal(unfiltered.wrench, later)


@pytest.mark.parametrize(
    ("velocity", "friction", "pressing", "expected"),
    [
        # sliding along +x, friction along +x (the robot pushes against it): fed forward
        ([0.1, 0.0, 0.0], [4.0, 0.0, 0.0], 10.0, [4.0, 0.0, 0.0]),
        # only the component along the sliding direction, the normal velocity ignored
        ([0.0, 0.2, -0.3], [1.0, 2.5, 0.0], 10.0, [0.0, 2.5, 0.0]),
        # capped at mu_max times the pressing force
        ([0.1, 0.0, 0.0], [15.0, 0.0, 0.0], 10.0, [10.0, 0.0, 0.0]),
        # a reaction along -u (the board pushes the pad ahead) is not fed forward
        ([0.1, 0.0, 0.0], [-4.0, 0.0, 0.0], 10.0, [0.0, 0.0, 0.0]),
        # not pressing: nothing
        ([0.1, 0.0, 0.0], [4.0, 0.0, 0.0], -1.0, [0.0, 0.0, 0.0]),
        # below the sliding speed: nothing
        ([5e-4, 0.0, 0.0], [4.0, 0.0, 0.0], 10.0, [0.0, 0.0, 0.0]),
    ],
)
def test_the_friction_fed_forward(velocity, friction, pressing, expected) -> None:
    ff = FrictionFeedforward(DT, friction_compensation=1.0, friction_max_coefficient=1.0,
                             sliding_speed_m_s=1e-3)
    force = ff.update(_wrench(pressing, np.array(friction)), N, np.array(velocity), active=True)
    np.testing.assert_allclose(force, expected, atol=1e-12)


def test_the_gain_scales_and_out_of_contact_nothing_is_fed_forward() -> None:
    wrench = _wrench(10.0, np.array([4.0, 0.0, 0.0]))
    half = FrictionFeedforward(DT, friction_compensation=0.5)
    np.testing.assert_allclose(half.update(wrench, N, np.array([0.1, 0, 0]), True), [2.0, 0, 0])
    assert not half.update(wrench, N, np.array([0.1, 0, 0]), False).any()
    tilted = np.array([0.0, math.sin(0.3), math.cos(0.3)])
    ff = FrictionFeedforward(DT)
    along = np.cross(tilted, [1.0, 0.0, 0.0])  # in the tilted plane
    f = np.zeros(6)
    f[:3] = -10.0 * tilted + 3.0 * along
    np.testing.assert_allclose(ff.update(f, tilted, 0.2 * along, True), 3.0 * along, atol=1e-12)
    with pytest.raises(QpwipeValueError, match="friction_compensation"):
        FrictionFeedforward(DT, friction_compensation=1.5)


def _sliding_contact(robot):
    """A controller pressing on a tilted board while its reference slides along board x."""
    from qpwipe.control.controller import Controller, ControllerConfig

    q = robot.q_home.copy()
    config = ControllerConfig(friction_max_coefficient=0.8)
    ctrl = Controller(robot, config)
    board = pin.exp3(np.array([0.1, -0.2, 0.3]))
    pose = robot.tool_pose(q)
    ctrl.tracking.set_reference(pose.translation, board[:, 0] * 0.1, rotation=pose.rotation)
    ctrl.enter_contact(board, 10.0)
    return ctrl, q, board


def _board_wrench(board: np.ndarray, pressing_n: float, friction_n: float) -> np.ndarray:
    """Franka's sign: pressing along -n, the pad's friction pushing the board along +u."""
    f = np.zeros(6)
    f[:3] = -pressing_n * board[:, 2] + friction_n * board[:, 0]
    return f


@pytest.mark.slow
def test_the_controller_feeds_forward_the_filtered_coefficient_times_the_latest_force(
        robot) -> None:
    """The controller's step, against the filter in closed form over the whole history,
    ``w_k = (1 - a)^k x_0 + sum_j a (1 - a)^(k - j) x_j`` (``a = 1 - exp(-2 pi f_c T)``): its
    friction over its pressing force capped at ``friction_max_coefficient``, times the latest
    pressing force."""
    from qpwipe.robot.state import RobotState

    ctrl, q, board = _sliding_contact(robot)
    config = ctrl.config
    a = 1.0 - math.exp(-2.0 * math.pi * config.wrench_filter_hz * config.dt)
    rng = np.random.default_rng(3)
    pressing = 10.0 + rng.normal(size=400) * 2.0
    friction = (0.3 + 0.8 * (np.arange(400) > 200)) * pressing + rng.normal(size=400) * 0.5
    u = board[:, 0]
    capped = 0
    for k in range(400):
        state = RobotState.from_values(q, np.zeros(7),
                                       _board_wrench(board, pressing[k], friction[k]), t=k * DT)
        ctrl.step(state)
        weights = a * (1.0 - a) ** (k - np.arange(k + 1))
        weights[0] = (1.0 - a) ** k
        along_f, pressing_f = weights @ friction[:k + 1], weights @ pressing[:k + 1]
        coefficient = min(along_f / pressing_f, 0.8)
        capped += coefficient == 0.8
        np.testing.assert_allclose(ctrl.friction.force, coefficient * pressing[k] * u,
                                   rtol=1e-9, atol=1e-12)
    assert 50 < capped < 200  # both sides of the cap were exercised


def test_the_feedforward_follows_a_step_of_the_pressing_force_at_once(robot) -> None:
    """Coulomb friction ``mu N`` moves with the normal force in the same instant: with the
    board's friction coefficient steady at 0.7, a step of the pressing force from 10 to 14 N
    changes the fed-forward friction to 0.7 x 14 N on that very cycle (what the wrench filter
    only reaches after tens of cycles), so it cancels the friction's response to the normal
    force, whose lag makes the contact chatter at period 2 (docs/formulation.md)."""
    from qpwipe.robot.state import RobotState

    ctrl, q, board = _sliding_contact(robot)
    for k in range(300):
        pressing = 10.0 if k < 200 else 14.0
        state = RobotState.from_values(q, np.zeros(7),
                                       _board_wrench(board, pressing, 0.7 * pressing), t=k * DT)
        ctrl.step(state)
        magnitude = float(np.linalg.norm(ctrl.friction.force))
        assert magnitude == pytest.approx(0.7 * pressing, rel=1e-9), k
        np.testing.assert_allclose(ctrl.friction.force / magnitude, board[:, 0], atol=1e-12)


def test_the_scale_is_the_latest_force_and_the_coefficient_the_filtered_one() -> None:
    """With a filtered coefficient of 0.4 (steady history) and a latest pressing force of 0 or
    below, nothing is fed forward; with a latest force of 25 N, 0.4 x 25 N."""
    ff = FrictionFeedforward(DT, friction_max_coefficient=1.0)
    v = np.array([0.1, 0.0, 0.0])
    steady = _wrench(10.0, np.array([4.0, 0.0, 0.0]))
    for _ in range(2000):
        ff.update(steady, N, v, active=True)
    np.testing.assert_allclose(ff.force, [4.0, 0.0, 0.0], rtol=1e-12)
    off = _wrench(-1.0, np.array([4.0, 0.0, 0.0]))
    assert not ff.update(off, N, v, active=True).any()
    ff.reset()
    for _ in range(2000):
        ff.update(steady, N, v, active=True)
    latest = _wrench(25.0, np.array([4.0, 0.0, 0.0]))
    coefficient = (ff.wrench[0] + ff.filter_alpha * (latest[0] - ff.wrench[0])) / -(
        ff.wrench[2] + ff.filter_alpha * (latest[2] - ff.wrench[2]))
    np.testing.assert_allclose(ff.update(latest, N, v, active=True),
                               [coefficient * 25.0, 0.0, 0.0], rtol=1e-12)
