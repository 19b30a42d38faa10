"""The compiled 1 kHz path: each step's arithmetic in a few numba calls.

:meth:`qpwipe.control.controller.Controller.step` used to assemble its QP with about a hundred small
numpy calls; each costs 0.5-1 µs of interpreter and dispatch overhead on these machines, for a
few nanoseconds of arithmetic on 7-vectors. The functions here do the same arithmetic:

* :func:`assemble`: the tool terms as :func:`qpwipe.robot.dynamics.frame_terms`, then the
  whole QP, as
  ``CartesianTrackingTask.fill_rows``, ``NormalForceTask.update_reference`` and
  ``fill_normal_row``, ``PostureTask.fill_target``, ``JointAccelerationBounds.update``,
  ``TorqueBounds.update`` and the controller's wrench filter and friction feedforward
  compute it;
* :func:`finish`: the torque, the command and the diagnostics after a solve;
* :func:`copy_finite`: the solution's check;
* :func:`copy_reference`, :func:`hold_reference`: a pose reference into the tracking task;
* :func:`scatter`: a prepared contact switch.

The Python classes stay the reference: ``Controller.build_problem_generic`` assembles the same
QP through them, and the tests check that both agree to rounding on every cycle of a run.

Every function takes only preallocated arrays (packed in a few buffers, see
:class:`qpwipe._compiled.Layout`)
and scalars, and allocates nothing. The tasks' and the controller's parameters live in one of
these buffers (:data:`PARAMS`): their float attributes are packed scalars
(:mod:`qpwipe.control._packed`), so a step passes no parameter one by one. The signatures are
explicit (:mod:`qpwipe._compiled`).

Frames and units are those of the Python classes: base frame, m, s, N, rad.
"""

from __future__ import annotations

import math

import numpy as np

from qpwipe._compiled import B2, F1, F2, IR1, R1, R2, B, Layout, compiled, void
from qpwipe.robot.dynamics import PINOCCHIO_TYPES, TERMS, N, frame_terms_inline, terms_views
from qpwipe.robot.rotations import log3_into

NX = N + 1
"""QP variables: ``ddq`` and the normal force."""

PROBLEM = Layout(
    ("H", (NX, NX)), ("g", (NX,)), ("C", (N, NX)), ("l", (N,)), ("u", (N,)), ("lb", (NX,)),
    ("ub", (NX,)),
)
"""The controller's :class:`~qpwipe.control.solver.QPProblem` (8 variables, 7 torque rows)."""
RESULTS_NAMES = (
    "tracking", "force", "posture", "regularization", "force_error_n", "commanded_force_n",
)
"""What :func:`finish` reports in WORK's ``results``: the four built-in tasks' residuals
``||A x - b||`` (task weight taken out), the force error [N] (0 out of contact) and the QP's
normal force f_n [N]."""
RESULTS_SIZE = len(RESULTS_NAMES)
WORK = Layout(
    ("A7", (N, N)), ("b7", (N,)), ("nJ", (N,)), ("d", (N,)), ("a_des", (6,)),
    ("R_err", (3, 3)), ("wrench", (6,)), ("friction_force", (3,)),
    ("results", (RESULTS_SIZE,)), ("acc_lo", (N,)), ("acc_up", (N,)), ("tau_lo", (N,)),
    ("tau_up", (N,)),
)
"""The controller's own per-cycle arrays (fused rows, offsets, filter state, bounds)."""
LIMITS = Layout(
    ("limit14", (2 * N,)), ("dq_max14", (2 * N,)), ("two_a14", (2 * N,)), ("tau_max", (N,)),
    ("max_step", (N,)),
)
"""The constants of the joint-acceleration and torque bounds (both sides of the former)."""
COMMAND = Layout(("tau_total", (N,)), ("gravity", (N,)), ("tau_without_gravity", (N,)))
"""A :class:`~qpwipe.robot.state.TorqueCommand`'s arrays."""

# The packed scalars (qpwipe.control._packed) of the built-in tasks and of the controller, in buffer
# order; the task classes declare these names, the kernels below read them by index.
TASK_SCALARS = ("weight",)
TRACKING_SCALARS = (
    *TASK_SCALARS, "kp_pos", "kd_pos", "kp_rot", "kd_rot", "ki_pos", "integral_limit_m_s",
)
FORCE_SCALARS = (
    *TASK_SCALARS, "kp_force", "ki_force", "integral_limit_n", "kd_normal", "normal_weight",
    "max_force_n", "admittance_m_s_per_n", "desired_force_n", "active", "measured_force_n",
    "reference_force_n", "_integral",
)
POSTURE_SCALARS = (*TASK_SCALARS, "kp", "kd")
CONTROLLER_SCALARS = (
    "dt", "_wrench_filtered", "_filter_alpha", "_friction_gain", "_friction_max_coefficient",
    "_sliding_speed_m_s",
)

