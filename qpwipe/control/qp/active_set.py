# ruff: noqa: E741 - l and u are the problem's names for the row bounds
"""A dual active-set QP solver (Goldfarb-Idnani) compiled with numba, for the controller's QP.

The problem class is small, dense and strictly convex:

    minimise    1/2 x^T H x + g^T x
    subject to  l <= C x <= u      (n_in two-sided rows)
                lb <= x <= ub      (a box on every variable)

with H symmetric positive definite (only its lower triangle is read). Infinite bounds are
allowed (a free side); ``l_i == u_i`` makes an equality.

The method is Goldfarb and Idnani's ("A numerically stable dual method for solving strictly
convex quadratic programs", Math. Programming 27, 1983). It factors ``H = L L^T`` once per
call and starts from a dual-feasible point: the unconstrained minimum ``x0 = -H^{-1} g``, or
the previous call's active set (below). Each iteration adds the most violated constraint,
stepping along the direction that keeps the active ones satisfied; a multiplier that would
turn negative first drops its constraint (a partial step), and a violated constraint whose
normal depends linearly on the active ones takes a dual step only. The cost never decreases,
which ends the method in finitely many steps. The active normals are kept through factors
updated when a constraint enters or leaves (:mod:`qpwipe.control.qp._factors`); the check,
the warm start and the iterations are :mod:`qpwipe.control.qp._active_set_steps`.

Warm start: the previous call's final active set (with its sides) is installed first, each
constraint skipped when its side is unbounded now or its normal depends on those installed;
its multipliers then follow from the equalities, and while any is negative the most negative
leaves. What remains is a dual-feasible start, so a wrong guess costs iterations, never the
solution. A call that fails starts the next one cold.

Outcomes (the returned status, an int): :data:`SOLVED`; :data:`MAX_ITERATIONS` (more than the
workspace's ``max_iter`` additions and removals; ``x_out`` holds the last iterate, which
satisfies the active constraints but not all); :data:`PRIMAL_INFEASIBLE` (a violated
constraint that no step can satisfy, or a lower bound above its upper bound by more than the
primal tolerance); :data:`NOT_CONVEX` (H not numerically positive definite); :data:`NOT_FINITE`
(NaN or inf in H, g or C, NaN in a bound, a lower bound at +inf or an upper one at -inf);
:data:`BAD_WORKSPACE` (the arrays' sizes do not match the workspace). ``x_out`` is written only
on :data:`SOLVED` and :data:`MAX_ITERATIONS`.

The workspace is one float64 array laid out by
:func:`qpwipe.control.qp.active_set_solver.make_workspace` (its slots and working arrays are
in :mod:`qpwipe.control.qp.active_set_layout`, and this module exports them); a call
allocates nothing. The last solve's multipliers are in it, in the convention
``H x + g + C^T y + z_box = 0`` (``y_i > 0`` on an active upper side, ``< 0`` on a lower
side).

Both entry points are compiled with :func:`qpwipe.control._jit.compiled`: the helpers they
inline live in other modules, and its cache key covers them.
"""

from __future__ import annotations

import numpy as np

from qpwipe._compiled import F1, R1, R2, I
from qpwipe.control._jit import compiled
from qpwipe.control.qp import _active_set_steps as steps
from qpwipe.control.qp import _factors as factors
from qpwipe.control.qp.active_set_layout import (
    BAD_WORKSPACE,
    DEPENDENCE_TOL_SLOT,
    HEADER_SIZE,
    ITERATIONS_SLOT,
    MAX_ITER_SLOT,
    MAX_ITERATIONS,
    N_ACTIVE_SLOT,
    N_IN_SLOT,
    N_SLOT,
    NOT_CONVEX,
    NOT_FINITE,
    OFFSETS_SLOT,
    PRIMAL_INFEASIBLE,
    PRIMAL_TOL_SLOT,
    SIZE_SLOT,
    SOLVED,
    STATUS_SLOT,
    WARM_START_SLOT,
    WORKING_ARRAYS,
)

__all__ = [
    "BAD_WORKSPACE", "DEPENDENCE_TOL_SLOT", "HEADER_SIZE", "ITERATIONS_SLOT", "MAX_ITERATIONS",
    "MAX_ITER_SLOT", "NOT_CONVEX", "NOT_FINITE", "N_ACTIVE_SLOT", "N_IN_SLOT", "N_SLOT",
    "OFFSETS_SLOT", "PRIMAL_INFEASIBLE", "PRIMAL_TOL_SLOT", "SIZE_SLOT", "SOLVED",
    "STATUS_SLOT", "WARM_START_SLOT", "WORKING_ARRAYS", "solve_into", "solve_packed",
]

Array = np.ndarray
_L, _INVERSE, _J, _R, _X0, _X, _D, _RV, _V, _LAM, _ACTIVE, _PREVIOUS, _SIDE, _DUAL = range(14)
"""The working arrays' numbers, in WORKING_ARRAYS' order."""


