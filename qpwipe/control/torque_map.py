"""The torque as an affine map of the QP variable, and the torque the controller commands.

From the rigid-body dynamics with the measured contact wrench (docs/formulation.md, equation
(1)), the joint torque [N m] of a QP solution ``x = [ddq; f_n]`` is

    tau = M ddq + h + J_lin^T f_fric - J_lin^T n f_n = C x + d,
    C = [M, -J_lin^T n],  d = h + J_lin^T f_fric

(:func:`torque_rows`), with ``f_fric`` the friction feedforward (:mod:`qpwipe.control.friction`)
and ``n`` the board normal. The torque limits bound these rows; after the solve,
:func:`solution_torque` computes ``tau`` and clips it to the torque bounds (the solver meets
them to its tolerance, the clip makes them exact). The safe hold, the fallback, is
:mod:`qpwipe.control.safe_stop`.
"""

from __future__ import annotations

import numpy as np

from qpwipe._compiled import B2, F1, F2, R1, R2, Layout, void
from qpwipe.control._jit import compiled
from qpwipe.control.limits.torque import TORQUE_BOUNDS
from qpwipe.control.parameters import offsets
from qpwipe.robot.dynamics import TERMS

N = 7
NX = N + 1
COMMAND = Layout(("tau_total", (N,)), ("gravity", (N,)), ("tau_without_gravity", (N,)))
"""A :class:`~qpwipe.robot.state.TorqueCommand`'s arrays [N m]."""
_C = offsets(COMMAND)
_B = offsets(TORQUE_BOUNDS)
_COMMAND_SIZE = COMMAND.size
_BOUNDS_SIZE = TORQUE_BOUNDS.size
_TERMS_SIZE = TERMS.size
_M = offsets(TERMS)
_ACTIVE_TOLERANCE = 1e-6
"""How close to a bound [N m or rad/s^2] a value counts as at the bound."""


@compiled(void(R1, R1, R1, F2, F1))
def torque_rows(
    terms: np.ndarray, normal: np.ndarray, friction_force: np.ndarray, C: np.ndarray,
    d: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The first seven rows of ``C`` (at least 7, 8) and ``d`` (7,) of ``tau = C x + d`` from
    the model terms, the board normal ``n`` and the friction force to feed forward [N]."""
    if (terms.shape[0] != _TERMS_SIZE or normal.shape[0] != 3 or friction_force.shape[0] != 3
            or C.shape[0] < N or C.shape[1] != NX or d.shape[0] != N):
        raise ValueError("torque_rows needs a TERMS buffer, normal and friction_force (3,), "
                         "C (>= 7, 8) and d (7,)")
    M = terms[_M.M:_M.M + N * N].reshape((N, N))
    h = terms[_M.h:_M.h + N]
    J = terms[_M.J:_M.J + 6 * N].reshape((6, N))
    n0, n1, n2 = normal[0], normal[1], normal[2]
    f0, f1, f2 = friction_force[0], friction_force[1], friction_force[2]
    for i in range(N):
        for k in range(N):
            C[i, k] = M[i, k]
        C[i, N] = -(n0 * J[0, i] + n1 * J[1, i] + n2 * J[2, i])
        d[i] = h[i] + (f0 * J[0, i] + f1 * J[1, i] + f2 * J[2, i])


@compiled(void(R1, R2, R1, R1, F1, F1, B2))
def solution_torque(
    x: np.ndarray, C: np.ndarray, d: np.ndarray, gravity: np.ndarray, bounds: np.ndarray,
    command: np.ndarray, active: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``tau = C x + d`` of a solution ``x`` clipped to the torque bounds in ``bounds``
    (:data:`~qpwipe.control.limits.torque.TORQUE_BOUNDS`) into ``command`` (:data:`COMMAND`),
    and the rate limit's memory ``tau_d_prev = tau - g``; rows 0 and 1 of ``active`` flag the
    joints at their upper and lower torque bound."""
    if (x.shape[0] != NX or C.shape[0] < N or C.shape[1] != NX or d.shape[0] != N
            or gravity.shape[0] != N or bounds.shape[0] != _BOUNDS_SIZE
            or command.shape[0] != _COMMAND_SIZE or active.shape[0] < 2
            or active.shape[1] != N):
        raise ValueError("solution_torque needs x (8,), C (>= 7, 8), d, gravity (7,), the "
                         "TORQUE_BOUNDS and COMMAND buffers and active (>= 2, 7)")
    for i in range(N):
        t = d[i]
        for k in range(NX):
            t += C[i, k] * x[k]
        upper = bounds[_B.upper + i]
        lower = bounds[_B.lower + i]
        t = max(min(t, upper), lower)
        g = gravity[i]
        command[_C.tau_total + i] = t
        command[_C.gravity + i] = g
        command[_C.tau_without_gravity + i] = t - g
        bounds[_B.tau_d_prev + i] = t - g
        active[0, i] = t >= upper - _ACTIVE_TOLERANCE
        active[1, i] = t <= lower + _ACTIVE_TOLERANCE
