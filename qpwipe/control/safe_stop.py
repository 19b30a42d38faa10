"""The safe hold's torque: brake every joint to rest, then hold the arm against gravity.

The controller falls back to this torque when its QP has no solution, and a behaviour commands
it from a fault on, so it starts from whatever state the QP leaves behind, at speed included.
It does more than damp (joint damping alone let the FR3 coast 0.47 rad per joint from half of
its velocity limits, where this law stops it within 0.11 rad: ``tests/test_safe_stop.py``):
every joint is decelerated towards rest through the arm's own dynamics (the law,
:func:`safe_stop_torque`):

    ddq_brake = -clip(dq / brake_time_s, -ddq_max, ddq_max)
    tau = M(q) ddq_brake + h(q, dq) - d dq,    d_i = min(safe_damping, DAMPING_CAP M_ii / dt)

(``h = C(q, dq) dq + g(q)``), so the model's coupling is compensated, each joint's speed
decays with the time constant ``brake_time_s`` and at most at its acceleration limit, and the
damping term keeps braking where the model is wrong. A damping held over one sample period
is stable only while ``d dt / M_ii < 2``: the FR3's joint 7 has ``M_77 = 0.0019 kg m^2``
(without rotor inertia), where 5 N m s/rad gives 2.6, so each joint's damping is capped at
``DAMPING_CAP M_ii / dt``. At rest the torque is the gravity torque.

The result is clipped to the box of :class:`~qpwipe.control.limits.torque.TorqueBounds` (the
torque limits, and the torque-rate limit from the last command), so the command changes only
as a Franka accepts. That clip is per joint, and it is what this law cannot get around: after a
fault that came while the QP was accelerating hard, the command ramps down at the rate limit
while the joint keeps speeding up, and the joints' clipped torques no longer cancel their
coupling, so a joint near its velocity limit can pass it (``tests/test_guards.py`` records
one such case as a strict xfail).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, Layout, void
from qpwipe._validation import nonnegative_float, positive_float
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.limits.torque import TORQUE_BOUNDS, torque_bounds
from qpwipe.control.parameters import Array, Parameters, Scalar, offsets
from qpwipe.control.torque_map import COMMAND
from qpwipe.robot.dynamics import TERMS
from qpwipe.robot.limits import JointLimits

N = 7
DAMPING_CAP = 0.2
"""A joint's hold damping is at most this times its inertia ``M_ii`` over the period ``dt``
(``d dt / M_ii <= 0.2``, far inside the sampled damper's stability bound of 2)."""
SAFE_STOP = Layout(("dt", ()), ("brake_time_s", ()), ("damping", ()), ("ddq_max", (N,)))
"""The hold's buffer: the period [s], the braking time constant [s], the joint damping
[N m s/rad] and the acceleration limits [rad/s^2]."""
_S = offsets(SAFE_STOP)
_B = offsets(TORQUE_BOUNDS)
_C = offsets(COMMAND)
_M = offsets(TERMS)
_SIZE, _BOUNDS_SIZE, _COMMAND_SIZE, _TERMS_SIZE = (
    SAFE_STOP.size, TORQUE_BOUNDS.size, COMMAND.size, TERMS.size
)


@compiled(void(R1, R1, R1, F1, F1))
def safe_stop_torque(
    buffer: np.ndarray, terms: np.ndarray, dq: np.ndarray, bounds: np.ndarray,
    command: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The braking hold torque (module docstring) at the model terms ``terms`` (TERMS: M, h,
    g) and joint velocities ``dq`` [rad/s] into ``command`` (COMMAND) [N m], clipped to the
    torque bounds computed in ``bounds`` (TORQUE_BOUNDS, from its ``tau_d_prev``, which it then
    sets to the command without gravity)."""
    if (buffer.shape[0] != _SIZE or terms.shape[0] != _TERMS_SIZE or dq.shape[0] != N
            or bounds.shape[0] != _BOUNDS_SIZE or command.shape[0] != _COMMAND_SIZE):
        raise ValueError("safe_stop_torque needs the SAFE_STOP and TERMS buffers, dq (7,), the "
                         "TORQUE_BOUNDS and COMMAND buffers")
    M = terms[_M.M:_M.M + N * N].reshape((N, N))
    h = terms[_M.h:_M.h + N]
    g = terms[_M.g:_M.g + N]
    torque_bounds(bounds, g)
    rate = -1.0 / buffer[_S.brake_time_s]
    cap = DAMPING_CAP / buffer[_S.dt]
    damping = buffer[_S.damping]
    for i in range(N):
        tau = h[i]
        for k in range(N):  # M ddq_brake, ddq_brake recomputed: no array allocated
            a_max = buffer[_S.ddq_max + k]
            tau += M[i, k] * min(max(dq[k] * rate, -a_max), a_max)
        tau -= min(M[i, i] * cap, damping) * dq[i]
        tau = min(max(tau, bounds[_B.lower + i]), bounds[_B.upper + i])
        command[_C.tau_total + i] = tau
        command[_C.gravity + i] = g[i]
        command[_C.tau_without_gravity + i] = tau - g[i]
        bounds[_B.tau_d_prev + i] = tau - g[i]


class SafeStop(Parameters):
    """The braking hold torque of a 7-joint arm (module docstring).

    Args:
        limits: The arm's joint limits (its acceleration limits ``ddq_max`` [rad/s^2] bound
            the braking).
        brake_time_s: Time constant of the speed's decay [s] (``> 0``).
        damping: Joint damping added to the braking [N m s/rad] (``>= 0``), capped per joint
            at :data:`DAMPING_CAP` ``M_ii / dt``.
        dt: The control period [s].
        buffer: Storage (:data:`SAFE_STOP`), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS` (``safe_brake_time_s``,
    ``safe_damping``).
    """

    layout = SAFE_STOP
    dt = Scalar("Control period [s].", minimum=0.0)
    brake_time_s = Scalar("Time constant of the braking [s].", minimum=0.0)
    damping = Scalar("Joint damping of the hold [N m s/rad].", minimum=0.0)
    ddq_max = Array("The braking's acceleration limits [rad/s^2] (7,).")

    def __init__(
        self,
        limits: JointLimits,
        brake_time_s: float = DEFAULTS.safe_brake_time_s,
        damping: float = DEFAULTS.safe_damping,
        dt: float = DEFAULTS.dt,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(buffer)
        self.dt = positive_float("dt", dt)
        self.brake_time_s = positive_float("safe_brake_time_s", brake_time_s)
        self.damping = nonnegative_float("safe_damping", damping)
        self.ddq_max = np.asarray(limits.ddq_max, dtype=np.float64)

    def torque(
        self, terms: NDArray[np.float64], dq: NDArray[np.float64],
        torque_bounds: NDArray[np.float64], command: NDArray[np.float64],
    ) -> None:
        """:func:`safe_stop_torque` with this hold's parameters: the model terms ``terms``
        (a :class:`~qpwipe.robot.dynamics.DynamicsTerms` buffer), ``dq`` [rad/s], the torque
        bounds' buffer and the command's buffer it writes [N m]."""
        safe_stop_torque(self.buffer, terms, dq, torque_bounds, command)


__all__ = ["DAMPING_CAP", "SAFE_STOP", "SafeStop", "safe_stop_torque"]
