"""The safe hold's torque: brake every joint to rest, then hold the arm against gravity.

The controller falls back to this torque when its QP has no solution, and a behaviour commands
it from a fault on. It must be safe from any state the QP leaves behind, at speed included, so
it does more than damp: joint damping alone lets the arm's momentum flow from one joint into
another (the mass matrix couples them), and a joint can coast past its velocity limit after a
fault at speed. Here every joint is decelerated towards rest through the arm's own dynamics:

    ddq_brake = -clip(dq / brake_time_s, -ddq_max, ddq_max)
    tau = M(q) ddq_brake + h(q, dq) - d dq,    d_i = min(safe_damping, DAMPING_CAP M_ii / dt)

(``h = C(q, dq) dq + g(q)``), so the model's coupling is compensated, each joint's speed
decays with the time constant ``brake_time_s`` and at most at its acceleration limit, and the
damping term keeps braking where the model is wrong. A damping held over one sample period
is stable only while ``d dt / M_ii < 2``: the FR3's joint 7 has ``M_77 = 0.0019 kg m^2``
(without rotor inertia), where 5 N m s/rad gives 2.6, so each joint's damping is capped at
``DAMPING_CAP M_ii / dt``. At rest the torque is the gravity torque.

The result is clipped to the box of :class:`~qpwipe.control.constraints.TorqueBounds` (the
torque limits, and the torque-rate limit from the last command), so the command changes only
as a Franka accepts; that rate limit is also what delays the braking after a fault that came
while the QP was accelerating hard.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import nonnegative_float, positive_float
from qpwipe.control.constraints import TorqueBounds
from qpwipe.robot.limits import JointLimits

DAMPING_CAP = 0.2
"""A joint's hold damping is at most this times its inertia ``M_ii`` over the period ``dt``
(``d dt / M_ii <= 0.2``, far inside the sampled damper's stability bound of 2)."""


class SafeStop:
    """The braking hold torque of a 7-joint arm (see the module's docstring).

    Args:
        limits: The arm's joint limits (its acceleration limits ``ddq_max`` [rad/s^2] bound
            the braking).
        torque_bounds: The controller's torque box (torque and torque-rate limits with
            their margins).
        brake_time_s [s]: time constant of the speed's decay (``> 0``).
        damping [N m s/rad]: joint damping added to the braking (``>= 0``), capped per joint
            at :data:`DAMPING_CAP` ``M_ii / dt``.
        dt [s]: the control period.
    """

    def __init__(
        self, limits: JointLimits, torque_bounds: TorqueBounds, brake_time_s: float,
        damping: float, dt: float,
    ) -> None:
        self.dt = positive_float("dt", dt)
        self.brake_time_s = positive_float("safe_brake_time_s", brake_time_s)
        self.damping = nonnegative_float("safe_damping", damping)
        self._ddq_max = np.array(limits.ddq_max, dtype=np.float64)
        self._bounds = torque_bounds
        self._ddq = np.zeros(7)
        self._tau = np.zeros(7)
        self._damping = np.zeros(7)

    def torque(
        self, M: NDArray[np.float64], h: NDArray[np.float64], g: NDArray[np.float64],
        dq: NDArray[np.float64], tau_d_prev: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """The total braking torque [N m] (7,) at mass matrix ``M`` [kg m^2] (symmetric),
        nonlinear effects ``h`` and gravity ``g`` [N m], joint velocities ``dq`` [rad/s] and
        the last command without gravity ``tau_d_prev`` [N m]. The returned array is
        overwritten by the next call."""
        ddq, tau = self._ddq, self._tau
        np.multiply(dq, -1.0 / self.brake_time_s, out=ddq)
        np.clip(ddq, -self._ddq_max, self._ddq_max, out=ddq)
        np.dot(M, ddq, out=tau)
        tau += h
        d = self._damping
        np.multiply(np.diagonal(M), DAMPING_CAP / self.dt, out=d)
        np.minimum(d, self.damping, out=d)
        d *= dq
        tau -= d
        lower, upper = self._bounds.update(g, tau_d_prev)
        np.clip(tau, lower, upper, out=tau)
        return tau


__all__ = ["DAMPING_CAP", "SafeStop"]
