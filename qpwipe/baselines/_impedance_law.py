"""The impedance baseline's cycle in one compiled call: :func:`impedance_cycle`.

It computes what :class:`~qpwipe.baselines.impedance.ImpedanceController` documents, from
Pinocchio's data after ``computeAllTerms(q, dq)``: the state check, the tool terms (as
:func:`qpwipe.robot.dynamics.frame_terms`), the law, the torque-rate saturation, the command
and the filters, writing only into two preallocated buffers (``terms``, TERMS, and ``law``,
:data:`LAW`). Nothing is allocated per call.

The null-space projector needs no pseudo-inverse. For a Jacobian ``J`` (6 x 7) of full row
rank, ``pinv(J^T) = (J J^T)^-1 J``, so

    (I - J^T pinv(J^T)) v = v - J^T y,   with   (J J^T) y = J v,

one 6 x 6 symmetric positive (semi)definite solve, done here by an LDL^T factorisation. Where
``J`` loses rank the same formula holds with ``y`` any solution of that consistent system
(two solutions differ by ``z`` with ``J J^T z = 0``, hence ``J^T z = 0``): a pivot below
:data:`PIVOT_FLOOR` times the largest diagonal entry marks a direction of the Jacobian's left
null space and its component of ``y`` is left at zero, like ``pinv``'s singular-value cutoff.

Quaternions are stored as Eigen stores them, ``(x, y, z, w)``; the conversions and the slerp
follow Eigen's (``Quaternion(R)``, ``inverse``, ``operator*``, ``slerp``), which is what
Pinocchio's ``Quaternion`` runs, so the law agrees with its numpy form to rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from qpwipe._compiled import F1, R1, F, I, Layout, compiled
from qpwipe.robot.dynamics import PINOCCHIO_TYPES, TERMS, N, frame_terms_inline, terms_views
from qpwipe.robot.state_check import STATE_OK, check_state

SCALARS = ("nullspace_stiffness", "filter_factor", "max_torque_step_nm", "initialised")
"""The law's scalars, in :data:`LAW`'s ``scalars`` (``initialised`` is 0.0 or 1.0: whether
the equilibrium has been set)."""
LAW = Layout(
    ("scalars", (len(SCALARS),)), ("q_lo", (N,)), ("q_hi", (N,)),
    ("q_nullspace", (N,)), ("tau_d_prev", (N,)),
    ("position_target", (3,)), ("rotation_target", (3, 3)),
    ("position_d", (3,)), ("quat_d", (4,)),
    ("stiffness_target", (6,)), ("stiffness", (6,)), ("damping", (6,)), ("error", (6,)),
    ("tau_total", (N,)), ("gravity", (N,)), ("tau_without_gravity", (N,)),
    ("JJt", (6, 6)), ("y", (6,)), ("v", (N,)),
)
"""The impedance controller's arrays: its scalars, the state check's joint bounds
``q_min - tol``, ``q_max + tol`` [rad], the null-space posture [rad], the last command without
gravity [N m], the target and filtered equilibrium (base frame, [m]; ``quat_d`` as
``(x, y, z, w)``), the target and filtered stiffness [N/m, N m/rad], the damping
[N s/m, N m s/rad], the last pose error, the :class:`~qpwipe.robot.state.TorqueCommand`'s three
arrays [N m], and the null-space solve's scratch."""
(_L_SC, _L_QLO, _L_QHI, _L_QNS, _L_PREV, _L_PT, _L_RT, _L_PD, _L_QD, _L_KT, _L_K, _L_D, _L_E,
 _L_TOT, _L_GRAV, _L_NOG, _L_JJT, _L_Y, _L_V) = LAW.offsets.values()
_I_KNS, _I_FILTER, _I_STEP, _I_INIT = (_L_SC + i for i in range(len(SCALARS)))
_LAW_SIZE, _TERMS_SIZE = LAW.size, TERMS.size

PIVOT_FLOOR = 1e-14
"""A pivot of ``J J^T``'s LDL^T factorisation at or below this fraction of its largest diagonal
entry counts as zero (the Jacobian has lost rank along that direction)."""
_EIGEN_SLERP_ONE = 1.0 - np.finfo(np.float64).eps


