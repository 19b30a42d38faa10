"""The friction feedforward's law against the formulas written here: the filter's step
response, the direction, the cap, and when nothing is fed forward."""

from __future__ import annotations

import math

import numpy as np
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