PARAMS = Layout(
    ("tracking.scalars", (len(TRACKING_SCALARS),)), ("tracking.p_ref", (3,)),
    ("tracking._vel_ref", (6,)), ("tracking._acc_ref", (6,)), ("tracking.R_ref", (3, 3)),
    ("tracking.selection_rotation", (3, 3)), ("tracking._sqrt_w", (6, 1)),
    ("tracking._kp6", (6,)), ("tracking._kd6", (6,)), ("tracking._integral", (3,)),
    ("tracking._error", (6,)),
    ("force.scalars", (len(FORCE_SCALARS),)), ("force.normal", (3,)), ("force._error", (2,)),
    ("posture.scalars", (len(POSTURE_SCALARS),)), ("posture.q_ref", (N,)),
    ("posture.b", (N,)), ("posture._error", (N,)),
    ("regularization.scalars", (len(TASK_SCALARS),)),
    ("controller.scalars", (len(CONTROLLER_SCALARS),)), ("controller.tau_d_prev", (N,)),
    ("controller._limits_pack", (LIMITS.size,)),
    # read by the Python tasks only; packed so that a contact switch is one compiled scatter
    ("tracking.axis_weights", (6,)), ("tracking._selected", (3,)),
)
"""Everything the assembly reads of the tasks and the controller: each field
``"owner.attribute"`` is that attribute's storage (``scalars``: the owner's packed scalars)."""

_P_H, _P_G, _P_C, _P_L, _P_U, _P_LB, _P_UB = PROBLEM.offsets.values()
(_W_A7, _W_B7, _W_NJ, _W_D, _W_ADES, _W_RERR, _W_WRENCH, _W_FRIC, _W_RESULTS, _W_ACC_LO,
 _W_ACC_UP, _W_TAU_LO, _W_TAU_UP) = WORK.offsets.values()
_L_LIMIT, _L_DQMAX, _L_TWOA, _L_TAUMAX, _L_STEP = LIMITS.offsets.values()
_C_TOTAL, _C_GRAV, _C_NOG = COMMAND.offsets.values()
(_Q_TS, _Q_PREF, _Q_VREF, _Q_AREF, _Q_RREF, _Q_S, _Q_SQW, _Q_KP6, _Q_KD6, _Q_TINT, _Q_TERR,
 _Q_FS, _Q_NORMAL, _Q_FERR, _Q_PS, _Q_QREF, _Q_PB, _Q_PERR, _Q_RS, _Q_CS, _Q_TAUP,
 _Q_LIM, _Q_AXIS_W, _Q_SELECTED) = PARAMS.offsets.values()
_T_G = TERMS.offsets["g"]
_TERMS_SIZE, _PARAMS_SIZE, _PROBLEM_SIZE, _WORK_SIZE, _COMMAND_SIZE = (
    TERMS.size, PARAMS.size, PROBLEM.size, WORK.size, COMMAND.size
)
# scalar indices within the params buffer
_TS = {name: _Q_TS + i for i, name in enumerate(TRACKING_SCALARS)}
_FS = {name: _Q_FS + i for i, name in enumerate(FORCE_SCALARS)}
_PS = {name: _Q_PS + i for i, name in enumerate(POSTURE_SCALARS)}
_CS = {name: _Q_CS + i for i, name in enumerate(CONTROLLER_SCALARS)}
_I_TRACK_W, _I_KI_POS, _I_TRACK_ILIM = _TS["weight"], _TS["ki_pos"], _TS["integral_limit_m_s"]
(_I_FORCE_W, _I_KP_F, _I_KI_F, _I_F_ILIM, _I_KD_N, _I_N_W, _I_F_MAX, _I_ADM, _I_F_DES,
 _I_F_ACTIVE, _I_F_MEAS, _I_F_REF, _I_F_INT) = (_FS[name] for name in FORCE_SCALARS)
