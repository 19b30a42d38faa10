"""The 1 kHz composition: the QP of one cycle from the built-in laws, and the torque after the
solve, each in one compiled call.

:func:`assemble` calls, in order, the tool terms (:func:`qpwipe.robot.dynamics.frame_terms`),
the four built-in tasks' laws (tracking, force, posture, regularisation) and the sum of their
rows into ``H`` and ``g`` (:func:`~qpwipe.control.tasks.task.accumulate_rows`), the joint
acceleration bounds, the bounds of ``f_n``, the friction feedforward, the torque rows
``C x + d`` and the torque bounds. :func:`finish` calls the post-solve torque and computes the
built-in tasks' residuals. Each of those laws is defined once, next to its class; the classes'
Python methods call the same functions. Tasks and limits added to a controller run after
:func:`assemble` (:func:`add_objective` adds a task's rows): inside the fused step when their
laws are compiled (:mod:`qpwipe.control.qp.fused_step`), else through
:func:`qpwipe.control.added.assemble_added`.

The controller's built-in parts live in one buffer laid out by :data:`PARTS` (each part's own
layout is declared in its module), so that a call takes them in one argument: every array
argument costs numba's dispatcher about 0.1 µs. With the active-set solver, the assembly, the
solve and :func:`finish` run in one compiled call (:mod:`qpwipe.control.qp.fused_step`); with
another solver, :func:`assemble` and :func:`finish` are the two compiled calls around it.
"""

from __future__ import annotations

import numpy as np

from qpwipe._compiled import B2, F1, IR1, R1, R2, Layout, void
from qpwipe.control._jit import compiled
from qpwipe.control.friction import FRICTION, friction_feedforward
from qpwipe.control.limits.joints import JOINT_BOUNDS, joint_acceleration_bounds
from qpwipe.control.limits.torque import TORQUE_BOUNDS, torque_bounds
from qpwipe.control.parameters import offsets
from qpwipe.control.reference import POSE_REFERENCE
from qpwipe.control.tasks.force import FORCE, FORCE_ROWS, force_rows, force_variable_bounds
from qpwipe.control.tasks.posture import POSTURE, POSTURE_ROWS, posture_rows
from qpwipe.control.tasks.regularization import (
    REGULARIZATION,
    REGULARIZATION_ROWS,
    regularization_rows,
)
from qpwipe.control.tasks.task import N_DDQ, N_VARIABLES, Task, accumulate_rows, rows_residual
from qpwipe.control.tasks.tracking import TRACKING, TRACKING_ROWS, tracking_rows
from qpwipe.control.torque_map import COMMAND, solution_torque, torque_rows
from qpwipe.robot.dynamics import TERMS, frame_terms_from_addresses

N, NX = N_DDQ, N_VARIABLES
RESULTS_NAMES = (
    "tracking", "force", "posture", "regularization", "force_error_n", "commanded_force_n",
)
"""What :func:`finish` writes to the core's ``results``: the four built-in tasks' residuals
(:func:`~qpwipe.control.tasks.task.rows_residual`), the force error [N] (0 out of contact) and
the QP's normal force f_n [N]."""
CORE = Layout(("dt", ()), ("torque_offset", (N,)), ("results", (len(RESULTS_NAMES),)))
"""The composition's own slots: the period [s], ``d`` of ``tau = C x + d`` [N m], the results."""
PARTS = Layout(
    ("core", (CORE.size,)),
    ("tracking", (TRACKING.size + Task.rows_size(TRACKING_ROWS),)),
    ("force", (FORCE.size + Task.rows_size(FORCE_ROWS),)),
    ("posture", (POSTURE.size + Task.rows_size(POSTURE_ROWS),)),
    ("regularization", (REGULARIZATION.size + Task.rows_size(REGULARIZATION_ROWS),)),
    ("joint_bounds", (JOINT_BOUNDS.size,)),
    ("torque_bounds", (TORQUE_BOUNDS.size,)),
    ("friction", (FRICTION.size,)),
)
"""The controller's buffer of built-in parts, in this order (each part's layout, then a task's
rows ``A``, ``b``, ``w``)."""
PROBLEM_FIXED = NX * NX + 3 * NX
"""Slots of a :class:`~qpwipe.control.solver.QPProblem` buffer besides its inequality rows
(``H``, ``g``, ``lb``, ``ub``); each row adds ``NX + 2`` (``C``, ``l``, ``u``)."""

