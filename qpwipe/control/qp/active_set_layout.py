"""The outcomes of the dual active-set solver (:mod:`qpwipe.control.qp.active_set`) and the
layout of its workspace (made by :func:`qpwipe.control.qp.active_set_solver.make_workspace`).

The workspace is one float64 array: a header of :data:`HEADER_SIZE` slots (the settings, the
last call's status, iteration count and active-set size, the offsets of the working arrays),
then the working arrays named in :data:`WORKING_ARRAYS`, at the offsets the header holds. A
solve allocates nothing; it reads its sizes and settings from the header and checks the
workspace's length against :data:`SIZE_SLOT` at every call.
"""

from __future__ import annotations

# The outcomes: a solve's returned status, also written to the header's STATUS_SLOT.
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
