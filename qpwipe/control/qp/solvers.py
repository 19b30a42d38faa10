"""The controller's QP solver by name (:attr:`qpwipe.control.solver.SolverSettings.name`)."""

from __future__ import annotations

from qpwipe.control.qp.active_set_solver import ActiveSetSettings, ActiveSetSolver
from qpwipe.control.solver import SOLVER_NAMES, ProxQPSolver, QPSolver, SolverSettings
from qpwipe.errors import QpwipeValueError


def make_solver(settings: SolverSettings, n: int, n_in: int) -> QPSolver:
    """The solver ``settings.name`` names, for problems of ``n`` variables and ``n_in`` rows:
    proxsuite's dense solver (``"proxsuite"``) or the compiled dual active-set solver
    (``"active_set"``, with ``settings.max_iter`` and ``settings.warm_start``).

    Raises:
        QpwipeValueError: an unknown name (one of :data:`~qpwipe.control.solver.SOLVER_NAMES`).
    """
    if settings.name == "proxsuite":
        return ProxQPSolver(n, n_in, settings)
    if settings.name == "active_set":
        return ActiveSetSolver(n, n_in, ActiveSetSettings(
            max_iter=settings.max_iter, warm_start=settings.warm_start))
    raise QpwipeValueError(
        f"solver name must be one of {', '.join(map(repr, SOLVER_NAMES))}, got {settings.name!r}"
    )
