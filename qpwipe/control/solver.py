"""The cycle's QP and its solution: one weighted QP per cycle, solved by proxsuite.

The cycle's problem is

    minimise    1/2 x^T H x + g^T x
    subject to  l <= C x <= u          (7 torque rows, then the rows of added limits)
                lb <= x <= ub          (box on ddq and f_n)

with ``H = sum_k A_k^T W_k A_k`` and ``g = -sum_k A_k^T W_k b_k`` over the tasks' rows
(:mod:`qpwipe.control.tasks.task`; :mod:`qpwipe.control.assembly` fills them). The
:class:`QPProblem` arrays are allocated once and overwritten; :class:`ProxQPSolver` builds one
proxsuite dense QP once and calls ``update`` + ``solve`` every cycle, warm-started from the
previous solution. :func:`solve_with_qpsolvers` solves the same problem through ``qpsolvers``
(any solver it has) for cross-checks.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import proxsuite
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, B, Layout, compiled
from qpwipe._validation import positive_float
from qpwipe.errors import QpwipeValueError


class SolveStatus(enum.Enum):
    """Outcome of one QP solve."""

    SOLVED = "solved"
    MAX_ITERATIONS = "max_iterations"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    DUAL_INFEASIBLE = "dual_infeasible"
    NOT_FINITE = "not_finite"
    NOT_RUN = "not_run"


_PROXQP_STATUS = {
    proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED: SolveStatus.SOLVED,
    proxsuite.proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED: SolveStatus.MAX_ITERATIONS,
    proxsuite.proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: (
        SolveStatus.PRIMAL_INFEASIBLE
    ),
    proxsuite.proxqp.QPSolverOutput.PROXQP_DUAL_INFEASIBLE: SolveStatus.DUAL_INFEASIBLE,
    proxsuite.proxqp.QPSolverOutput.PROXQP_NOT_RUN: SolveStatus.NOT_RUN,
}


_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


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


class QPProblem:
    """The cycle's QP in preallocated arrays (see the module docstring for the form).

    Args:
        n: Number of variables. n_in: number of two-sided inequality rows.
    """

    H: NDArray[np.float64]
    g: NDArray[np.float64]
    C: NDArray[np.float64]
    l: NDArray[np.float64]  # noqa: E741 - the usual name of the lower bound of C x
    u: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]

    def __init__(self, n: int, n_in: int) -> None:
        self.n = n
        self.n_in = n_in
        # All seven arrays are views of one buffer (the compiled assembly takes the buffer).
        self.layout = Layout(
            ("H", (n, n)), ("g", (n,)), ("C", (n_in, n)), ("l", (n_in,)), ("u", (n_in,)),
            ("lb", (n,)), ("ub", (n,)),
        )
        self.buffer = np.zeros(self.layout.size)
        for name, view in self.layout.views(self.buffer).items():
            setattr(self, name, view)

    def copy(self) -> QPProblem:
        """An independent copy (to keep a cycle's problem for inspection)."""
        other = QPProblem(self.n, self.n_in)
        for name in ("H", "g", "C", "l", "u", "lb", "ub"):
            np.copyto(getattr(other, name), getattr(self, name))
        return other

    def max_violation(self, x: NDArray[np.float64]) -> float:
        """Largest violation of the constraints at ``x`` (0 when feasible)."""
        Cx = self.C @ x
        return float(
            max(
                0.0,
                np.max(self.l - Cx),
                np.max(Cx - self.u),
                np.max(self.lb - x),
                np.max(x - self.ub),
            )
        )


SOLVER_NAMES = ("active_set", "proxsuite")
"""The controller's solvers by :attr:`SolverSettings.name`: the compiled dual active-set
solver (:class:`qpwipe.control.qp.ActiveSetSolver`, whose solve runs fused with the assembly
and the torque; the default: the whole step 2.5x faster at p50, README "Solvers") and
proxsuite's dense solver (:class:`ProxQPSolver`, the design's solver, cross-checked against
it in the tests)."""


@dataclass(slots=True)
class SolverSettings:
    """Which solver the controller uses, and its settings for the per-cycle solve.

    Attributes:
        name: ``"active_set"`` or ``"proxsuite"`` (:data:`SOLVER_NAMES`); the active-set
            solver reads ``max_iter`` and ``warm_start`` only (its tolerances are those of
            :class:`qpwipe.control.qp.ActiveSetSettings`; its solution is exact to
            rounding), the rest are proxsuite's.
        eps_abs: Absolute tolerance on the primal and dual residuals.
        eps_rel: Relative tolerance.
        max_iter: Iteration limit.
        rho: Proximal parameter (proxsuite's default is 1e-6).
        warm_start: Start from the previous solution (True) or from scratch.
        reinitialise: Call ``init`` (rebuild the problem) every cycle instead of ``update``, as
            TSID's proxsuite wrapper does; for comparison only.
    """

    name: str = "active_set"
    eps_abs: float = 1e-8
    eps_rel: float = 0.0
    max_iter: int = 200
    rho: float = 1e-7
    warm_start: bool = True
    reinitialise: bool = False

    def __post_init__(self) -> None:
        if self.name not in SOLVER_NAMES:
            raise QpwipeValueError(
                f"solver name must be one of {', '.join(map(repr, SOLVER_NAMES))}, "
                f"got {self.name!r}"
            )
        positive_float("eps_abs", self.eps_abs)
        if self.max_iter < 1:
            raise QpwipeValueError(f"max_iter must be >= 1, got {self.max_iter}")


@dataclass(slots=True)
class SolveResult:
    """One solve's outcome, overwritten every cycle.

    Attributes:
        status: :class:`SolveStatus`. iterations: solver iterations.
        solve_time_us: Wall time of update + solve [µs]. x: the solution (owned array).
    """

    status: SolveStatus = SolveStatus.NOT_RUN
    iterations: int = 0
    solve_time_us: float = 0.0
    x: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


class ProxQPSolver:
    """A proxsuite dense QP built once for problems of a fixed size, updated every cycle."""

    def __init__(self, n: int, n_in: int, settings: SolverSettings | None = None) -> None:
        self.settings = settings if settings is not None else SolverSettings()
        self.n = n
        self.n_in = n_in
        self._qp = proxsuite.proxqp.dense.QP(n, 0, n_in, True)
        s = self._qp.settings
        s.eps_abs = self.settings.eps_abs
        s.eps_rel = self.settings.eps_rel
        s.max_iter = self.settings.max_iter
        s.default_rho = self.settings.rho
        s.verbose = False
        s.compute_timings = False
        s.initial_guess = (
            proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            if self.settings.warm_start
            else proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        )
        self._initialised = False
        self._info: Any = None
        self._x_view: NDArray[np.float64] = np.zeros(n)
        self.result = SolveResult(x=np.zeros(n))

    def solve(self, problem: QPProblem, reinitialise: bool = False) -> SolveResult:
        """Solve ``problem``; ``reinitialise`` calls ``init`` instead of ``update`` (as TSID's
        proxsuite wrapper does every cycle), for comparison."""
        if problem.n != self.n or problem.n_in != self.n_in:
            raise QpwipeValueError(
                f"problem size (n={problem.n}, n_in={problem.n_in}) does not match the solver "
                f"(n={self.n}, n_in={self.n_in})"
            )
        start = time.perf_counter_ns()
        qp = self._qp
        if reinitialise or self.settings.reinitialise or not self._initialised:
            qp.init(
                problem.H, problem.g, None, None, problem.C, problem.l, problem.u,
                problem.lb, problem.ub,
            )
            self._initialised = True
            # proxsuite's results are views of its own memory: fetch them once per init
            self._info = qp.results.info
            self._x_view = qp.results.x
        else:
            qp.update(
                H=problem.H, g=problem.g, C=problem.C, l=problem.l, u=problem.u,
                l_box=problem.lb, u_box=problem.ub,
            )
        qp.solve()
        info = self._info
        result = self.result
        status = info.status
        if status == _SOLVED:
            result.status = SolveStatus.SOLVED
        else:
            result.status = _PROXQP_STATUS.get(status, SolveStatus.NOT_RUN)
        result.iterations = info.iter
        if not copy_finite(self._x_view, result.x) and result.status is SolveStatus.SOLVED:
            result.status = SolveStatus.NOT_FINITE
        result.solve_time_us = (time.perf_counter_ns() - start) * 1e-3
        return result


class QPSolver(Protocol):
    """What the controller needs of a solver: its size (``n`` variables, ``n_in`` inequality
    rows) and ``solve(problem) -> SolveResult``."""

    n: int
    n_in: int
    result: SolveResult

    def solve(self, problem: QPProblem, reinitialise: bool = False) -> SolveResult: ...


class QpsolversSolver:
    """Solves the cycle's QP through ``qpsolvers`` with any solver it has (no warm start: each
    call builds the solver's problem anew). Slower than :class:`ProxQPSolver`; for cross-checks
    and for users who want another solver."""

    def __init__(self, n: int, n_in: int, solver: str = "proxqp") -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise QpwipeValueError(
                f"solver {solver!r} is not available; qpsolvers has {qpsolvers.available_solvers}"
            )
        self.solver = solver
        self.n = n
        self.n_in = n_in
        self.result = SolveResult(x=np.zeros(n))
        self._G = np.zeros((2 * n_in, n))
        self._h = np.zeros(2 * n_in)

    def solve(self, problem: QPProblem, reinitialise: bool = False) -> SolveResult:
        """Solve ``problem`` with the named solver (``G = [C; -C]``, ``h = [u; -l]``)."""
        import qpsolvers

        start = time.perf_counter_ns()
        n_in = self.n_in
        self._G[:n_in] = problem.C
        np.negative(problem.C, out=self._G[n_in:])
        self._h[:n_in] = problem.u
        np.negative(problem.l, out=self._h[n_in:])
        qp = qpsolvers.Problem(P=problem.H, q=problem.g, G=self._G, h=self._h,
                               lb=problem.lb, ub=problem.ub)
        solution = qpsolvers.solve_problem(qp, solver=self.solver)
        result = self.result
        if solution.found and solution.x is not None and np.all(np.isfinite(solution.x)):
            result.status = SolveStatus.SOLVED
            np.copyto(result.x, solution.x)
        else:
            result.status = SolveStatus.PRIMAL_INFEASIBLE
        result.iterations = 0
        result.solve_time_us = (time.perf_counter_ns() - start) * 1e-3
        return result


def solve_with_qpsolvers(
    problem: QPProblem, solver: str = "proxqp", **solver_options: Any
) -> NDArray[np.float64]:
    """Solve ``problem`` with ``qpsolvers`` and the named solver; return x.

    ``solver_options`` go to the solver (e.g. ``eps_abs=1e-12`` for proxqp).

    The two-sided rows become ``G x <= h`` with ``G = [C; -C]`` and ``h = [u; -l]``.

    Raises:
        QpwipeValueError: the solver is unknown to qpsolvers or found no solution.
    """
    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        raise QpwipeValueError(
            f"solver {solver!r} is not available; qpsolvers has {qpsolvers.available_solvers}"
        )
    qp = qpsolvers.Problem(
        P=problem.H,
        q=problem.g,
        G=np.vstack([problem.C, -problem.C]),
        h=np.concatenate([problem.u, -problem.l]),
        lb=problem.lb,
        ub=problem.ub,
    )
    solution = qpsolvers.solve_problem(qp, solver=solver, **solver_options)
    if not solution.found or solution.x is None:
        raise QpwipeValueError(f"qpsolvers/{solver} found no solution")
    return np.asarray(solution.x, dtype=np.float64)