_O = offsets(PARTS)
_K = offsets(CORE)
_T = offsets(TRACKING)
_F = offsets(FORCE)
_R = offsets(POSE_REFERENCE)
_W = offsets(FRICTION)
_TORQUE = offsets(TORQUE_BOUNDS)
_JOINTS = offsets(JOINT_BOUNDS)
_G = TERMS.offsets["g"]
_PARTS_SIZE, _TERMS_SIZE, _COMMAND_SIZE = PARTS.size, TERMS.size, COMMAND.size
_TRACKING_SIZE, _FORCE_SIZE, _POSTURE_SIZE, _REGULARIZATION_SIZE = (
    TRACKING.size, FORCE.size, POSTURE.size, REGULARIZATION.size
)
_JOINT_BOUNDS_SIZE, _TORQUE_BOUNDS_SIZE, _FRICTION_SIZE = (
    JOINT_BOUNDS.size, TORQUE_BOUNDS.size, FRICTION.size
)
_RESULTS_SIZE = len(RESULTS_NAMES)
# where each task's rows start in its part, and how many it has
_ROWS = (
    (_O.tracking + TRACKING.size, TRACKING_ROWS),
    (_O.force + FORCE.size, FORCE_ROWS),
    (_O.posture + POSTURE.size, POSTURE_ROWS),
    (_O.regularization + REGULARIZATION.size, REGULARIZATION_ROWS),
)
(_TR_A, _TR_M), (_FO_A, _FO_M), (_PO_A, _PO_M), (_RE_A, _RE_M) = _ROWS


@compiled(void(F1, R2, R1, R1))
def add_objective(
    problem: np.ndarray, A: np.ndarray, b: np.ndarray, w: np.ndarray
) -> None:  # pragma: no cover - compiled
    """Add a task's rows (``A`` (m, 8), ``b``, ``w`` (m,)) to the cost of ``problem`` (a
    :class:`~qpwipe.control.solver.QPProblem` buffer): ``H += A^T W A``, ``g -= A^T W b``."""
    n_in = (problem.shape[0] - PROBLEM_FIXED) // (NX + 2)
    H = problem[0:NX * NX].reshape((NX, NX))
    g = problem[NX * NX:NX * NX + NX]
    if problem.shape[0] != PROBLEM_FIXED + n_in * (NX + 2) or A.shape[1] != NX:
        raise ValueError("add_objective needs a QPProblem buffer of 8 variables and A (m, 8)")
    accumulate_rows(H, g, A, b, w)
    for i in range(NX):
        for j in range(i + 1, NX):
            H[j, i] = H[i, j]