@njit(cache=True, nogil=True, inline="always")
def quat_from_rotation(R: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Eigen's ``Quaternion(R)`` of a rotation matrix into ``out`` as ``(x, y, z, w)``."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0.0:
        t = math.sqrt(t + 1.0)
        out[3] = 0.5 * t
        t = 0.5 / t
        out[0] = (R[2, 1] - R[1, 2]) * t
        out[1] = (R[0, 2] - R[2, 0]) * t
        out[2] = (R[1, 0] - R[0, 1]) * t
    else:
        i = 0
        if R[1, 1] > R[0, 0]:
            i = 1
        if R[2, 2] > R[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        t = math.sqrt(R[i, i] - R[j, j] - R[k, k] + 1.0)
        out[i] = 0.5 * t
        t = 0.5 / t
        out[3] = (R[k, j] - R[j, k]) * t
        out[j] = (R[j, i] + R[i, j]) * t
        out[k] = (R[k, i] + R[i, k]) * t


@njit(cache=True, nogil=True, inline="always")
def _factor_jjt(J: np.ndarray, JJt: np.ndarray) -> None:  # pragma: no cover - compiled
    """``J J^T = L D L^T`` into the lower triangle of ``JJt`` (``L`` below the diagonal, ``D``
    on it, 0 for a direction the Jacobian has lost)."""
    n = J.shape[1]
    largest = 0.0
    for r in range(6):
        for c in range(r + 1):
            s = 0.0
            for k in range(n):
                s += J[r, k] * J[c, k]
            JJt[r, c] = s
        largest = max(largest, JJt[r, r])
    floor = PIVOT_FLOOR * largest
    for c in range(6):
        d = JJt[c, c]
        for k in range(c):
            d -= JJt[c, k] * JJt[c, k] * JJt[k, k]
        if d <= floor:
            d = 0.0
        JJt[c, c] = d
        for r in range(c + 1, 6):
            s = JJt[r, c]
            for k in range(c):
                s -= JJt[r, k] * JJt[c, k] * JJt[k, k]
            JJt[r, c] = s / d if d > 0.0 else 0.0


@njit(cache=True, nogil=True, inline="always")
def _project_out(J: np.ndarray, JJt: np.ndarray, y: np.ndarray, x: np.ndarray,
                 out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out = x - J^T y`` with ``L D L^T y = J x`` (``JJt`` from :func:`_factor_jjt`)."""
    n = J.shape[1]
    for r in range(6):  # L z = J x
        s = 0.0
        for k in range(n):
            s += J[r, k] * x[k]
        for k in range(r):
            s -= JJt[r, k] * y[k]
        y[r] = s
    for r in range(6):  # D w = z
        y[r] = y[r] / JJt[r, r] if JJt[r, r] > 0.0 else 0.0
    for r in range(5, -1, -1):  # L^T y = w
        s = y[r]
        for k in range(r + 1, 6):
            s -= JJt[k, r] * y[k]
        y[r] = s
    for k in range(n):
        s = 0.0
        for r in range(6):
            s += J[r, k] * y[r]
        out[k] = x[k] - s


@njit(cache=True, nogil=True, inline="always")
def nullspace_torque(J: np.ndarray, v: np.ndarray, JJt: np.ndarray, y: np.ndarray,
                     out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out = (I - J^T pinv(J^T)) v`` as ``v - J^T y`` with ``(J J^T) y = J v`` (module
    docstring), then once more on the result: the solve's rounding error lies in the range
    of ``J^T``, which the second pass removes (one factorisation, two substitutions). ``JJt``
    and ``y`` are scratch; ``J`` is (6, n), ``v`` and ``out`` (n,), ``out`` not ``v``."""
    _factor_jjt(J, JJt)
    _project_out(J, JJt, y, v, out)
    _project_out(J, JJt, y, out, out)


@njit(cache=True, nogil=True, inline="always")
def slerp_into(quat: np.ndarray, t: float, other: np.ndarray) -> None:  # pragma: no cover
    """``quat = quat.slerp(t, other)`` as Eigen computes it (no renormalisation)."""
    d = quat[0] * other[0] + quat[1] * other[1] + quat[2] * other[2] + quat[3] * other[3]
    abs_d = abs(d)
    if abs_d >= _EIGEN_SLERP_ONE:
        scale0 = 1.0 - t
        scale1 = t
    else:
        theta = math.acos(abs_d)
        sin_theta = math.sin(theta)
        scale0 = math.sin((1.0 - t) * theta) / sin_theta
        scale1 = math.sin(t * theta) / sin_theta
    if d < 0.0:
        scale1 = -scale1
    for i in range(4):
        quat[i] = scale0 * quat[i] + scale1 * other[i]


@compiled(I(R1, R1, R1, F, *PINOCCHIO_TYPES, F1, F1))
def impedance_cycle(
    q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray, t: float,
    M_upper: np.ndarray, nle: np.ndarray, grav_pin: np.ndarray, J_world: np.ndarray,
    oR_joint: np.ndarray, op_joint: np.ndarray, v_joint: np.ndarray, a_joint: np.ndarray,
    terms: np.ndarray, law: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """One cycle of the franka_ros Cartesian impedance law.

    ``q`` [rad], ``dq`` [rad/s], ``f_ext`` [N, N m] and ``t`` [s] are the state; the next
    eight arguments are Pinocchio's data after ``computeAllTerms(q, dq)`` (as
    :func:`qpwipe.robot.dynamics.frame_terms`). Returns :func:`check_state`'s code; anything
    but ``STATE_OK`` leaves both buffers untouched. Otherwise, in this order (franka_ros'):
    the tool terms into ``terms``; on the first cycle the equilibrium and its target at the
    current pose; the pose error, the task, null-space and Coriolis torques, their sum moved at
    most ``max_torque_step_nm`` per joint from the last command; the command (``tau_total =
    tau_d + g``); then the stiffness, position and orientation filters, so that a target set
    before this cycle acts from the next one.
    """
    if terms.shape[0] != _TERMS_SIZE or law.shape[0] != _LAW_SIZE:
        raise ValueError("impedance_cycle needs the TERMS and LAW buffers")
    code = check_state(q, dq, f_ext, law[_L_QLO:_L_QLO + N], law[_L_QHI:_L_QHI + N], t)
    if code != STATE_OK:
        return code
    frame_terms_inline(M_upper, nle, grav_pin, J_world, oR_joint, op_joint, v_joint, a_joint, dq,
                       terms)
    _M, h, g, J, _drift, twist, position, rotation = terms_views(terms)
    q_ns = law[_L_QNS:_L_QNS + N]
    tau_d_prev = law[_L_PREV:_L_PREV + N]
    p_target = law[_L_PT:_L_PT + 3]
    R_target = law[_L_RT:_L_RT + 9].reshape((3, 3))
    p_d = law[_L_PD:_L_PD + 3]
    quat_d = law[_L_QD:_L_QD + 4]
    k_target = law[_L_KT:_L_KT + 6]
    stiffness = law[_L_K:_L_K + 6]
    damping = law[_L_D:_L_D + 6]
    e = law[_L_E:_L_E + 6]
    tau_total = law[_L_TOT:_L_TOT + N]
    gravity = law[_L_GRAV:_L_GRAV + N]
    tau_nog = law[_L_NOG:_L_NOG + N]
    JJt = law[_L_JJT:_L_JJT + 36].reshape((6, 6))
    y = law[_L_Y:_L_Y + 6]
    v = law[_L_V:_L_V + N]
    if law[_I_INIT] == 0.0:
        for i in range(3):
            p_target[i] = position[i]
            p_d[i] = position[i]
            for j in range(3):
                R_target[i, j] = rotation[i, j]
        quat_from_rotation(rotation, quat_d)
        law[_I_INIT] = 1.0
    # pose error: position, then franka_ros' orientation error -R vec(quat^-1 quat_d) with the
    # quaternions' sign aligned (the quaternions in y[0:4] as scratch)
    for i in range(3):
        e[i] = position[i] - p_d[i]
    quat = y
    quat_from_rotation(rotation, quat)
    if quat_d[0] * quat[0] + quat_d[1] * quat[1] + quat_d[2] * quat[2] + quat_d[3] * quat[3] < 0.0:
        for i in range(4):
            quat[i] = -quat[i]
    n2 = quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3]
    aw, ax, ay, az = quat[3] / n2, -quat[0] / n2, -quat[1] / n2, -quat[2] / n2
    bx, by, bz, bw = quat_d[0], quat_d[1], quat_d[2], quat_d[3]
    ex = aw * bx + ax * bw + ay * bz - az * by
    ey = aw * by + ay * bw + az * bx - ax * bz
    ez = aw * bz + az * bw + ax * by - ay * bx
    for i in range(3):
        e[3 + i] = -(rotation[i, 0] * ex + rotation[i, 1] * ey + rotation[i, 2] * ez)
    # the null-space posture torque's input, then its projection (tau_nog as the output)
    k_ns = law[_I_KNS]
    d_ns = 2.0 * math.sqrt(k_ns)
    for k in range(N):
        v[k] = k_ns * (q_ns[k] - q[k]) - d_ns * dq[k]
    nullspace_torque(J, v, JJt, y, tau_nog)
    # the task wrench -K e - D J dq in y, then tau_d = J^T wrench + tau_null + coriolis
    for r in range(6):
        y[r] = -stiffness[r] * e[r] - damping[r] * twist[r]
    step = law[_I_STEP]
    for k in range(N):
        s = 0.0
        for r in range(6):
            s += J[r, k] * y[r]
        tau_d = s + tau_nog[k] + (h[k] - g[k])
        change = tau_d - tau_d_prev[k]
        change = min(max(change, -step), step)
        tau_d = tau_d_prev[k] + change
        tau_d_prev[k] = tau_d
        tau_total[k] = tau_d + g[k]
        gravity[k] = g[k]
        tau_nog[k] = tau_total[k] - g[k]
    # franka_ros filters after computing the torque (the new targets act next cycle)
    a = law[_I_FILTER]
    for r in range(6):
        stiffness[r] += a * (k_target[r] - stiffness[r])
    for i in range(3):
        p_d[i] += a * (p_target[i] - p_d[i])
    quat_from_rotation(R_target, y)
    slerp_into(quat_d, a, y)
    return STATE_OK
