# ruff: noqa: E741 - l and u are the problem's names for the row bounds
"""The steps of the dual active-set method (:mod:`qpwipe.control.qp.active_set`): the check
of the data, the warm start from the previous active set, and the iterations.

Each of the ``n_in + n`` constraints is one row with two sides; an active constraint carries
the side it is active on (+1 upper, -1 lower) in its code ``side * (index + 1)``, so a
two-sided row is never two rows (index < n_in: row ``index`` of C; else the box of variable
``index - n_in``).

The iterations (:func:`iterate`) start from the dual-feasible point :func:`install` leaves
and update the factors of :mod:`qpwipe.control.qp._factors`; like those, every function here
is compiled with :data:`~qpwipe.control.qp._factors.inlined` and inlined into the solve.
"""

from __future__ import annotations

import math

from qpwipe.control.qp._factors import (
    Array,
    add_normal,
    back_substitute,
    drop,
    inlined,
    normal_norms,
    reset_J,
)
from qpwipe.control.qp.active_set_layout import (
    DEPENDENCE_TOL_SLOT,
    ITERATIONS_SLOT,
    MAX_ITER_SLOT,
    MAX_ITERATIONS,
    N_ACTIVE_SLOT,
    NOT_FINITE,
    PRIMAL_INFEASIBLE,
    PRIMAL_TOL_SLOT,
    SOLVED,
)


@inlined
def check(H: Array, g: Array, C: Array, l: Array, u: Array, lb: Array, ub: Array,
           primal_tol: float) -> int:  # pragma: no cover
    """The data's status: NOT_FINITE, PRIMAL_INFEASIBLE (crossed bounds) or SOLVED."""
    n = H.shape[0]
    n_in = C.shape[0]
    # x * 0 is NaN exactly when x is NaN or inf: one branch-free sum per array
    zero = 0.0
    for i in range(n):
        zero += g[i] * 0.0
        for j in range(i + 1):
            zero += H[i, j] * 0.0
    for i in range(n_in):
        for j in range(n):
            zero += C[i, j] * 0.0
    if zero != 0.0:
        return NOT_FINITE
    crossed = False
    for i in range(n_in + n):
        lo = l[i] if i < n_in else lb[i - n_in]
        hi = u[i] if i < n_in else ub[i - n_in]
        if math.isnan(lo) or math.isnan(hi) or lo == math.inf or hi == -math.inf:
            return NOT_FINITE
        if lo - hi > primal_tol:
            crossed = True
    return PRIMAL_INFEASIBLE if crossed else SOLVED

@inlined
def row_value(C: Array, x: Array, i: int, n_in: int) -> float:  # pragma: no cover
    """``a_i^T x`` for constraint ``i`` (a row of C, or a variable of the box)."""
    if i >= n_in:
        return x[i - n_in]
    s = 0.0
    for j in range(x.shape[0]):
        s += C[i, j] * x[j]
    return s


@inlined
def bound_of(l: Array, u: Array, lb: Array, ub: Array, n_in: int,
           code: float) -> float:  # pragma: no cover
    """The bound on the active side of constraint ``code``."""
    i = int(abs(code)) - 1
    if i < n_in:
        return u[i] if code > 0 else l[i]
    return ub[i - n_in] if code > 0 else lb[i - n_in]


@inlined
def most_violated(C: Array, l: Array, u: Array, lb: Array, ub: Array, x: Array,
                   side: Array, primal_tol: float) -> float:  # pragma: no cover
    """The inactive constraint violated the most at ``x``, by more than ``primal_tol``, as
    its code; 0.0 when there is none."""
    n_in = C.shape[0]
    best = primal_tol
    code = 0.0
    for i in range(n_in + x.shape[0]):
        if side[i] != 0.0:
            continue
        if i < n_in:  # (a call per row costs more than the row: inline)
            value = 0.0
            for j in range(x.shape[0]):
                value += C[i, j] * x[j]
            lo = l[i]
            hi = u[i]
        else:
            value = x[i - n_in]
            lo = lb[i - n_in]
            hi = ub[i - n_in]
        if value - hi > best:
            best = value - hi
            code = i + 1.0
        elif lo - value > best:
            best = lo - value
            code = -(i + 1.0)
    return code