@compiled(void(R1, R1, R1, IR1, F1, F1, F1))
def assemble(
    q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray, pinocchio: np.ndarray,
    terms: np.ndarray, parts: np.ndarray, problem: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One cycle's tool terms and QP ``(H, g, C, l, u, lb, ub)`` from the built-in laws.

    ``q`` [rad], ``dq`` [rad/s] and ``f_ext`` [N, N m] are the checked state, ``pinocchio``
    the addresses of Pinocchio's data after ``computeAllTerms(q, dq)``
    (:attr:`~qpwipe.robot.dynamics.DynamicsTerms.pinocchio_addresses`). The tool terms go to
    ``terms`` (TERMS), the QP to ``problem`` (a QPProblem buffer: its first seven inequality
    rows are the torque rows); ``parts`` (:data:`PARTS`) holds every built-in part's
    parameters and state, which the laws advance one period.
    """
    n_in = (problem.shape[0] - PROBLEM_FIXED) // (NX + 2)
    if (q.shape[0] != N or dq.shape[0] != N or f_ext.shape[0] != 6 or pinocchio.shape[0] != 8
            or terms.shape[0] != _TERMS_SIZE or parts.shape[0] != _PARTS_SIZE
            or n_in < N or problem.shape[0] != PROBLEM_FIXED + n_in * (NX + 2)):
        raise ValueError("assemble needs q, dq (7,), f_ext (6,), the 8 Pinocchio addresses, the "
                         "TERMS and PARTS buffers and a QPProblem buffer of 8 variables and >= 7 "
                         "rows")
    frame_terms_from_addresses(pinocchio, dq, terms)
    H = problem[0:NX * NX].reshape((NX, NX))
    g = problem[NX * NX:NX * NX + NX]
    start = NX * NX + NX
    C = problem[start:start + n_in * NX].reshape((n_in, NX))
    start += n_in * NX
    l = problem[start:start + n_in]  # noqa: E741 - the usual name of the lower bound of C x
    u = problem[start + n_in:start + 2 * n_in]
    lb = problem[start + 2 * n_in:start + 2 * n_in + NX]
    ub = problem[start + 2 * n_in + NX:start + 2 * n_in + 2 * NX]
    dt = parts[_O.core + _K.dt]
    tracking = parts[_O.tracking:_O.tracking + _TRACKING_SIZE]
    force = parts[_O.force:_O.force + _FORCE_SIZE]
    # the tasks' rows, then the cost they make
    A_t = parts[_TR_A:_TR_A + _TR_M * NX].reshape((_TR_M, NX))
    b_t = parts[_TR_A + _TR_M * NX:_TR_A + _TR_M * (NX + 1)]
    w_t = parts[_TR_A + _TR_M * (NX + 1):_TR_A + _TR_M * (NX + 2)]
    A_f = parts[_FO_A:_FO_A + _FO_M * NX].reshape((_FO_M, NX))
    b_f = parts[_FO_A + _FO_M * NX:_FO_A + _FO_M * (NX + 1)]
    w_f = parts[_FO_A + _FO_M * (NX + 1):_FO_A + _FO_M * (NX + 2)]
    A_p = parts[_PO_A:_PO_A + _PO_M * NX].reshape((_PO_M, NX))
    b_p = parts[_PO_A + _PO_M * NX:_PO_A + _PO_M * (NX + 1)]
    w_p = parts[_PO_A + _PO_M * (NX + 1):_PO_A + _PO_M * (NX + 2)]
    A_r = parts[_RE_A:_RE_A + _RE_M * NX].reshape((_RE_M, NX))
    b_r = parts[_RE_A + _RE_M * NX:_RE_A + _RE_M * (NX + 1)]
    w_r = parts[_RE_A + _RE_M * (NX + 1):_RE_A + _RE_M * (NX + 2)]
    tracking_rows(tracking, terms, q, dq, f_ext, dt, A_t, b_t, w_t)
    force_rows(force, terms, q, dq, f_ext, dt, A_f, b_f, w_f)
    posture_rows(parts[_O.posture:_O.posture + _POSTURE_SIZE], terms, q, dq, f_ext, dt, A_p,
                 b_p, w_p)
    regularization_rows(parts[_O.regularization:_O.regularization + _REGULARIZATION_SIZE],
                        terms, q, dq, f_ext, dt, A_r, b_r, w_r)
    for i in range(NX):
        g[i] = 0.0
        for j in range(NX):
            H[i, j] = 0.0
    accumulate_rows(H, g, A_t, b_t, w_t)
    accumulate_rows(H, g, A_f, b_f, w_f)
    accumulate_rows(H, g, A_p, b_p, w_p)
    accumulate_rows(H, g, A_r, b_r, w_r)
    for i in range(NX):
        for j in range(i + 1, NX):
            H[j, i] = H[i, j]
    # the bounds on x: joint accelerations, then f_n
    joints = parts[_O.joint_bounds:_O.joint_bounds + _JOINT_BOUNDS_SIZE]
    joint_acceleration_bounds(joints, q, dq)
    for j in range(N):
        lb[j] = joints[_JOINTS.lower + j]
        ub[j] = joints[_JOINTS.upper + j]
    lb[N], ub[N] = force_variable_bounds(force)
    # the torque rows, with the friction fed forward, within the torque bounds
    normal = force[_F.normal:_F.normal + 3]
    velocity = tracking[_T.reference + _R.spatial_velocity:_T.reference + _R.spatial_velocity + 3]
    friction = parts[_O.friction:_O.friction + _FRICTION_SIZE]
    friction_feedforward(friction, f_ext, normal, velocity, force[_F.active] != 0.0)
    d = parts[_O.core + _K.torque_offset:_O.core + _K.torque_offset + N]
    torque_rows(terms, normal, friction[_W.force:_W.force + 3], C, d)
    bounds = parts[_O.torque_bounds:_O.torque_bounds + _TORQUE_BOUNDS_SIZE]
    torque_bounds(bounds, terms[_G:_G + N])
    for i in range(N):
        l[i] = bounds[_TORQUE.lower + i] - d[i]
        u[i] = bounds[_TORQUE.upper + i] - d[i]


@compiled(void(R1, F1, R1, R1, F1, B2))
def finish(
    x: np.ndarray, parts: np.ndarray, problem: np.ndarray, terms: np.ndarray,
    command: np.ndarray, active: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """After a successful solve ``x``: the torque into ``command`` (:data:`COMMAND`) and the
    rate limit's memory (:func:`~qpwipe.control.torque_map.solution_torque`), the active-bound
    flags into ``active`` (rows: torque upper, torque lower, acceleration upper, acceleration
    lower) and the core's ``results`` (:data:`RESULTS_NAMES`)."""
    n_in = (problem.shape[0] - PROBLEM_FIXED) // (NX + 2)
    if (x.shape[0] != NX or parts.shape[0] != _PARTS_SIZE or terms.shape[0] != _TERMS_SIZE
            or command.shape[0] != _COMMAND_SIZE or active.shape[0] != 4
            or active.shape[1] != N or n_in < N
            or problem.shape[0] != PROBLEM_FIXED + n_in * (NX + 2)):
        raise ValueError("finish needs x (8,), active (4, 7), the PARTS, TERMS and COMMAND "
                         "buffers and a QPProblem buffer of 8 variables and >= 7 rows")
    start = NX * NX + NX
    C = problem[start:start + n_in * NX].reshape((n_in, NX))
    start += n_in * NX + 2 * n_in
    lb = problem[start:start + NX]
    ub = problem[start + NX:start + 2 * NX]
    d = parts[_O.core + _K.torque_offset:_O.core + _K.torque_offset + N]
    solution_torque(x, C, d, terms[_G:_G + N],
                    parts[_O.torque_bounds:_O.torque_bounds + _TORQUE_BOUNDS_SIZE], command,
                    active)
    for i in range(N):
        active[2, i] = x[i] >= ub[i] - 1e-6
        active[3, i] = x[i] <= lb[i] + 1e-6
    results = parts[_O.core + _K.results:_O.core + _K.results + _RESULTS_SIZE]
    for k in range(4):
        start, m = _ROWS[k]
        A = parts[start:start + m * NX].reshape((m, NX))
        b = parts[start + m * NX:start + m * (NX + 1)]
        w = parts[start + m * (NX + 1):start + m * (NX + 2)]
        results[k] = rows_residual(A, b, w, x)
    in_contact = parts[_O.force + _F.active] != 0.0
    results[4] = parts[_O.force + _F.error] if in_contact else 0.0
    results[5] = x[N]

