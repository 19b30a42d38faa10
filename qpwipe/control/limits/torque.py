"""The torque box and the torque-rate limit: one two-sided bound on this cycle's total torque.

Franka limits the torque it is *commanded*, ``tau_d = tau - g(q)`` (the robot adds its gravity
compensation), to ``|tau_d| <= tau_max`` and ``|tau_d - tau_d_prev| <= dtau_max dt``. The motors
also bound the total torque ``|tau| <= tau_max`` (what a simulator's actuators enforce). The
intersection is one box on ``tau`` (the law, :func:`torque_bounds`):

    max(-tau_max, g - tau_max, g + tau_d_prev - r)
        <= tau <= min(tau_max, g + tau_max, g + tau_d_prev + r)

with ``r = (1 - rate_margin) dtau_max dt`` and the torque limits shrunk by ``torque_margin``.
A window that left the box (gravity moved) is pulled back onto its nearest edge.

``tau_d_prev``, the rate limit's memory, lives here: a controller started at rest begins from
``tau_d_prev = 0``, zero torque above gravity, never a zero total torque that would let the arm
drop.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, Layout, void
from qpwipe._validation import positive_float
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Parameters, offsets
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.limits import JointLimits

N = 7
TORQUE_BOUNDS = Layout(
    ("tau_max", (N,)), ("max_step", (N,)), ("tau_d_prev", (N,)), ("lower", (N,)),
    ("upper", (N,)),
)
"""The bounds' buffer: the torque limits and the largest step per cycle with their margins
[N m], the last command without gravity [N m], and the bounds the law writes [N m]."""
_B = offsets(TORQUE_BOUNDS)
_SIZE = TORQUE_BOUNDS.size


@compiled(void(F1, R1))
def torque_bounds(buffer: np.ndarray, gravity: np.ndarray) -> None:  # pragma: no cover
    """The bounds ``lower``, ``upper`` on the total torque [N m] given g(q) [N m] into ``buffer``
    (module docstring)."""
    if buffer.shape[0] != _SIZE or gravity.shape[0] != N:
        raise ValueError("torque_bounds needs a TORQUE_BOUNDS buffer and gravity (7,)")
    for k in range(N):
        tau_max = buffer[_B.tau_max + k]
        step = buffer[_B.max_step + k]
        g = gravity[k]
        centre = g + buffer[_B.tau_d_prev + k]
        lo = max(centre - step, g - tau_max, -tau_max)
        up = min(centre + step, g + tau_max, tau_max)
        buffer[_B.lower + k] = min(lo, up)
        buffer[_B.upper + k] = up


class TorqueBounds(Parameters):
    """Two-sided bound on the total joint torque ``tau`` [N m] of this cycle (module docstring).

    Args:
        limits: Joint limits.
        dt: Control period [s].
        torque_margin: Fraction of ``tau_max`` kept as margin [-].
        rate_margin: Fraction of ``dtau_max dt`` kept as margin [-].
        buffer: Storage (:data:`TORQUE_BOUNDS`), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = TORQUE_BOUNDS
    tau_max = Array("Torque limits with the margin [N m] (7,).")
    max_step = Array("Largest torque step per cycle with the margin [N m] (7,).")
    tau_d_prev = Array("The last torque commanded without gravity [N m] (7,).")
    lower = Array("Last bounds computed: lower [N m] (7,).")
    upper = Array("Last bounds computed: upper [N m] (7,).")

    def __init__(
        self,
        limits: JointLimits,
        dt: float = DEFAULTS.dt,
        torque_margin: float = DEFAULTS.torque_margin,
        rate_margin: float = DEFAULTS.rate_margin,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(buffer)
        positive_float("dt", dt)
        if not 0.0 <= torque_margin < 1.0:
            raise QpwipeValueError(f"torque_margin must be in [0, 1), got {torque_margin}")
        if not 0.0 <= rate_margin < 1.0:
            raise QpwipeValueError(f"rate_margin must be in [0, 1), got {rate_margin}")
        self.tau_max = limits.tau_max * (1.0 - torque_margin)
        self.max_step = limits.dtau_max * dt * (1.0 - rate_margin)

    def update(
        self, gravity: NDArray[np.float64], tau_d_prev: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Return ``(lower, upper)`` [N m] on the total torque given g(q) [N m] and, when given,
        the previous command without gravity ``tau_d_prev`` [N m] (else :attr:`tau_d_prev`)."""
        if tau_d_prev is not None:
            self.tau_d_prev = tau_d_prev
        torque_bounds(self.buffer, gravity)
        return self.lower, self.upper
