"""Real-time QP solvers for the controller's problem class (small, dense, strictly convex, with
two-sided rows and a box): :mod:`~qpwipe.control.qp.active_set`, a dual active-set solver
compiled with numba, and :class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver`, its
Python face with :class:`~qpwipe.control.solver.ProxQPSolver`'s interface.

From compiled code (a fused control step), allocate a workspace once and call the entry point
every cycle::

    workspace = make_workspace(8, 7)                       # once, in Python
    status = active_set.solve_packed(problem_buffer, x, workspace)   # in the compiled step
    # or active_set.solve_into(H, g, C, l, u, lb, ub, x, workspace)
    # status == active_set.SOLVED: x holds [ddq; f_n]; the multipliers are in the workspace
"""

from qpwipe.control.qp.active_set_solver import (
    ActiveSetSettings,
    ActiveSetSolver,
    make_workspace,
    workspace_layout,
)

__all__ = ["ActiveSetSettings", "ActiveSetSolver", "make_workspace", "workspace_layout"]
