"""The common base of the QP's tasks, and how a task's rows become QP terms.

A task asks ``A x = b`` of the QP variable ``x = [ddq (7) [rad/s^2]; f_n (1) [N]]`` (see
docs/formulation.md), row by row with a weight each: its cost is
``sum_r w_r (A_r x - b_r)^2``, so ``H += A^T W A`` and ``g -= A^T W b``
(:func:`accumulate_rows`). A row of weight 0 adds nothing.

A task's law is one compiled function with the signature :data:`ROWS_SIGNATURE`,

    rows(buffer, terms, q, dq, f_ext, dt, A, b, w)

that writes this cycle's rows ``A`` (rows, 8), ``b`` (rows,) and weights ``w`` (rows,) from its
buffer (parameters and state, see :mod:`qpwipe.control.parameters`), the model terms
(:data:`qpwipe.robot.dynamics.TERMS`), the state ``q`` [rad], ``dq`` [rad/s], ``f_ext``
[N, N m] and the period ``dt`` [s]. The controller's compiled assembly calls the built-in
tasks' laws; a task of your own that sets :attr:`Task.rows_function` to such a function runs
on the same compiled path. Without one, a task implements :meth:`Task.compute_jacobian` and
:meth:`Task.compute_target` (TSID's ``ConstraintEquality(A, b)``; pink and mink's
``compute_jacobian``) in Python, and the base class makes the QP terms.

A custom compiled task, for example a damping of joint 4's velocity::

    ELBOW = Layout(*TASK_FIELDS, ("kd", ()))
    _E = offsets(ELBOW)

    @compiled(ROWS_SIGNATURE)
    def elbow_rows(buffer, terms, q, dq, f_ext, dt, A, b, w):
        A[0, :] = 0.0
        A[0, 3] = 1.0                       # ddq_4 ...
        b[0] = -buffer[_E.kd] * dq[3]       # ... = -kd dq_4
        w[0] = buffer[_E.weight]

    class ElbowDamping(Task):
        layout = ELBOW
        rows_function = elbow_rows
        kd = Scalar("Damping [1/s].", minimum=0.0)

        def __init__(self, weight=1e-3, kd=5.0):
            super().__init__("elbow", weight, rows=1)
            self.kd = kd
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, F2, R1, R2, F, Layout, void
from qpwipe._validation import nonnegative_float
from qpwipe.control._jit import LAW_SIGNATURE, compiled
from qpwipe.control.parameters import Parameters, Scalar
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.state import RobotState

N_DDQ = 7
"""Number of joint accelerations in the QP variable."""
N_VARIABLES = N_DDQ + 1
"""QP variable size: 7 joint accelerations and the normal contact force."""
FORCE_INDEX = N_DDQ
"""Index of the normal contact force f_n [N] in the QP variable."""

ROWS_SIGNATURE = LAW_SIGNATURE
"""A task law's signature: ``rows(buffer, terms, q, dq, f_ext, dt, A, b, w) -> None``
(:data:`qpwipe.control._jit.LAW_SIGNATURE`, a limit's too)."""

TASK_FIELDS: tuple[tuple[str, tuple[int, ...]], ...] = (("weight", ()),)
"""The fields every task's layout starts with: its weight, slot 0."""


class Objective(NamedTuple):
    """A task's rows: the cost ``sum_r weights_r (A_r x - b_r)^2`` over the QP variable
    (arrays owned by the task, overwritten every cycle)."""

    A: NDArray[np.float64]
    b: NDArray[np.float64]
    weights: NDArray[np.float64]


@compiled(void(F2, F1, R2, R1, R1))
def accumulate_rows(
    H: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray, w: np.ndarray
) -> None:  # pragma: no cover - compiled
    """``H += A^T W A`` on and above the diagonal and ``g -= A^T W b``, ``W = diag(w)``;
    rows of weight 0 and zero entries are skipped (they add exact zeros), and a row with one
    nonzero entry (a posture or regularisation row) touches one diagonal entry only."""
    nx = N_VARIABLES  # a constant: the loops below compile to fixed trip counts
    if (A.shape[1] != nx or A.shape[0] != b.shape[0] or b.shape[0] != w.shape[0]
            or g.shape[0] != nx or H.shape[0] != nx or H.shape[1] != nx):
        raise ValueError("accumulate_rows needs H (8, 8), g (8,), A (m, 8), b (m,), w (m,)")
    for r in range(A.shape[0]):
        weight = w[r]
        if weight == 0.0:
            continue
        nonzero, last = 0, 0
        for i in range(nx):
            if A[r, i] != 0.0:
                nonzero += 1
                last = i
                if nonzero > 1:
                    break
        if nonzero == 1:
            a = weight * A[r, last]
            g[last] -= a * b[r]
            H[last, last] += a * A[r, last]
            continue
        for i in range(nx):
            a = weight * A[r, i]
            if a == 0.0:
                continue
            g[i] -= a * b[r]
            for j in range(i, nx):
                H[i, j] += a * A[r, j]


@compiled(F(R2, R1, R1, R1))
def rows_residual(
    A: np.ndarray, b: np.ndarray, w: np.ndarray, x: np.ndarray
) -> float:  # pragma: no cover - compiled
    """``||A_r x - b_r||`` over the rows of nonzero weight (the weights not applied): the
    task's error at a solution ``x``, in the task's units."""
    if A.shape[1] != x.shape[0] or A.shape[0] != b.shape[0] or b.shape[0] != w.shape[0]:
        raise ValueError("rows_residual needs A (m, n), b (m,), w (m,), x (n,)")
    total = 0.0
    for r in range(A.shape[0]):
        if w[r] == 0.0:
            continue
        s = -b[r]
        for k in range(A.shape[1]):
            s += A[r, k] * x[k]
        total += s * s
    return math.sqrt(total)


def is_rows_function(function: object) -> bool:
    """True if ``function`` is compiled for :data:`ROWS_SIGNATURE` (a task's or a limit's
    law: the two signatures are the same)."""
    signatures = getattr(function, "signatures", None) or []
    return tuple(ROWS_SIGNATURE.args) in [tuple(s) for s in signatures]


def checked_objective(name: str, objective: Any) -> Objective:
    """A Python task's ``(A, b, weights)`` as the compiled sum takes them (float64,
    C-contiguous), or raise naming the task."""
    A, b, w = (np.ascontiguousarray(a, dtype=np.float64) for a in objective)
    m = A.shape[0] if A.ndim == 2 else -1
    if A.ndim != 2 or A.shape[1] != N_VARIABLES or b.shape != (m,) or w.shape != (m,):
        raise QpwipeValueError(
            f"task {name!r}: compute_qp_objective must give A (m, {N_VARIABLES}), b and weights "
            f"(m,), got {A.shape}, {b.shape}, {w.shape}"
        )
    return Objective(A, b, w)


class Task(Parameters):
    """A weighted objective of the control QP (see the module docstring for the contract).

    A subclass declares its buffer's ``layout`` (starting with :data:`TASK_FIELDS`), its
    parameters as :mod:`~qpwipe.control.parameters` fields, and either its compiled law
    (``rows_function``) or :meth:`compute_jacobian` and :meth:`compute_target`. Its rows
    ``A``, ``b`` and weights ``w`` follow the layout's fields in its buffer.

    Args:
        name: Unique name; weights and gains are changed at run time through it.
        weight: Non-negative weight of the task in the QP cost (0 switches it off).
        rows: Number of rows of the task.
        buffer: Storage (the layout's fields then the rows), or None for a new one.
    """

    layout = Layout(*TASK_FIELDS)
    weight = Scalar("Weight of the task in the QP cost (>= 0).", minimum=0.0)
    rows_function: ClassVar[Any] = None
    """The task's compiled law (:data:`ROWS_SIGNATURE`), or None for the Python path."""
    gain_names: ClassVar[tuple[str, ...]] = ()
    """Names of the gains :meth:`set_gains` accepts."""

    def __init__(self, name: str, weight: float, rows: int,
                 buffer: NDArray[np.float64] | None = None) -> None:
        if not isinstance(rows, int) or rows < 1:
            raise QpwipeValueError(f"task {name!r}: rows must be an int >= 1, got {rows!r}")
        super().__init__(buffer, extra=rows * (N_VARIABLES + 2))
        self.name = name
        self.rows = rows
        start = type(self).layout.size
        end = start + rows * N_VARIABLES
        self.A = self.buffer[start:end].reshape((rows, N_VARIABLES))
        """This cycle's rows over the QP variable (rows, 8)."""
        self.b = self.buffer[end:end + rows]
        """This cycle's targets (rows,)."""
        self.w = self.buffer[end + rows:end + 2 * rows]
        """This cycle's row weights (rows,)."""
        self.weight = nonnegative_float(f"{name}.weight", weight)

    @staticmethod
    def rows_size(rows: int) -> int:
        """Slots a task's rows take after its layout's fields."""
        return rows * (N_VARIABLES + 2)

    def set_gains(self, **gains: float) -> None:
        """Change gains by name (each subclass lists its own in :attr:`gain_names`)."""
        for key in gains:
            if key not in self.gain_names:
                raise QpwipeValueError(
                    f"task {self.name!r} has no gain {key!r}; valid gains: {list(self.gain_names)}"
                )
        for key, value in gains.items():
            setattr(self, key, nonnegative_float(f"{self.name}.{key}", value))

    def compute_qp_objective(
        self, terms: DynamicsTerms, state: RobotState, dt: float
    ) -> Objective:
        """This cycle's rows (advancing the task's integrators, if any), from its compiled
        law, or from :meth:`compute_jacobian` and :meth:`compute_target` with every row
        weighted by :attr:`weight`; ``dt`` is the control period [s]."""
        rows = type(self).rows_function
        if rows is not None:
            rows(self.buffer, terms.buffer, state.q, state.dq, state.f_ext, dt, self.A,
                 self.b, self.w)
        else:
            self.A[...] = self.compute_jacobian(terms, state)
            self.b[...] = self.compute_target(terms, state, dt)
            self.w[...] = self.weight
        return Objective(self.A, self.b, self.w)

    def compute_jacobian(self, terms: DynamicsTerms, state: RobotState) -> NDArray[np.float64]:
        """``A`` (rows, 8): the task's rows over ``x``, for a task without a compiled law."""
        raise NotImplementedError(
            f"{type(self).__name__} has no rows_function: implement compute_jacobian and "
            "compute_target (or compute_qp_objective)"
        )

    def compute_target(
        self, terms: DynamicsTerms, state: RobotState, dt: float
    ) -> NDArray[np.float64]:
        """``b`` (rows,): what ``A x`` should be, for a task without a compiled law."""
        raise NotImplementedError(
            f"{type(self).__name__} has no rows_function: implement compute_jacobian and "
            "compute_target (or compute_qp_objective)"
        )

    def residual(self, x: NDArray[np.float64]) -> float:
        """The error of the last cycle's rows at a QP solution ``x`` (see
        :func:`rows_residual`)."""
        return float(rows_residual(self.A, self.b, self.w, x))

    def reset(self) -> None:
        """Forget internal state (integrators); stateless tasks do nothing."""