_I_POST_W, _I_POST_KP, _I_POST_KD = (_PS[name] for name in POSTURE_SCALARS)
_I_REG_W = _Q_RS
(_I_DT, _I_FILTERED, _I_ALPHA, _I_FRIC_GAIN, _I_FRIC_MU, _I_SLIDING) = (
    _CS[name] for name in CONTROLLER_SCALARS
)






@compiled(void(F1, IR1, R1))
def scatter(buffer: np.ndarray, indices: np.ndarray, values: np.ndarray) -> None:
    """``buffer[indices] = values`` in one compiled call (a prepared switch of several
    packed parameters at once; :class:`qpwipe.control.controller.ContactSwitch`)."""
    if indices.shape[0] != values.shape[0]:
        raise ValueError("scatter needs as many indices as values")
    n = buffer.shape[0]
    for k in range(indices.shape[0]):  # all checked before any is written
        if indices[k] < 0 or indices[k] >= n:
            raise IndexError("scatter: an index outside the buffer")
    for k in range(indices.shape[0]):
        buffer[indices[k]] = values[k]




@compiled(void(R1, R1, R1, *PINOCCHIO_TYPES, F1, F1, F1, F1))
def assemble(
    q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    M_upper: np.ndarray, nle: np.ndarray, grav_pin: np.ndarray, J_world: np.ndarray,
    oR_joint: np.ndarray, op_joint: np.ndarray, v_joint: np.ndarray, a_joint: np.ndarray,
    terms: np.ndarray, params: np.ndarray, problem: np.ndarray, work: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One cycle's model terms and QP ``(H, g, C, l, u, lb, ub)`` for the built-in tasks.

    ``q`` [rad], ``dq`` [rad/s] and ``f_ext`` [N, N m] are the checked state, the next eight
    arguments Pinocchio's data after ``computeAllTerms(q, dq)`` (as :func:`frame_terms`). The
    tool terms go to ``terms`` (TERMS), the QP to ``problem`` (PROBLEM), the fused rows and
    bounds to ``work`` (WORK). ``params`` (PARAMS) holds the tasks' and the controller's
    arrays and scalars; the integrators in it (tracking integral, force integral, wrench
    filter) advance one period, and the force task's measured and reference forces are
    written back to it.
    """
    if (q.shape[0] != N or dq.shape[0] != N or f_ext.shape[0] != 6
            or terms.shape[0] != _TERMS_SIZE or params.shape[0] != _PARAMS_SIZE
            or problem.shape[0] != _PROBLEM_SIZE or work.shape[0] != _WORK_SIZE):
        raise ValueError("assemble needs q, dq (7,), f_ext (6,) and the TERMS, PARAMS, "
                         "PROBLEM and WORK buffers")
    frame_terms_inline(M_upper, nle, grav_pin, J_world, oR_joint, op_joint, v_joint, a_joint, dq,
                 terms)
    M, h, grav, J, drift, twist, position, rotation = terms_views(terms)
    # the tasks' and the controller's storage
    p_ref = params[_Q_PREF:_Q_PREF + 3]
    vel_ref = params[_Q_VREF:_Q_VREF + 6]
    acc_ref = params[_Q_AREF:_Q_AREF + 6]
    R_ref = params[_Q_RREF:_Q_RREF + 9].reshape((3, 3))
    S = params[_Q_S:_Q_S + 9].reshape((3, 3))
    sqrt_w = params[_Q_SQW:_Q_SQW + 6]
    kp6 = params[_Q_KP6:_Q_KP6 + 6]
    kd6 = params[_Q_KD6:_Q_KD6 + 6]
    track_integral = params[_Q_TINT:_Q_TINT + 3]
    track_error = params[_Q_TERR:_Q_TERR + 6]
    normal = params[_Q_NORMAL:_Q_NORMAL + 3]
    force_error = params[_Q_FERR:_Q_FERR + 2]
    q_ref = params[_Q_QREF:_Q_QREF + N]
    posture_b = params[_Q_PB:_Q_PB + N]
    posture_error = params[_Q_PERR:_Q_PERR + N]
    tau_d_prev = params[_Q_TAUP:_Q_TAUP + N]
    limit14 = params[_Q_LIM + _L_LIMIT:_Q_LIM + _L_LIMIT + 2 * N]
    dq_max14 = params[_Q_LIM + _L_DQMAX:_Q_LIM + _L_DQMAX + 2 * N]
    two_a14 = params[_Q_LIM + _L_TWOA:_Q_LIM + _L_TWOA + 2 * N]
    tau_max = params[_Q_LIM + _L_TAUMAX:_Q_LIM + _L_TAUMAX + N]
    max_step = params[_Q_LIM + _L_STEP:_Q_LIM + _L_STEP + N]
    tracking_weight = params[_I_TRACK_W]
    ki_pos = params[_I_KI_POS]
    integral_limit_m_s = params[_I_TRACK_ILIM]
    force_active = params[_I_F_ACTIVE] != 0.0
    force_weight = params[_I_FORCE_W]
    desired_force_n = params[_I_F_DES]
    kp_force = params[_I_KP_F]
    ki_force = params[_I_KI_F]
    force_integral = params[_I_F_INT]
    force_integral_limit_n = params[_I_F_ILIM]
    max_force_n = params[_I_F_MAX]
    kd_normal = params[_I_KD_N]
    admittance = params[_I_ADM]
    normal_weight = params[_I_N_W]
    posture_weight = params[_I_POST_W]
    posture_kp = params[_I_POST_KP]
    posture_kd = params[_I_POST_KD]
    regularization_weight = params[_I_REG_W]
    dt = params[_I_DT]
    wrench_filtered = params[_I_FILTERED] != 0.0
    filter_alpha = params[_I_ALPHA]
    friction_gain = params[_I_FRIC_GAIN]
    friction_max_coefficient = params[_I_FRIC_MU]
    sliding_speed_m_s = params[_I_SLIDING]
    H = problem[_P_H:_P_H + NX * NX].reshape((NX, NX))
    g = problem[_P_G:_P_G + NX]
    C = problem[_P_C:_P_C + N * NX].reshape((N, NX))
    lo = problem[_P_L:_P_L + N]
    up = problem[_P_U:_P_U + N]
    lb = problem[_P_LB:_P_LB + NX]
    ub = problem[_P_UB:_P_UB + NX]
    A7 = work[_W_A7:_W_A7 + N * N].reshape((N, N))
    b7 = work[_W_B7:_W_B7 + N]
    nJ = work[_W_NJ:_W_NJ + N]
    d = work[_W_D:_W_D + N]
    a_des = work[_W_ADES:_W_ADES + 6]
    R_err = work[_W_RERR:_W_RERR + 9].reshape((3, 3))
    wrench = work[_W_WRENCH:_W_WRENCH + 6]
    friction_force = work[_W_FRIC:_W_FRIC + 3]
    acc_lo = work[_W_ACC_LO:_W_ACC_LO + N]
    acc_up = work[_W_ACC_UP:_W_ACC_UP + N]
    tau_lo = work[_W_TAU_LO:_W_TAU_LO + N]
    tau_up = work[_W_TAU_UP:_W_TAU_UP + N]
    n = N
    # ---- tracking: a_des = a_ref + kp e + kd (v_ref - v) - dJ dq, base frame
    for i in range(3):
        track_error[i] = p_ref[i] - position[i]
    # orientation error log3(R_ref R^T)
    for i in range(3):
        for j in range(3):
            R_err[i, j] = (R_ref[i, 0] * rotation[j, 0] + R_ref[i, 1] * rotation[j, 1]
                           + R_ref[i, 2] * rotation[j, 2])
    log3_into(R_err, track_error, 3)
    for i in range(6):
        a_des[i] = (acc_ref[i] + kp6[i] * track_error[i] + kd6[i] * (vel_ref[i] - twist[i])
                    - drift[i])
    if ki_pos > 0.0:
        # integral in the selection frame, on the selected (weight > 0) linear axes only
        for i in range(3):
            if sqrt_w[i] > 0.0:
                e_i = S[0, i] * track_error[0] + S[1, i] * track_error[1] + S[2, i] * track_error[2]
                v = track_integral[i] + ki_pos * dt * e_i
                track_integral[i] = min(max(v, -integral_limit_m_s), integral_limit_m_s)
            else:
                track_integral[i] = min(max(track_integral[i], -integral_limit_m_s),
                                        integral_limit_m_s)
        for i in range(3):
            a_des[i] += (S[i, 0] * track_integral[0] + S[i, 1] * track_integral[1]
                         + S[i, 2] * track_integral[2])
    root_t = math.sqrt(tracking_weight)
    for i in range(3):
        w_i = sqrt_w[i] * root_t
        for k in range(n):
            A7[i, k] = w_i * (S[0, i] * J[0, k] + S[1, i] * J[1, k] + S[2, i] * J[2, k])
        b7[i] = w_i * (S[0, i] * a_des[0] + S[1, i] * a_des[1] + S[2, i] * a_des[2])
    for i in range(3, 6):
        w_i = sqrt_w[i] * root_t
        for k in range(n):
            A7[i, k] = w_i * J[i, k]
        b7[i] = w_i * a_des[i]

    # ---- force: PI on the pressing force, and the damped normal-motion row
    n0, n1, n2 = normal[0], normal[1], normal[2]
    measured = -(n0 * f_ext[0] + n1 * f_ext[1] + n2 * f_ext[2])
    e_f = desired_force_n - measured
    force_error[0] = e_f
    force_error[1] = n0 * twist[0] + n1 * twist[1] + n2 * twist[2]
    for k in range(n):
        nJ[k] = n0 * J[0, k] + n1 * J[1, k] + n2 * J[2, k]
    f_ref = 0.0
    if force_active:
        f_unsat = desired_force_n + kp_force * e_f + force_integral
        saturated_high = f_unsat >= max_force_n and e_f > 0.0
        saturated_low = f_unsat <= 0.0 and e_f < 0.0
        if not (saturated_high or saturated_low):
            force_integral += ki_force * dt * e_f
            force_integral = min(max(force_integral, -force_integral_limit_n),
                                 force_integral_limit_n)
        f_ref = desired_force_n + kp_force * e_f + force_integral
        f_ref = min(max(f_ref, 0.0), max_force_n)
        drift_n = n0 * drift[0] + n1 * drift[1] + n2 * drift[2]
        v_cmd = -admittance * e_f
        target = kd_normal * (v_cmd - force_error[1]) - drift_n
        scale = math.sqrt(normal_weight)
        for k in range(n):
            A7[6, k] = scale * nJ[k]
        b7[6] = scale * target
        params[_I_F_INT] = force_integral
    else:
        for k in range(n):
            A7[6, k] = 0.0
        b7[6] = 0.0
    params[_I_F_REF] = f_ref
    params[_I_F_MEAS] = measured

    # ---- posture target b = kp (q_ref - q) - kd dq
    for k in range(n):
        posture_error[k] = q_ref[k] - q[k]
        posture_b[k] = posture_error[k] * posture_kp - dq[k] * posture_kd

    # ---- cost: H = A7^T A7 + w_p I + w_r I (+ w_f on f_n), g = -(A7^T b7 + w_p b_post)
    w_f = force_weight if force_active else 0.0
    for i in range(n + 1):
        for j in range(n + 1):
            H[i, j] = 0.0
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for r in range(n):
                s += A7[r, i] * A7[r, j]
            H[i, j] = s
            H[j, i] = s
        H[i, i] += posture_weight + regularization_weight
        s = 0.0
        for r in range(n):
            s += A7[r, i] * b7[r]
        if posture_weight > 0.0:
            s += posture_weight * posture_b[i]
        g[i] = -s
    H[n, n] = regularization_weight + w_f
    g[n] = -w_f * f_ref

    # ---- joint-acceleration bounds (the viability bounds of JointAccelerationBounds)
    for i in range(2 * n):
        sign = 1.0 if i < n else -1.0
        j = i if i < n else i - n
        v = sign * dq[j]
        dist = limit14[i] - (sign * q[j] + v * dt)
        b = dq_max14[i]
        b = min(b, v + dist * (2.0 / dt))
        b = min(b, math.sqrt(two_a14[i] * max(dist, 0.0)))
        b = (b - v) / dt
        if i < n:
            acc_up[j] = b
        else:
            acc_lo[j] = -b
    for j in range(n):
        acc_lo[j] = min(acc_lo[j], acc_up[j])
        lb[j] = acc_lo[j]
        ub[j] = acc_up[j]
    lb[n] = 0.0
    ub[n] = max_force_n if force_active else 0.0

    # ---- torque rows: tau = M ddq - J_lin^T n f_n + d, d = h + J_lin^T f_fric
    for i in range(n):
        for k in range(n):
            C[i, k] = M[i, k]
        C[i, n] = -nJ[i]
        d[i] = h[i]
    # wrench filter (first order) feeding the friction feedforward
    if not wrench_filtered or filter_alpha >= 1.0:
        for i in range(6):
            wrench[i] = f_ext[i]
    else:
        for i in range(6):
            wrench[i] += filter_alpha * (f_ext[i] - wrench[i])
    params[_I_FILTERED] = 1.0
    friction_force[0] = 0.0
    friction_force[1] = 0.0
    friction_force[2] = 0.0
    if force_active and friction_gain > 0.0:
        # mu_hat f_meas along u: the coefficient from the filtered wrench, the scale from the
        # latest pressing force (Controller._friction_feedforward says why)
        v0, v1, v2 = vel_ref[0], vel_ref[1], vel_ref[2]
        v_n = n0 * v0 + n1 * v1 + n2 * v2
        u0, u1, u2 = v0 - v_n * n0, v1 - v_n * n1, v2 - v_n * n2
        speed = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if speed >= sliding_speed_m_s:
            u0, u1, u2 = u0 / speed, u1 / speed, u2 / speed
            w0, w1, w2 = wrench[0], wrench[1], wrench[2]
            along = u0 * w0 + u1 * w1 + u2 * w2
            pressing = -(n0 * w0 + n1 * w1 + n2 * w2)
            if along > 0.0 and pressing > 0.0 and measured > 0.0:
                coefficient = min(along / pressing, friction_max_coefficient)
                magnitude = friction_gain * coefficient * measured
                friction_force[0] = magnitude * u0
                friction_force[1] = magnitude * u1
                friction_force[2] = magnitude * u2
                for k in range(n):
                    d[k] += (friction_force[0] * J[0, k] + friction_force[1] * J[1, k]
                             + friction_force[2] * J[2, k])
    # torque box with the rate limit on the torque without gravity (TorqueBounds)
    for k in range(n):
        centre = grav[k] + tau_d_prev[k]
        t_lo = max(centre - max_step[k], grav[k] - tau_max[k], -tau_max[k])
        t_up = min(centre + max_step[k], grav[k] + tau_max[k], tau_max[k])
        t_lo = min(t_lo, t_up)
        tau_lo[k] = t_lo
        tau_up[k] = t_up
        lo[k] = t_lo - d[k]
        up[k] = t_up - d[k]


@compiled(void(R1, F1, R1, F1, R1, F1, B2))
def finish(
    x: np.ndarray, params: np.ndarray, problem: np.ndarray, work: np.ndarray,
    terms: np.ndarray, command: np.ndarray, active: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """After a successful solve: the torque ``tau = C x + d`` clipped to its bounds [N m] into
    ``command`` (COMMAND) and the controller's ``tau_d_prev`` (in ``params``), the residuals
    and forces into ``work``'s ``results`` (``RESULTS_NAMES``), and the active-bound flags into
    ``active`` (rows: torque upper, torque lower, acceleration upper, acceleration lower)."""
    if (x.shape[0] != NX or params.shape[0] != _PARAMS_SIZE or problem.shape[0] != _PROBLEM_SIZE
            or work.shape[0] != _WORK_SIZE or terms.shape[0] != _TERMS_SIZE
            or command.shape[0] != _COMMAND_SIZE or active.shape[0] != 4
            or active.shape[1] != N):
        raise ValueError("finish needs x (8,), active (4, 7) and the PARAMS, PROBLEM, WORK, "
                         "TERMS and COMMAND buffers")
    C = problem[_P_C:_P_C + N * NX].reshape((N, NX))
    lb = problem[_P_LB:_P_LB + NX]
    ub = problem[_P_UB:_P_UB + NX]
    d = work[_W_D:_W_D + N]
    A7 = work[_W_A7:_W_A7 + N * N].reshape((N, N))
    b7 = work[_W_B7:_W_B7 + N]
    results = work[_W_RESULTS:_W_RESULTS + RESULTS_SIZE]
    tau_lo = work[_W_TAU_LO:_W_TAU_LO + N]
    tau_up = work[_W_TAU_UP:_W_TAU_UP + N]
    grav = terms[_T_G:_T_G + N]
    tau_total = command[_C_TOTAL:_C_TOTAL + N]
    gravity = command[_C_GRAV:_C_GRAV + N]
    tau_without_gravity = command[_C_NOG:_C_NOG + N]
    tau_d_prev = params[_Q_TAUP:_Q_TAUP + N]
    posture_b = params[_Q_PB:_Q_PB + N]
    tracking_weight = params[_I_TRACK_W]
    force_active = params[_I_F_ACTIVE] != 0.0
    force_weight = params[_I_FORCE_W]
    reference_force_n = params[_I_F_REF]
    n = N
    tol = 1e-6
    for i in range(n):
        t = d[i]
        for k in range(n + 1):
            t += C[i, k] * x[k]
        # the solver meets the bounds to its tolerance; clipping makes them exact
        t = max(min(t, tau_up[i]), tau_lo[i])
        tau_total[i] = t
        gravity[i] = grav[i]
        tau_without_gravity[i] = t - grav[i]
        tau_d_prev[i] = t - grav[i]
        active[0, i] = t >= tau_up[i] - tol
        active[1, i] = t <= tau_lo[i] + tol
        active[2, i] = x[i] >= ub[i] - tol
        active[3, i] = x[i] <= lb[i] + tol
    # residuals ||A x - b|| of each task, the task weight taken out
    track = 0.0
    r6 = 0.0
    for r in range(n):
        s = -b7[r]
        for k in range(n):
            s += A7[r, k] * x[k]
        if r < 6:
            track += s * s
        else:
            r6 = s
    results[0] = math.sqrt(track / tracking_weight) if tracking_weight > 0.0 else 0.0
    if force_active and force_weight > 0.0:
        results[1] = math.hypot(x[n] - reference_force_n, r6 / math.sqrt(force_weight))
    else:
        results[1] = 0.0
    post = 0.0
    reg = x[n] * x[n]
    for k in range(n):
        e = x[k] - posture_b[k]
        post += e * e
        reg += x[k] * x[k]
    results[2] = math.sqrt(post)
    results[3] = math.sqrt(reg)
    results[4] = params[_Q_FERR] if force_active else 0.0
    results[5] = x[n]


@compiled(void(R1, R1, R1, R2, R1, R1, F1, F1, F1, F2))
def copy_reference(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, R: np.ndarray, w: np.ndarray,
    dw: np.ndarray, p_ref: np.ndarray, vel_ref: np.ndarray, acc_ref: np.ndarray,
    R_ref: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """A pose reference into a tracking task's arrays: ``vel_ref = [v; w]``,
    ``acc_ref = [a; dw]`` (base frame, m, m/s, m/s^2, rad/s, rad/s^2)."""
    if (p.shape[0] != 3 or v.shape[0] != 3 or a.shape[0] != 3 or w.shape[0] != 3
            or dw.shape[0] != 3 or R.shape[0] != 3 or R.shape[1] != 3):
        raise ValueError("the reference must be p, v, a, w, dw of shape (3,) and R (3, 3)")
    for i in range(3):
        p_ref[i] = p[i]
        vel_ref[i] = v[i]
        vel_ref[3 + i] = w[i]
        acc_ref[i] = a[i]
        acc_ref[3 + i] = dw[i]
        for j in range(3):
            R_ref[i, j] = R[i, j]


@compiled(void(R1, R2, F1, F1, F1, F2, F1, F1))
def hold_reference(
    point: np.ndarray, R: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray,
    R_out: np.ndarray, w: np.ndarray, dw: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """A pose reference at rest: ``p = point`` [m], ``R_out = R``, and ``v``, ``a``, ``w``,
    ``dw`` zero (base frame); one call where six numpy calls cost 3-20 µs each when their
    code has not run for seconds."""
    if (point.shape[0] != 3 or p.shape[0] != 3 or v.shape[0] != 3 or a.shape[0] != 3
            or w.shape[0] != 3 or dw.shape[0] != 3 or R.shape[0] != 3 or R.shape[1] != 3
            or R_out.shape[0] != 3 or R_out.shape[1] != 3):
        raise ValueError("hold_reference needs point, p, v, a, w, dw of shape (3,) and R, "
                         "R_out of shape (3, 3)")
    for i in range(3):
        p[i] = point[i]
        v[i] = 0.0
        a[i] = 0.0
        w[i] = 0.0
        dw[i] = 0.0
        for j in range(3):
            R_out[i, j] = R[i, j]


@compiled(B(R1, F1))
def copy_finite(source: np.ndarray, target: np.ndarray) -> bool:  # pragma: no cover
    """Copy ``source`` into ``target`` (same length); True when every element is finite."""
    if source.shape[0] != target.shape[0]:
        raise ValueError("copy_finite needs arrays of the same length")
    finite = True
    for i in range(source.shape[0]):
        value = source[i]
        target[i] = value
        finite = finite and math.isfinite(value)
    return finite


