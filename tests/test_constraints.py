"""The hard-limit bounds, checked by stepping joints with the most aggressive admissible ddq."""

from __future__ import annotations

import numpy as np
import pytest

from qpwipe.control.constraints import JointAccelerationBounds, TorqueBounds
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.limits import PANDA_LIMITS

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
