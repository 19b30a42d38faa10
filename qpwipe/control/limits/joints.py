"""Joint position and velocity limits as bounds on this cycle's joint accelerations.

The law (:func:`joint_acceleration_bounds`), for the upper side (the lower side mirrors it),
with ``d = q_max - q - dq dt`` the distance to the limit after this step at constant velocity:

* velocity: ``dq + ddq dt <= dq_max``;
* position, one step: ``q + dq dt + ddq dt^2 / 2 <= q_max``;
* position, viability: after this step the joint must still be able to stop before
  ``q_max`` braking at ``braking_fraction * ddq_max``: ``dq + ddq dt <= sqrt(2 a_brake max(d, 0))``
  (in the spirit of Del Prete, RA-L 2018).

Where the state already violates a limit (the bounds cross), the upper bound is kept and the
lower bound lowered to it, which brakes back toward the admissible set.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, Layout, void
from qpwipe._validation import positive_float
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Parameters, Scalar, offsets
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.limits import JointLimits

N = 7
JOINT_BOUNDS = Layout(
    ("dt", ()), ("limit", (2 * N,)), ("dq_max", (2 * N,)), ("two_a_brake", (2 * N,)),
    ("lower", (N,)), ("upper", (N,)),
)
"""The bounds' buffer: the period, each side's constants (0..6 the upper side, 7..13 the lower
side mirrored: ``q_max`` and ``-q_min`` with their margins, the velocity limits, twice the
braking accelerations), and the bounds the law writes [rad/s^2]."""
_J = offsets(JOINT_BOUNDS)
_SIZE = JOINT_BOUNDS.size


@compiled(void(F1, R1, R1))
def joint_acceleration_bounds(
    buffer: np.ndarray, q: np.ndarray, dq: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The bounds ``lower``, ``upper`` on ``ddq`` [rad/s^2] at ``q`` [rad], ``dq`` [rad/s] into
    ``buffer`` (module docstring)."""
    if buffer.shape[0] != _SIZE or q.shape[0] != N or dq.shape[0] != N:
        raise ValueError("joint_acceleration_bounds needs a JOINT_BOUNDS buffer, q and dq (7,)")
    dt = buffer[_J.dt]
    lower = buffer[_J.lower:_J.lower + N]
    upper = buffer[_J.upper:_J.upper + N]
    for i in range(2 * N):
        sign = 1.0 if i < N else -1.0
        j = i if i < N else i - N
        v = sign * dq[j]  # the velocity toward this side's limit
        dist = buffer[_J.limit + i] - (sign * q[j] + v * dt)
        bound = buffer[_J.dq_max + i]
        bound = min(bound, v + dist * (2.0 / dt))
        bound = min(bound, math.sqrt(buffer[_J.two_a_brake + i] * max(dist, 0.0)))
        bound = (bound - v) / dt
        if i < N:
            upper[j] = bound
        else:
            lower[j] = -bound
    for j in range(N):
        lower[j] = min(lower[j], upper[j])


class JointAccelerationBounds(Parameters):
    """Bounds on ``ddq`` [rad/s^2] for one period ``dt`` [s] from the joint position and velocity
    limits (module docstring).

    Args:
        limits: Joint limits.
        dt: Control period [s].
        position_margin_rad: Margin kept inside the position limits [rad].
        velocity_margin: Fraction of ``dq_max`` kept as margin [-].
        braking_fraction: Fraction of ``ddq_max`` assumed for braking [-].
        buffer: Storage (:data:`JOINT_BOUNDS`), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = JOINT_BOUNDS
    dt = Scalar("Control period [s].")
    lower = Array("Last bounds computed: lower [rad/s^2] (7,).")
    upper = Array("Last bounds computed: upper [rad/s^2] (7,).")

    def __init__(
        self,
        limits: JointLimits,
        dt: float = DEFAULTS.dt,
        position_margin_rad: float = DEFAULTS.position_margin_rad,
        velocity_margin: float = DEFAULTS.velocity_margin,
        braking_fraction: float = DEFAULTS.braking_fraction,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(buffer)
        if not 0.0 <= velocity_margin < 1.0:
            raise QpwipeValueError(f"velocity_margin must be in [0, 1), got {velocity_margin}")
        if not 0.0 < braking_fraction <= 1.0:
            raise QpwipeValueError(f"braking_fraction must be in (0, 1], got {braking_fraction}")
        self.dt = positive_float("dt", dt)
        q_min = limits.q_min + position_margin_rad
        q_max = limits.q_max - position_margin_rad
        dq_max = limits.dq_max * (1.0 - velocity_margin)
        a_brake = limits.ddq_max * braking_fraction
        views = self._views
        views["limit"][:] = np.concatenate([q_max, -q_min])
        views["dq_max"][:] = np.concatenate([dq_max, dq_max])
        views["two_a_brake"][:] = 2.0 * np.concatenate([a_brake, a_brake])

    def update(
        self, q: NDArray[np.float64], dq: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Compute and return ``(lower, upper)`` [rad/s^2] at ``q`` [rad], ``dq`` [rad/s]."""
        joint_acceleration_bounds(self.buffer, q, dq)
        return self.lower, self.upper
