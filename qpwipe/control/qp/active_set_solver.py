"""The dual active-set solver of :mod:`qpwipe.control.qp.active_set` behind the controller's
solver interface: ``ActiveSetSolver(n, n_in).solve(problem) -> SolveResult``, like
:class:`~qpwipe.control.solver.ProxQPSolver`.

:func:`make_workspace` lays out the one float64 array the compiled solver works in (settings,
the last call's outcome and active set, every working array); a compiled caller (a fused
control step) allocates one with it and calls :func:`~qpwipe.control.qp.active_set.solve_into`
or :func:`~qpwipe.control.qp.active_set.solve_packed` itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import Layout
from qpwipe._validation import positive_float
from qpwipe.control.qp import active_set
from qpwipe.control.solver import QPProblem, SolveResult, SolveStatus
from qpwipe.errors import QpwipeValueError

PACKED_ORDER = ("H", "g", "C", "l", "u", "lb", "ub")
"""The arrays of a :class:`~qpwipe.control.solver.QPProblem` buffer, in the order
:func:`~qpwipe.control.qp.active_set.solve_packed` reads them."""

STATUS = {
    active_set.SOLVED: SolveStatus.SOLVED,
    active_set.MAX_ITERATIONS: SolveStatus.MAX_ITERATIONS,
    active_set.PRIMAL_INFEASIBLE: SolveStatus.PRIMAL_INFEASIBLE,
    # H not positive definite: outside the problem class; the cost may be unbounded below
    active_set.NOT_CONVEX: SolveStatus.DUAL_INFEASIBLE,
    active_set.NOT_FINITE: SolveStatus.NOT_FINITE,
    active_set.BAD_WORKSPACE: SolveStatus.NOT_RUN,
}
"""The compiled solver's status codes as :class:`~qpwipe.control.solver.SolveStatus`."""


@dataclass(slots=True)
class ActiveSetSettings:
    """Settings of the dual active-set solver.

    Attributes:
        max_iter: Most constraint additions and removals in one solve.
        primal_tolerance: Largest constraint violation accepted at the solution, in each
            constraint's own unit (N m for the controller's torque rows, rad/s^2 and N for its
            box); the solution is otherwise exact to rounding.
        dependence_tolerance: A constraint whose normal (in the Cholesky-scaled variables)
            keeps less than this fraction of its length outside the active normals' span
            counts as linearly dependent on them.
        warm_start: Start from the previous solve's active set (True) or from the
            unconstrained minimum.
    """

    max_iter: int = 100
    primal_tolerance: float = 1e-9
    dependence_tolerance: float = 1e-10
    warm_start: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) \
                or self.max_iter < 1:
            raise QpwipeValueError(f"max_iter must be an int >= 1, got {self.max_iter!r}")
        positive_float("primal_tolerance", self.primal_tolerance)
        positive_float("dependence_tolerance", self.dependence_tolerance)


def workspace_layout(n: int, n_in: int) -> Layout:
    """The workspace's layout for ``n`` variables and ``n_in`` rows (the header first)."""
    m = n + n_in
    shapes = {
        "L": (n, n), "inverse": (n,), "J": (n, n), "R": (n, n), "x0": (n,), "x": (n,),
        "d": (n,), "r": (n,), "v": (n,),
        "lam": (n,), "active": (n,), "previous": (n,), "side": (m,), "dual": (m,),
    }
    return Layout(("header", (active_set.HEADER_SIZE,)),
                  *((name, shapes[name]) for name in active_set.WORKING_ARRAYS))


def make_workspace(n: int, n_in: int, settings: ActiveSetSettings | None = None
                   ) -> NDArray[np.float64]:
    """A workspace for problems of ``n`` variables and ``n_in`` rows, with ``settings``.

    Raises:
        QpwipeValueError: ``n < 1`` or ``n_in < 0``.
    """
    if n < 1 or n_in < 0:
        raise QpwipeValueError(f"make_workspace needs n >= 1 and n_in >= 0, got {n}, {n_in}")
    settings = settings if settings is not None else ActiveSetSettings()
    layout = workspace_layout(n, n_in)
    workspace = np.zeros(layout.size)
    workspace[active_set.N_SLOT] = n
    workspace[active_set.N_IN_SLOT] = n_in
    workspace[active_set.MAX_ITER_SLOT] = settings.max_iter
    workspace[active_set.PRIMAL_TOL_SLOT] = settings.primal_tolerance
    workspace[active_set.DEPENDENCE_TOL_SLOT] = settings.dependence_tolerance
    workspace[active_set.WARM_START_SLOT] = 1.0 if settings.warm_start else 0.0
    workspace[active_set.STATUS_SLOT] = active_set.BAD_WORKSPACE  # not run yet
    workspace[active_set.SIZE_SLOT] = layout.size
    for j, name in enumerate(active_set.WORKING_ARRAYS):
        workspace[active_set.OFFSETS_SLOT + j] = layout.offsets[name]
    return workspace


