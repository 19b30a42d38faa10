"""The factorisations of the dual active-set solver (:mod:`qpwipe.control.qp.active_set`):
the Cholesky factor of H, the unconstrained minimum, and the factors of the active normals.

The active normals ``N`` (one column per active constraint, signed by its side) are kept
through the factors ``J^T N = [R; 0]`` with ``J = L^{-T} Q`` (``H = L L^T``, Q orthogonal, R
upper triangular): a constraint enters by one Householder reflection of J's trailing columns
(:func:`add_normal`), and leaves by Givens rotations that restore R's triangle
(:func:`drop`). No system is solved from scratch, and no condition number is squared.

Every function here is compiled with :data:`inlined`: numba inlines them into the solve, so
they have no signature of their own and are never called on their own (a call between
compiled functions costs 10-40 ns here, more than most of these functions; inlining took the
solve from 1.1 to 0.84 µs). The solve's entry points are compiled with
:func:`qpwipe.control._jit.compiled`, whose cache key includes these functions' code, so an
edit here compiles them again.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Array = np.ndarray
inlined = njit(inline="always")
"""The decorator of the solver's helpers: compiled where they are called, inlined."""
NOT_POSITIVE = 1e-14
"""A Cholesky pivot below this fraction of its diagonal entry: H is not positive definite."""


@inlined
def cholesky(H: Array, L: Array, inverse: Array) -> int:  # pragma: no cover
    """``H = L L^T`` from H's lower triangle, and ``inverse = 1 / diag(L)``; 0, or 1 when H
    is not positive definite."""
    n = H.shape[0]
    for j in range(n):
        pivot = H[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > NOT_POSITIVE * abs(H[j, j]):  # also catches NaN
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


@inlined
def unconstrained(L: Array, inverse: Array, g: Array, x0: Array) -> None:  # pragma: no cover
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


@inlined
def reset_J(L: Array, inverse: Array, J: Array) -> None:  # pragma: no cover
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


@inlined
def normal(J: Array, C: Array, n_in: int, code: float, d: Array) -> None:  # pragma: no cover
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



@inlined
def normal_norms(J: Array, C: Array, n_in: int, code: float, d: Array,
                 k: int) -> tuple[float, float]:  # pragma: no cover
    """``d = J^T n`` for constraint ``code`` (:func:`normal`) and the squared lengths of
    ``d`` and of ``d[k:]``, its part off the span of the ``k`` active normals."""
    normal(J, C, n_in, code, d)
    norm2 = 0.0
    rest2 = 0.0
    for col in range(J.shape[0]):
        norm2 += d[col] * d[col]
        if col >= k:
            rest2 += d[col] * d[col]
    return norm2, rest2
@inlined
def add_normal(J: Array, R: Array, d: Array, v: Array, k: int) -> None:  # pragma: no cover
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


@inlined
def drop(J: Array, R: Array, lam: Array, active: Array, side: Array, q: int,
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


@inlined
def back_substitute(R: Array, b: Array, out: Array, k: int) -> None:  # pragma: no cover
    """``out[:k] = R[:k, :k]^{-1} b[:k]`` (R upper triangular)."""
    for i in range(k - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, k):
            s -= R[i, j] * out[j]
        out[i] = s / R[i, i]
