"""The controller's step after Pinocchio in one compiled call: assembly, active-set solve and
torque (:func:`fused_step`), for a controller whose solver is the
:class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver`.

The call does what :meth:`~qpwipe.control.controller.Controller.step` does between
``computeAllTerms`` and the diagnostics: :func:`qpwipe.control._kernels.assemble` (the tool
terms and the QP), :func:`qpwipe.control.qp.active_set.solve_packed` (the solve, warm-started)
and, when it solved, :func:`qpwipe.control._kernels.finish` (the torque, the command, the
residuals and the active-bound flags), each unchanged, so the fused step gives the controller
the same QP, solution and torque as the three calls one after another.

It takes four arguments: the state's ``q``, ``dq``, ``f_ext`` and one int64 table of the
addresses of every other array it reads and writes (Pinocchio's data, the controller's
buffers, the solver's workspace), written once by :class:`FusedStep`. numba's dispatcher
spends about 0.1 µs on each array argument, more when the array objects are out of the
cache after a millisecond of other work; the three calls with their 19 array arguments
spent 3-4 µs there. The arrays' memory never moves (Pinocchio's data keeps its matrices for
its lifetime, the controller writes its buffers in place), and :class:`FusedStep` holds a
reference to each, so the addresses stay valid as long as the table is used through it.
"""

from __future__ import annotations

import contextlib
import hashlib
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import carray, farray, types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from qpwipe._compiled import IR1, R1, I, compiled
from qpwipe.control import _kernels
from qpwipe.control._kernels import COMMAND, NX, PARAMS, PROBLEM, WORK
from qpwipe.control.qp import active_set
from qpwipe.control.qp.active_set_solver import STATUS, ActiveSetSolver
from qpwipe.control.solver import SolveResult
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import TERMS, N

if TYPE_CHECKING:
    from qpwipe.control.controller import Controller
    from qpwipe.robot.state import RobotState

# The address table's slots.
(M_UPPER, NLE, GRAVITY, J_WORLD, OR_JOINT, OP_JOINT, V_JOINT, A_JOINT, TERMS_SLOT, PARAMS_SLOT,
 PROBLEM_SLOT, WORK_SLOT, X_SLOT, WORKSPACE_SLOT, COMMAND_SLOT, ACTIVE_SLOT,
 WORKSPACE_SIZE_SLOT) = range(17)
TABLE_SIZE = 17
_TERMS_SIZE, _PARAMS_SIZE, _PROBLEM_SIZE, _WORK_SIZE, _COMMAND_SIZE = (
    TERMS.size, PARAMS.size, PROBLEM.size, WORK.size, COMMAND.size
)
# Pinocchio's arrays (Fortran order: Eigen's column-major matrices) as (slot, shape).
_PINOCCHIO_SHAPES = ((M_UPPER, (N, N)), (NLE, (N,)), (GRAVITY, (N,)), (J_WORLD, (6, N)),
                     (OR_JOINT, (3, 3)), (OP_JOINT, (3,)), (V_JOINT, (6,)), (A_JOINT, (6,)))


@intrinsic
def _pointer(typingctx, address):  # type: ignore[no-untyped-def]  # pragma: no cover
    """An int64 address as numba's ``void*`` (for :func:`numba.carray`; numba has no public
    conversion)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


_address: Any = _pointer
""":func:`_pointer` as the type checker may call it (numba's intrinsic takes its typing context
itself)."""


@compiled(I(R1, R1, R1, IR1))
def fused_step(q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
               table: np.ndarray) -> int:  # pragma: no cover - compiled
    """``assemble``, ``solve_packed`` and, when solved, ``finish`` on the arrays at
    ``table``'s addresses (see :class:`FusedStep`); returns the solve's status
    (:data:`qpwipe.control.qp.active_set.SOLVED`, ...)."""
    if q.shape[0] != N or dq.shape[0] != N or f_ext.shape[0] != 6 or table.shape[0] != TABLE_SIZE:
        raise ValueError("fused_step needs q, dq (7,), f_ext (6,) and the address table")
    f8 = np.float64
    M_upper = farray(_address(table[M_UPPER]), (N, N), f8)
    nle = carray(_address(table[NLE]), (N,), f8)
    grav = carray(_address(table[GRAVITY]), (N,), f8)
    J_world = farray(_address(table[J_WORLD]), (6, N), f8)
    oR_joint = farray(_address(table[OR_JOINT]), (3, 3), f8)
    op_joint = carray(_address(table[OP_JOINT]), (3,), f8)
    v_joint = carray(_address(table[V_JOINT]), (6,), f8)
    a_joint = carray(_address(table[A_JOINT]), (6,), f8)
    terms = carray(_address(table[TERMS_SLOT]), (_TERMS_SIZE,), f8)
    params = carray(_address(table[PARAMS_SLOT]), (_PARAMS_SIZE,), f8)
    problem = carray(_address(table[PROBLEM_SLOT]), (_PROBLEM_SIZE,), f8)
    work = carray(_address(table[WORK_SLOT]), (_WORK_SIZE,), f8)
    x = carray(_address(table[X_SLOT]), (NX,), f8)
    workspace = carray(_address(table[WORKSPACE_SLOT]), (table[WORKSPACE_SIZE_SLOT],), f8)
    command = carray(_address(table[COMMAND_SLOT]), (_COMMAND_SIZE,), f8)
    active = carray(_address(table[ACTIVE_SLOT]), (4, N), np.bool_)
    _kernels.assemble(q, dq, f_ext, M_upper, nle, grav, J_world, oR_joint, op_joint, v_joint,
                      a_joint, terms, params, problem, work)
    status = active_set.solve_packed(problem, x, workspace)
    if status == active_set.SOLVED:
        _kernels.finish(x, params, problem, work, terms, command, active)
    return status


def _check_buffer(name: str, array: NDArray[Any], dtype: type, shape: tuple[int, ...],
                  order: str) -> int:
    """``array``'s address after checking that it is what :func:`fused_step` reads there."""
    contiguous = array.flags.f_contiguous if order == "F" else array.flags.c_contiguous
    if array.dtype != dtype or array.shape != shape or not contiguous or not array.flags.writeable:
        raise QpwipeValueError(
            f"FusedStep: {name} must be a writable {order}-contiguous {np.dtype(dtype).name} "
            f"array of shape {shape}, got {array.dtype.name} {array.shape} "
            f"(C {array.flags.c_contiguous}, F {array.flags.f_contiguous})"
        )
    return int(array.ctypes.data)