class ActiveSetSolver:
    """The compiled dual active-set solver for problems of a fixed size, warm-started from
    the previous solve's active set (see :mod:`qpwipe.control.qp.active_set`).

    Attributes:
        result: The last solve's :class:`~qpwipe.control.solver.SolveResult` (overwritten).
        workspace: The compiled solver's workspace (:func:`make_workspace`).
        dual_rows: Multipliers of the rows ``l <= C x <= u`` at the last solution (n_in,),
            > 0 on an active upper side, < 0 on a lower one (``H x + g + C^T y + z = 0``).
        dual_box: Multipliers of the box ``lb <= x <= ub`` (n,), same convention.
    """

    def __init__(self, n: int, n_in: int, settings: ActiveSetSettings | None = None) -> None:
        offsets = QPProblem(n, n_in).layout.offsets
        if sorted(offsets, key=offsets.__getitem__) != list(PACKED_ORDER):
            raise QpwipeValueError(  # solve_packed reads the buffer in this order
                f"QPProblem's buffer holds {sorted(offsets, key=offsets.__getitem__)}, "
                f"solve_packed expects {list(PACKED_ORDER)}"
            )
        self.settings = settings if settings is not None else ActiveSetSettings()
        self.n = n
        self.n_in = n_in
        self.workspace = make_workspace(n, n_in, self.settings)
        views = workspace_layout(n, n_in).views(self.workspace)
        self.dual_rows = views["dual"][:n_in]
        self.dual_box = views["dual"][n_in:]
        self._active = views["active"]
        self.result = SolveResult(x=np.zeros(n))

    def solve(self, problem: QPProblem, reinitialise: bool = False) -> SolveResult:
        """Solve ``problem``; ``reinitialise`` starts from the unconstrained minimum instead of
        the previous active set. When the status is not SOLVED, ``result.x`` holds the last
        iterate (MAX_ITERATIONS) or the previous solution (the other failures)."""
        if problem.n != self.n or problem.n_in != self.n_in:
            raise QpwipeValueError(
                f"problem size (n={problem.n}, n_in={problem.n_in}) does not match the solver "
                f"(n={self.n}, n_in={self.n_in})"
            )
        start = time.perf_counter_ns()
        workspace = self.workspace
        if reinitialise:
            workspace[active_set.N_ACTIVE_SLOT] = 0.0
        code = active_set.solve_packed(problem.buffer, self.result.x, workspace)
        result = self.result
        result.status = STATUS[code]
        result.iterations = int(workspace[active_set.ITERATIONS_SLOT])
        result.solve_time_us = (time.perf_counter_ns() - start) * 1e-3
        return result

    def set_active_set(self, constraints: list[tuple[int, int]]) -> None:
        """Start the next solve from these constraints as ``(index, side)`` (see
        :attr:`active_set`); each is kept only if it fits the next problem (a bounded side, a
        normal independent of those before it, a non-negative multiplier). No effect with
        ``warm_start`` off.

        Raises:
            QpwipeValueError: more than n constraints, an index out of range, a side not
                +1 or -1, or the same constraint twice.
        """
        if len(constraints) > self.n:
            raise QpwipeValueError(
                f"set_active_set: at most n={self.n} constraints, got {len(constraints)}"
            )
        seen: set[int] = set()
        for index, side in constraints:
            if not 0 <= index < self.n + self.n_in or side not in (1, -1) or index in seen:
                raise QpwipeValueError(
                    f"set_active_set: ({index}, {side}) is not a new (index in "
                    f"[0, {self.n + self.n_in}), side +1 or -1)"
                )
            seen.add(index)
        self._active[:] = 0.0
        for j, (index, side) in enumerate(constraints):
            self._active[j] = side * (index + 1)
        self.workspace[active_set.N_ACTIVE_SLOT] = len(constraints)

    @property
    def active_set(self) -> list[tuple[int, int]]:
        """The last solution's active constraints as ``(index, side)``: index < n_in a row of
        C, else the box of variable ``index - n_in``; side +1 upper, -1 lower."""
        count = int(self.workspace[active_set.N_ACTIVE_SLOT])
        return [(int(abs(code)) - 1, 1 if code > 0 else -1)
                for code in self._active[:count]]
