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
which ends the method in finitely many steps. The active normals ``N`` are kept through the
factors ``J^T N = [R; 0]`` with ``J = L^{-T} Q`` (Q orthogonal, R upper triangular), updated
by Givens rotations when a constraint enters or leaves: no system is solved from scratch, and
no condition number is squared.

Each of the ``n_in + n`` constraints is one row with two sides; an active constraint carries
the side it is active on (+1 upper, -1 lower) in its code ``side * (index + 1)``, so a
two-sided row is never two rows (index < n_in: row ``index`` of C; else the box of variable
``index - n_in``).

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
:func:`qpwipe.control.qp.active_set_solver.make_workspace`: a header (the settings, the last
call's status, iteration count and active-set size, the offsets of the working arrays), then
the working arrays; a call allocates nothing. The last solve's multipliers are in it, in the
convention ``H x + g + C^T y + z_box = 0`` (``y_i > 0`` on an active upper side, ``< 0`` on a
lower side).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from qpwipe._compiled import F1, R1, R2, I, compiled

SOLVED = 0
MAX_ITERATIONS = 1
PRIMAL_INFEASIBLE = 2
NOT_CONVEX = 3
NOT_FINITE = 4
BAD_WORKSPACE = 5

# Header slots of the workspace.
N_SLOT = 0
N_IN_SLOT = 1
MAX_ITER_SLOT = 2
PRIMAL_TOL_SLOT = 3
DEPENDENCE_TOL_SLOT = 4
WARM_START_SLOT = 5
STATUS_SLOT = 6
ITERATIONS_SLOT = 7
N_ACTIVE_SLOT = 8
SIZE_SLOT = 9
"""The workspace's length, checked at every call."""
OFFSETS_SLOT = 10
"""``workspace[OFFSETS_SLOT + j]`` is the offset of ``WORKING_ARRAYS[j]``."""
WORKING_ARRAYS = (
    "L", "inverse", "J", "R", "x0", "x", "d", "r", "v", "lam", "active", "previous", "side",
    "dual",
)
"""The working arrays: the Cholesky factor L (n, n) and 1 / diag(L); J and R (n, n); the
unconstrained minimum x0 and the iterate x; scratch d, r, v; the active multipliers lam and
their codes, the previous call's codes; each constraint's active side (0 when inactive) and
the multipliers in the original variables, dual (n_in + n)."""
HEADER_SIZE = 32
Array = np.ndarray
_inlined = njit(inline="always")
"""The helpers' decorator: numba inlines them into the entry points, so they have no signature
of their own and are never called (a call between compiled functions costs 10-40 ns here,
more than most of these helpers; inlining took the solve from 1.1 to 0.84 µs) and their code
loads with the entry points' cache. They live in this file because numba's cache of a
function is invalidated by changes to its own file only."""
_L, _INVERSE, _J, _R, _X0, _X, _D, _RV, _V, _LAM, _ACTIVE, _PREVIOUS, _SIDE, _DUAL = range(14)
_NOT_POSITIVE = 1e-14
"""A Cholesky pivot below this fraction of its diagonal entry: H is not positive definite."""


@_inlined
def _slice(workspace: Array, array: int, size: int) -> Array:  # pragma: no cover
    """The workspace's working array number ``array`` (in WORKING_ARRAYS), flat."""
    start = int(workspace[OFFSETS_SLOT + array])
    return workspace[start:start + size]


@_inlined
def _check(H: Array, g: Array, C: Array, l: Array, u: Array, lb: Array, ub: Array,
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


@_inlined
def _cholesky(H: Array, L: Array, inverse: Array) -> int:  # pragma: no cover
    """``H = L L^T`` from H's lower triangle, and ``inverse = 1 / diag(L)``; 0, or 1 when H
    is not positive definite."""
    n = H.shape[0]
    for j in range(n):
        pivot = H[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > _NOT_POSITIVE * abs(H[j, j]):  # also catches NaN
            return 1
        diagonal = math.sqrt(pivot)
        L[j, j] = diagonal
        inv = 1.0 / diagonal
        inverse[j] = inv
        for i in range(j):
            L[i, j] = 0.0
        for i in range(j + 1, n):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s * inv
    return 0


@_inlined
def _unconstrained(L: Array, inverse: Array, g: Array, x0: Array) -> None:  # pragma: no cover
    """The unconstrained minimum ``x0 = -L^{-T} L^{-1} g``."""
    n = L.shape[0]
    for i in range(n):
        s = g[i]
        for k in range(i):
            s -= L[i, k] * x0[k]
        x0[i] = s * inverse[i]
    for i in range(n - 1, -1, -1):
        s = x0[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x0[k]
        x0[i] = s * inverse[i]
    for i in range(n):
        x0[i] = -x0[i]


@_inlined
def _reset_J(L: Array, inverse: Array, J: Array) -> None:  # pragma: no cover
    """``J = L^{-T}`` (upper triangular): the factors of an empty active set. Row c of J is
    column c of ``L^{-1}``, by forward substitution."""
    n = L.shape[0]
    for c in range(n):
        for i in range(c):
            J[c, i] = 0.0
        J[c, c] = inverse[c]
        for i in range(c + 1, n):
            s = 0.0
            for k in range(c, i):
                s -= L[i, k] * J[c, k]
            J[c, i] = s * inverse[i]


@_inlined
def _row_value(C: Array, x: Array, i: int, n_in: int) -> float:  # pragma: no cover
    """``a_i^T x`` for constraint ``i`` (a row of C, or a variable of the box)."""
    if i >= n_in:
        return x[i - n_in]
    s = 0.0
    for j in range(x.shape[0]):
        s += C[i, j] * x[j]
    return s


@_inlined
def _bound(l: Array, u: Array, lb: Array, ub: Array, n_in: int,
           code: float) -> float:  # pragma: no cover
    """The bound on the active side of constraint ``code``."""
    i = int(abs(code)) - 1
    if i < n_in:
        return u[i] if code > 0 else l[i]
    return ub[i - n_in] if code > 0 else lb[i - n_in]


@_inlined
def _normal(J: Array, C: Array, n_in: int, code: float, d: Array) -> None:  # pragma: no cover
    """``d = J^T n`` for the normal ``n = side * a_i`` of constraint ``code``."""
    n = J.shape[0]
    i = int(abs(code)) - 1
    sign = 1.0 if code > 0 else -1.0
    if i >= n_in:
        for col in range(n):
            d[col] = sign * J[i - n_in, col]
        return
    for col in range(n):
        s = 0.0
        for row in range(n):
            s += J[row, col] * C[i, row]
        d[col] = sign * s


@_inlined
def _add_normal(J: Array, R: Array, d: Array, v: Array, k: int) -> None:  # pragma: no cover
    """Append the normal with ``d = J^T n`` as active column ``k``: one Householder
    reflection of J's columns ``k:`` maps ``d[k:]`` to ``(-+|d[k:]|, 0, ...)``, and ``d[:k+1]``
    becomes R's column ``k`` (``v`` is scratch)."""
    n = J.shape[0]
    rest = 0.0
    for j in range(k + 1, n):
        rest += d[j] * d[j]
    if rest > 0.0:
        alpha = math.sqrt(d[k] * d[k] + rest)
        if d[k] > 0.0:
            alpha = -alpha  # v = d[k:] - alpha e_1 without cancellation
        for j in range(k, n):
            v[j] = d[j]
        v[k] -= alpha
        beta = 2.0 / (v[k] * v[k] + rest)
        for i in range(n):
            w = 0.0
            for j in range(k, n):
                w += J[i, j] * v[j]
            w *= beta
            for j in range(k, n):
                J[i, j] -= w * v[j]
        d[k] = alpha
        for j in range(k + 1, n):
            d[j] = 0.0
    for i in range(k + 1):
        R[i, k] = d[i]


@_inlined
def _drop(J: Array, R: Array, lam: Array, active: Array, side: Array, q: int,
          k: int) -> None:  # pragma: no cover
    """Remove active constraint ``q`` of ``k``: shift R's columns, ``lam`` and ``active`` left,
    and restore R's triangle with Givens rotations on its rows (and J's columns)."""
    n = J.shape[0]
    side[int(abs(active[q])) - 1] = 0.0
    for j in range(q, k - 1):
        for i in range(j + 2):
            R[i, j] = R[i, j + 1]
        lam[j] = lam[j + 1]
        active[j] = active[j + 1]
    for j in range(q, k - 1):
        a = R[j, j]
        b = R[j + 1, j]
        if b == 0.0:
            continue
        h = math.sqrt(a * a + b * b)
        c = a / h
        s = b / h
        for col in range(j, k - 1):
            x = R[j, col]
            y = R[j + 1, col]
            R[j, col] = c * x + s * y
            R[j + 1, col] = c * y - s * x
        R[j + 1, j] = 0.0
        for i in range(n):
            x = J[i, j]
            y = J[i, j + 1]
            J[i, j] = c * x + s * y
            J[i, j + 1] = c * y - s * x
    for i in range(n):
        R[i, k - 1] = 0.0
    lam[k - 1] = 0.0
    active[k - 1] = 0.0


@_inlined
def _back_substitute(R: Array, b: Array, out: Array, k: int) -> None:  # pragma: no cover
    """``out[:k] = R[:k, :k]^{-1} b[:k]`` (R upper triangular)."""
    for i in range(k - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, k):
            s -= R[i, j] * out[j]
        out[i] = s / R[i, i]


@_inlined
def _most_violated(C: Array, l: Array, u: Array, lb: Array, ub: Array, x: Array,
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


@_inlined
def _install(C: Array, l: Array, u: Array, lb: Array, ub: Array, J: Array, R: Array,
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
                _bound(l, u, lb, ub, n_in, code)):
            continue
        _normal(J, C, n_in, code, d)
        norm2 = 0.0
        rest2 = 0.0
        for col in range(n):
            norm2 += d[col] * d[col]
            if col >= k:
                rest2 += d[col] * d[col]
        if rest2 <= dependence_tol * dependence_tol * norm2:
            continue
        _add_normal(J, R, d, v, k)
        active[k] = code
        side[i] = 1.0 if code > 0 else -1.0
        k += 1
    while k > 0:
        # R^T R lam = N^T x0 - e: y = R lam from R^T y = N^T x0 - e (into r), then lam
        for i in range(k):
            code = active[i]
            sign = 1.0 if code > 0 else -1.0
            s = sign * (_row_value(C, x0, int(abs(code)) - 1, n_in)
                        - _bound(l, u, lb, ub, n_in, code))
            for j in range(i):
                s -= R[j, i] * r[j]
            r[i] = s / R[i, i]
        _back_substitute(R, r, lam, k)
        worst = -1
        for j in range(k):
            if lam[j] < 0.0 and (worst < 0 or lam[j] < lam[worst]):
                worst = j
        if worst < 0:
            break
        _drop(J, R, lam, active, side, worst, k)
        k -= 1
    # x = x0 - H^{-1} N lam = x0 - J[:, :k] y
    for i in range(n):
        s = x0[i]
        for j in range(k):
            s -= J[i, j] * r[j]
        x[i] = s
    return k


@_inlined
def _iterate(C: Array, l: Array, u: Array, lb: Array, ub: Array, L: Array, inverse: Array,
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
        code = _most_violated(C, l, u, lb, ub, x, side, primal_tol)
        if code == 0.0:
            break
        if not have_J:
            _reset_J(L, inverse, J)
            have_J = True
        p = int(abs(code)) - 1
        sign = 1.0 if code > 0 else -1.0
        bound = _bound(l, u, lb, ub, n_in, code)
        lam_p = 0.0
        while True:
            if iterations >= max_iter:
                status = MAX_ITERATIONS
                break
            iterations += 1
            _normal(J, C, n_in, code, d)
            norm2 = 0.0
            rest2 = 0.0
            for col in range(n):
                norm2 += d[col] * d[col]
                if col >= k:
                    rest2 += d[col] * d[col]
            _back_substitute(R, d, r, k)  # the active multipliers' rate of change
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
                violation = sign * (_row_value(C, x, p, n_in) - bound)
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
                _add_normal(J, R, d, v, k)
                lam[k] = lam_p
                active[k] = code
                side[p] = sign
                k += 1
                break
            _drop(J, R, lam, active, side, blocking, k)
            k -= 1
    header[ITERATIONS_SLOT] = iterations
    header[N_ACTIVE_SLOT] = k if status == SOLVED else 0
    return status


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
    status = _check(H, g, C, l, u, lb, ub, header[PRIMAL_TOL_SLOT])
    if status == SOLVED and _cholesky(H, L, inverse) != 0:
        status = NOT_CONVEX
    if status == SOLVED:
        _unconstrained(L, inverse, g, x0)
        for j in range(n_previous):
            previous[j] = active[j]
        have_J = n_previous > 0
        if have_J:
            _reset_J(L, inverse, J)
        k = _install(C, l, u, lb, ub, J, R, x0, x, d, r, v, lam, active, previous, side,
                     n_previous, header[DEPENDENCE_TOL_SLOT])
        status = _iterate(C, l, u, lb, ub, L, inverse, J, R, x, d, r, v, lam, active, side,
                          header, k, have_J)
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