@factors.inlined
def _slice(workspace: Array, array: int, size: int) -> Array:  # pragma: no cover
    """The workspace's working array number ``array`` (in WORKING_ARRAYS), flat."""
    start = int(workspace[OFFSETS_SLOT + array])
    return workspace[start:start + size]


@compiled(I(R2, R1, R2, R1, R1, R1, R1, F1, F1))
def solve_into(H: Array, g: Array, C: Array, l: Array, u: Array, lb: Array, ub: Array,
               x_out: Array, workspace: Array) -> int:  # pragma: no cover
    """Solve ``min 1/2 x^T H x + g^T x`` s.t. ``l <= C x <= u``, ``lb <= x <= ub`` into
    ``x_out`` (n,), warm-started from the workspace's last active set; returns the status
    (:data:`SOLVED`, ...). ``workspace`` comes from
    :func:`qpwipe.control.qp.active_set_solver.make_workspace` for these sizes; H (n, n),
    g (n,), C (n_in, n), l, u (n_in,), lb, ub (n,), float64, C-contiguous."""
    if workspace.shape[0] < HEADER_SIZE or workspace.shape[0] != int(workspace[SIZE_SLOT]):
        return BAD_WORKSPACE
    n = int(workspace[N_SLOT])
    n_in = int(workspace[N_IN_SLOT])
    if (H.shape[0] != n or H.shape[1] != n or g.shape[0] != n or C.shape[0] != n_in
            or C.shape[1] != n or l.shape[0] != n_in or u.shape[0] != n_in
            or lb.shape[0] != n or ub.shape[0] != n or x_out.shape[0] != n):
        return BAD_WORKSPACE
    m = n + n_in
    # The working arrays (slices are free; a reshape costs ~15 ns, so three of them)
    header = workspace[:HEADER_SIZE]
    L = _slice(workspace, _L, n * n).reshape((n, n))
    inverse = _slice(workspace, _INVERSE, n)
    J = _slice(workspace, _J, n * n).reshape((n, n))
    R = _slice(workspace, _R, n * n).reshape((n, n))
    x0 = _slice(workspace, _X0, n)
    x = _slice(workspace, _X, n)
    d = _slice(workspace, _D, n)
    r = _slice(workspace, _RV, n)
    v = _slice(workspace, _V, n)
    lam = _slice(workspace, _LAM, n)
    active = _slice(workspace, _ACTIVE, n)
    previous = _slice(workspace, _PREVIOUS, n)
    side = _slice(workspace, _SIDE, m)
    dual = _slice(workspace, _DUAL, m)
    n_previous = int(header[N_ACTIVE_SLOT]) if header[WARM_START_SLOT] != 0.0 else 0
    n_previous = min(max(n_previous, 0), n)
    header[ITERATIONS_SLOT] = 0
    header[N_ACTIVE_SLOT] = 0
    status = steps.check(H, g, C, l, u, lb, ub, header[PRIMAL_TOL_SLOT])
    if status == SOLVED and factors.cholesky(H, L, inverse) != 0:
        status = NOT_CONVEX
    if status == SOLVED:
        factors.unconstrained(L, inverse, g, x0)
        for j in range(n_previous):
            previous[j] = active[j]
        have_J = n_previous > 0
        if have_J:
            factors.reset_J(L, inverse, J)
        k = steps.install(C, l, u, lb, ub, J, R, x0, x, d, r, v, lam, active, previous,
                          side, n_previous, header[DEPENDENCE_TOL_SLOT])
        status = steps.iterate(C, l, u, lb, ub, L, inverse, J, R, x, d, r, v, lam, active,
                               side, header, k, have_J)
        if status in (SOLVED, MAX_ITERATIONS):
            for i in range(n):
                x_out[i] = x[i]
            dual[:] = 0.0
            for j in range(int(header[N_ACTIVE_SLOT])):
                code = active[j]
                dual[int(abs(code)) - 1] = lam[j] if code > 0 else -lam[j]
    header[STATUS_SLOT] = status
    return status


@compiled(I(R1, F1, F1))
def solve_packed(problem: Array, x_out: Array, workspace: Array) -> int:  # pragma: no cover
    """:func:`solve_into` on a :class:`~qpwipe.control.solver.QPProblem`'s ``buffer``: H, g,
    C, l, u, lb, ub one after another (its layout); :data:`BAD_WORKSPACE` when the buffer's
    length does not match the workspace's sizes."""
    if workspace.shape[0] < HEADER_SIZE:
        return BAD_WORKSPACE
    n = int(workspace[N_SLOT])
    n_in = int(workspace[N_IN_SLOT])
    if problem.shape[0] != n * n + n + n_in * n + 2 * n_in + 2 * n:
        return BAD_WORKSPACE
    a = n * n
    b = a + n
    c = b + n_in * n
    return solve_into(problem[:a].reshape((n, n)), problem[a:b],
                      problem[b:c].reshape((n_in, n)), problem[c:c + n_in],
                      problem[c + n_in:c + 2 * n_in], problem[c + 2 * n_in:c + 2 * n_in + n],
                      problem[c + 2 * n_in + n:], x_out, workspace)