@inlined
def install(C: Array, l: Array, u: Array, lb: Array, ub: Array, J: Array, R: Array,
             x0: Array, x: Array, d: Array, r: Array, v: Array, lam: Array, active: Array,
             previous: Array, side: Array, n_previous: int,
             dependence_tol: float) -> int:  # pragma: no cover
    """Install ``previous[:n_previous]`` on the factors of no constraint (``J = L^{-T}``
    when ``n_previous > 0``, R empty): each constraint whose side is bounded and whose normal
    is independent of those before it, then the multipliers from the equalities, the most
    negative dropped until none is. Leaves that dual-feasible start in ``x`` and returns the
    number of active constraints."""
    n = C.shape[1]
    n_in = C.shape[0]
    for i in range(n):
        for j in range(n):
            R[i, j] = 0.0
        x[i] = x0[i]
        lam[i] = 0.0
        active[i] = 0.0
    side[:] = 0.0
    k = 0
    for j in range(n_previous):
        code = previous[j]
        i = int(abs(code)) - 1
        if not 0 <= i < n + n_in or k == n or side[i] != 0.0 or not math.isfinite(
                bound_of(l, u, lb, ub, n_in, code)):
            continue
        norm2, rest2 = normal_norms(J, C, n_in, code, d, k)
        if rest2 <= dependence_tol * dependence_tol * norm2:
            continue
        add_normal(J, R, d, v, k)
        active[k] = code
        side[i] = 1.0 if code > 0 else -1.0
        k += 1
    while k > 0:
        # R^T R lam = N^T x0 - e: y = R lam from R^T y = N^T x0 - e (into r), then lam
        for i in range(k):
            code = active[i]
            sign = 1.0 if code > 0 else -1.0
            s = sign * (row_value(C, x0, int(abs(code)) - 1, n_in)
                        - bound_of(l, u, lb, ub, n_in, code))
            for j in range(i):
                s -= R[j, i] * r[j]
            r[i] = s / R[i, i]
        back_substitute(R, r, lam, k)
        worst = -1
        for j in range(k):
            if lam[j] < 0.0 and (worst < 0 or lam[j] < lam[worst]):
                worst = j
        if worst < 0:
            break
        drop(J, R, lam, active, side, worst, k)
        k -= 1
    # x = x0 - H^{-1} N lam = x0 - J[:, :k] y
    for i in range(n):
        s = x0[i]
        for j in range(k):
            s -= J[i, j] * r[j]
        x[i] = s
    return k


@inlined
def iterate(C: Array, l: Array, u: Array, lb: Array, ub: Array, L: Array, inverse: Array,
             J: Array, R: Array, x: Array, d: Array, r: Array, v: Array, lam: Array,
             active: Array, side: Array, header: Array, k: int,
             have_J: bool) -> int:  # pragma: no cover
    """The dual active-set iterations from the installed start (``k`` active); a status.
    ``have_J``: J holds the start's factors already (else they are ``L^{-T}``, computed on
    the first violation: a start that is optimal never needs them). Reads the settings from
    the workspace's ``header`` and writes the iteration count and the active set's size there
    (0 after a failure, so that the next call starts cold)."""
    n = C.shape[1]
    n_in = C.shape[0]
    max_iter = int(header[MAX_ITER_SLOT])
    primal_tol = header[PRIMAL_TOL_SLOT]
    dependence_tol = header[DEPENDENCE_TOL_SLOT]
    iterations = 0
    status = SOLVED
    while status == SOLVED:
        code = most_violated(C, l, u, lb, ub, x, side, primal_tol)
        if code == 0.0:
            break
        if not have_J:
            reset_J(L, inverse, J)
            have_J = True
        p = int(abs(code)) - 1
        sign = 1.0 if code > 0 else -1.0
        bound = bound_of(l, u, lb, ub, n_in, code)
        lam_p = 0.0
        while True:
            if iterations >= max_iter:
                status = MAX_ITERATIONS
                break
            iterations += 1
            norm2, rest2 = normal_norms(J, C, n_in, code, d, k)
            back_substitute(R, d, r, k)  # the active multipliers' rate of change
            partial = math.inf
            blocking = -1
            for j in range(k):
                if r[j] > 0.0:
                    t = max(lam[j], 0.0) / r[j]
                    if t < partial:
                        partial = t
                        blocking = j
            dependent = rest2 <= dependence_tol * dependence_tol * norm2
            full = math.inf
            if not dependent:
                violation = sign * (row_value(C, x, p, n_in) - bound)
                full = max(violation, 0.0) / rest2
            t = min(partial, full)
            if t == math.inf:
                status = PRIMAL_INFEASIBLE
                break
            if not dependent:
                # x -= t J[:, k:] d[k:]: the step that keeps the active constraints
                for i in range(n):
                    s = 0.0
                    for j in range(k, n):
                        s += J[i, j] * d[j]
                    x[i] -= t * s
            for j in range(k):
                lam[j] -= t * r[j]
            lam_p += t
            if full <= partial:
                add_normal(J, R, d, v, k)
                lam[k] = lam_p
                active[k] = code
                side[p] = sign
                k += 1
                break
            drop(J, R, lam, active, side, blocking, k)
            k -= 1
    header[ITERATIONS_SLOT] = iterations
    header[N_ACTIVE_SLOT] = k if status == SOLVED else 0
    return status