class FusedStep:
    """The address table of one controller and its active-set solver, and the call.

    Built by the controller when its solver is an
    :class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver`; holds a reference to every
    array of the table (and to the controller's Pinocchio data), so their memory outlives it.

    Raises:
        QpwipeValueError: an array is not of the dtype, shape and order the compiled step
            reads (a Pinocchio build that returns copies or another layout, a solver of
            another size).
    """

    __slots__ = ("_arrays", "_data", "solver", "table")

    def __init__(self, controller: Controller, solver: ActiveSetSolver) -> None:
        if solver.n != NX or solver.n_in != N:
            raise QpwipeValueError(
                f"FusedStep: the solver is for n={solver.n}, n_in={solver.n_in}; the "
                f"controller's QP has n={NX}, n_in={N}"
            )
        terms = controller.terms
        views = terms.pinocchio_views
        if any(view.flags.owndata for view in views):
            raise QpwipeValueError("FusedStep: Pinocchio's arrays are copies, not views")
        table = np.zeros(TABLE_SIZE, dtype=np.int64)
        arrays: list[NDArray[Any]] = []
        names = ("data.M", "data.nle", "data.g", "data.J", "oMi.rotation", "oMi.translation",
                 "v.vector", "a.vector")
        for (slot, shape), view, name in zip(_PINOCCHIO_SHAPES, views, names, strict=True):
            table[slot] = _check_buffer(name, view, np.float64, shape, "F" if len(shape) == 2
                                        else "C")
            arrays.append(view)
        owned = (
            (TERMS_SLOT, "terms.buffer", terms.buffer, np.float64, (_TERMS_SIZE,)),
            (PARAMS_SLOT, "params", controller._params, np.float64, (_PARAMS_SIZE,)),
            (PROBLEM_SLOT, "problem.buffer", controller.problem.buffer, np.float64,
             (_PROBLEM_SIZE,)),
            (WORK_SLOT, "work", controller._work, np.float64, (_WORK_SIZE,)),
            (X_SLOT, "solver.result.x", solver.result.x, np.float64, (NX,)),
            (WORKSPACE_SLOT, "solver.workspace", solver.workspace, np.float64,
             solver.workspace.shape),
            (COMMAND_SLOT, "command", controller._command_buffer, np.float64,
             (_COMMAND_SIZE,)),
            (ACTIVE_SLOT, "active", controller._active, np.bool_, (4, N)),
        )
        for slot, name, array, dtype, shape in owned:
            table[slot] = _check_buffer(name, array, dtype, shape, "C")
            arrays.append(array)
        table[WORKSPACE_SIZE_SLOT] = solver.workspace.shape[0]
        table.setflags(write=False)
        self.table = table
        """The addresses :func:`fused_step` reads its arrays at (read-only)."""
        self.solver = solver
        """The solver whose workspace and solution the table holds."""
        self._arrays = tuple(arrays)
        self._data = terms.data

    def step(self, state: RobotState) -> SolveResult:
        """Assemble, solve and (when solved) finish this cycle after ``computeAllTerms`` at
        ``state``; the solver's ``result`` with its status, iterations and the call's time
        [µs] (the assembly and the torque included)."""
        start = time.perf_counter_ns()
        code = fused_step(state.q, state.dq, state.f_ext, self.table)
        result = self.solver.result
        result.status = STATUS[code]
        result.iterations = int(self.solver.workspace[active_set.ITERATIONS_SLOT])
        result.solve_time_us = (time.perf_counter_ns() - start) * 1e-3
        return result


def _dependencies_stamp() -> str:
    """A hash of the sources :func:`fused_step`'s compiled code is built from."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for relative in ("control/_kernels.py", "control/qp/active_set.py", "robot/dynamics.py",
                     "robot/rotations.py", "_compiled.py"):
        digest.update((root / relative).read_bytes())
    return digest.hexdigest()


def _refresh_stale_cache() -> None:
    """Recompile :func:`fused_step` when it was loaded from numba's cache built against other
    sources of the functions it calls: numba checks a cached function against its own file
    only, and ``fused_step`` carries compiled copies of ``assemble``, ``solve_packed`` and
    ``finish``. The stamp of the sources it was compiled from is kept beside numba's cache."""
    stamp = _dependencies_stamp()
    stats = fused_step.stats
    stamp_file = Path(stats.cache_path) / "fused_step.sources.sha256"
    try:
        fresh = stamp_file.read_text() == stamp
    except OSError:
        fresh = False
    if any(stats.cache_hits.values()) and not fresh:
        fused_step.recompile()
    if not fresh:
        with contextlib.suppress(OSError):  # read-only: recompiled at each import, still right
            stamp_file.write_text(stamp)


_refresh_stale_cache()
