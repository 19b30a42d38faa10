"""The controller's step after Pinocchio in one compiled call: assembly, active-set solve and
torque (:func:`fused_step`), for a controller whose solver is the
:class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver`.

The call does what :meth:`~qpwipe.control.controller.Controller.step` does between
``computeAllTerms`` and the diagnostics for the built-in parts:
:func:`qpwipe.control.assembly.assemble` (the tool terms and the QP),
:func:`qpwipe.control.qp.active_set.solve_packed` (the solve, warm-started) and, when it
solved, :func:`qpwipe.control.assembly.finish` (the torque, the command, the residuals and the
active-bound flags), each unchanged, so the fused step gives the controller the same QP,
solution and torque as the three calls one after another. The compiled laws of the tasks and
limits added to the controller run in the same call, between the assembly and the solve, in
the order of :func:`qpwipe.control.added.assemble_added` (tasks, then limits), called by
address (:func:`qpwipe.control._jit.call_law`): a task of your own with a compiled law costs
one indirect call, not the dispatcher's argument handling. A controller with an added part
that has no compiled law (a Python task or limit) steps through the three calls instead, its
rows assembled in between.

It takes four arguments: the state's ``q``, ``dq``, ``f_ext`` and one int64 table of the
addresses of every other array it reads and writes (Pinocchio's addresses, the controller's
buffers, the solver's workspace, each added part's law, buffer and rows), written once by
:class:`FusedStep`. numba's dispatcher
spends about 0.1 µs on each array argument, more when the array objects are out of the cache
after a millisecond of other work. The arrays' memory never moves (the controller writes its
buffers in place; a controller that resizes its QP builds a new :class:`FusedStep`), and
:class:`FusedStep` holds a reference to each, so the addresses stay valid as long as the table
is used through it. Compiled with :func:`qpwipe.control._jit.compiled`, whose cache follows
the functions it calls.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numba import carray, types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from qpwipe._compiled import IR1, R1, F, I
from qpwipe.control import assembly
from qpwipe.control._jit import call_law, compiled, law_address
from qpwipe.control.assembly import CORE, NX, PARTS
from qpwipe.control.qp import active_set
from qpwipe.control.qp.active_set_solver import STATUS, ActiveSetSolver
from qpwipe.control.solver import SolveResult
from qpwipe.control.torque_map import COMMAND
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import TERMS, N
from qpwipe.robot.state_check import STATE_OK, check_state

if TYPE_CHECKING:
    from qpwipe.control.added import AddedLimit, AddedTask
    from qpwipe.control.solver import QPProblem
    from qpwipe.robot.dynamics import DynamicsTerms
    from qpwipe.robot.state import RobotState
    from qpwipe.robot.state_check import StateChecker


class FusedOwner(Protocol):
    """What :class:`FusedStep` reads from the controller it steps (a
    :class:`~qpwipe.control.controller.Controller`; a protocol, so this module does not
    import the controller that imports it)."""

    @property
    def problem(self) -> QPProblem: ...
    @property
    def terms(self) -> DynamicsTerms: ...
    @property
    def parts_buffer(self) -> NDArray[np.float64]: ...
    @property
    def _command_buffer(self) -> NDArray[np.float64]: ...
    @property
    def _active(self) -> NDArray[np.bool_]: ...
    @property
    def _extra_tasks(self) -> list[AddedTask]: ...
    @property
    def _limit_rows(self) -> list[AddedLimit]: ...
    @property
    def _state_checker(self) -> StateChecker: ...

# The address table's slots, then PART_SLOTS for each added part.
(PINOCCHIO_SLOT, TERMS_SLOT, PARTS_SLOT, PROBLEM_SLOT, PROBLEM_SIZE_SLOT, X_SLOT,
 WORKSPACE_SLOT, WORKSPACE_SIZE_SLOT, COMMAND_SLOT, ACTIVE_SLOT, Q_LOW_SLOT, Q_HIGH_SLOT,
 ADDED_SLOT) = range(13)
TABLE_SIZE = 13
STATE_REJECTED = -1
"""What :func:`fused_step` returns for a state the controller's state check refuses (NaN/inf,
a joint beyond its limit): nothing of the controller's is written then."""
# An added part's slots: task or limit, its law's address, its buffer and size, its rows'
# count and the addresses of its A, b, w (a task's own) or C, l, u (a limit's rows of the QP).
(PART_KIND, PART_LAW, PART_BUFFER, PART_BUFFER_SIZE, PART_ROWS, PART_A, PART_B,
 PART_W) = range(8)
PART_SLOTS = 8
TASK_PART, LIMIT_PART = 0, 1
_TERMS_SIZE, _PARTS_SIZE, _COMMAND_SIZE = TERMS.size, PARTS.size, COMMAND.size
_DT = PARTS.offsets["core"] + CORE.offsets["dt"]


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


@compiled(I(R1, R1, R1, F, IR1))
def fused_step(q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray, t: float,
               table: np.ndarray) -> int:  # pragma: no cover - compiled
    """The state check (:func:`qpwipe.robot.state_check.check_state` of ``q``, ``dq``,
    ``f_ext`` and the time ``t`` [s]), then ``assemble``, the added laws, ``solve_packed``
    and, when solved, ``finish`` on the arrays at ``table``'s addresses (see
    :class:`FusedStep`); returns :data:`STATE_REJECTED` or the solve's status
    (:data:`qpwipe.control.qp.active_set.SOLVED`, ...)."""
    if (q.shape[0] != N or dq.shape[0] != N or f_ext.shape[0] != 6
            or table.shape[0] < TABLE_SIZE
            or table.shape[0] != TABLE_SIZE + PART_SLOTS * table[ADDED_SLOT]):
        raise ValueError("fused_step needs q, dq (7,), f_ext (6,) and the address table")
    f8 = np.float64
    pinocchio = carray(_address(table[PINOCCHIO_SLOT]), (8,), np.int64)
    terms = carray(_address(table[TERMS_SLOT]), (_TERMS_SIZE,), f8)
    parts = carray(_address(table[PARTS_SLOT]), (_PARTS_SIZE,), f8)
    problem = carray(_address(table[PROBLEM_SLOT]), (table[PROBLEM_SIZE_SLOT],), f8)
    x = carray(_address(table[X_SLOT]), (NX,), f8)
    workspace = carray(_address(table[WORKSPACE_SLOT]), (table[WORKSPACE_SIZE_SLOT],), f8)
    command = carray(_address(table[COMMAND_SLOT]), (_COMMAND_SIZE,), f8)
    active = carray(_address(table[ACTIVE_SLOT]), (4, N), np.bool_)
    q_low = carray(_address(table[Q_LOW_SLOT]), (N,), f8)
    q_high = carray(_address(table[Q_HIGH_SLOT]), (N,), f8)
    if check_state(q, dq, f_ext, q_low, q_high, t) != STATE_OK:
        return STATE_REJECTED
    assembly.assemble(q, dq, f_ext, pinocchio, terms, parts, problem)
    dt = parts[_DT]
    for k in range(table[ADDED_SLOT]):
        part = table[TABLE_SIZE + k * PART_SLOTS:TABLE_SIZE + (k + 1) * PART_SLOTS]
        rows = part[PART_ROWS]
        buffer = carray(_address(part[PART_BUFFER]), (part[PART_BUFFER_SIZE],), f8)
        A = carray(_address(part[PART_A]), (rows, NX), f8)
        b = carray(_address(part[PART_B]), (rows,), f8)
        w = carray(_address(part[PART_W]), (rows,), f8)
        call_law(part[PART_LAW], buffer, terms, q, dq, f_ext, dt, A, b, w)
        if part[PART_KIND] == TASK_PART:
            assembly.add_objective(problem, A, b, w)
    status = active_set.solve_packed(problem, x, workspace)
    if status == active_set.SOLVED:
        assembly.finish(x, parts, problem, terms, command, active)
    return status


def _check_buffer(name: str, array: NDArray[Any], dtype: type,
                  shape: tuple[int, ...]) -> int:
    """``array``'s address after checking that it is what :func:`fused_step` reads there (a
    C-contiguous array of this dtype and shape)."""
    if array.dtype != dtype or array.shape != shape or not array.flags.c_contiguous:
        raise QpwipeValueError(
            f"FusedStep: {name} must be a C-contiguous {np.dtype(dtype).name} array of shape "
            f"{shape}, got {array.dtype.name} {array.shape} (C {array.flags.c_contiguous})"
        )
    return int(array.ctypes.data)


class FusedStep:
    """The address table of one controller, its QP and its active-set solver, and the call.

    Built by the controller when its solver is an
    :class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver` and every added part has a
    compiled law (again when it resizes its QP or adds or removes a part); holds a reference
    to every array and law of the table, so their memory outlives it.

    Raises:
        QpwipeValueError: an array is not of the dtype, shape and order the compiled step
            reads, an added part has no compiled law, or the solver is not of the
            controller's QP's size.
    """

    __slots__ = ("_arrays", "problem", "solver", "table")

    def __init__(self, controller: FusedOwner, solver: ActiveSetSolver) -> None:
        problem = controller.problem
        if solver.n != NX or solver.n_in != problem.n_in:
            raise QpwipeValueError(
                f"FusedStep: the solver is for n={solver.n}, n_in={solver.n_in}; the "
                f"controller's QP has n={NX}, n_in={problem.n_in}"
            )
        terms = controller.terms
        table = np.zeros(TABLE_SIZE, dtype=np.int64)
        owned = (
            (PINOCCHIO_SLOT, "terms.pinocchio_addresses", terms.pinocchio_addresses, np.int64,
             (8,)),
            (TERMS_SLOT, "terms.buffer", terms.buffer, np.float64, (_TERMS_SIZE,)),
            (PARTS_SLOT, "parts_buffer", controller.parts_buffer, np.float64, (_PARTS_SIZE,)),
            (PROBLEM_SLOT, "problem.buffer", problem.buffer, np.float64, problem.buffer.shape),
            (X_SLOT, "solver.result.x", solver.result.x, np.float64, (NX,)),
            (WORKSPACE_SLOT, "solver.workspace", solver.workspace, np.float64,
             solver.workspace.shape),
            (COMMAND_SLOT, "command", controller._command_buffer, np.float64,
             (_COMMAND_SIZE,)),
            (ACTIVE_SLOT, "active", controller._active, np.bool_, (4, N)),
            (Q_LOW_SLOT, "state check's q_low", controller._state_checker.q_low, np.float64,
             (N,)),
            (Q_HIGH_SLOT, "state check's q_high", controller._state_checker.q_high,
             np.float64, (N,)),
        )
        for slot, name, array, dtype, shape in owned:
            table[slot] = _check_buffer(name, array, dtype, shape)
        table[PROBLEM_SIZE_SLOT] = problem.buffer.shape[0]
        table[WORKSPACE_SIZE_SLOT] = solver.workspace.shape[0]
        added: list[tuple[int, Any, Any, tuple[NDArray[np.float64], ...]]] = [
            (TASK_PART, task, law, (task.A, task.b, task.w))
            for task, law in controller._extra_tasks]
        added += [(LIMIT_PART, limit, law, views) for limit, law, views in controller._limit_rows]
        table[ADDED_SLOT] = len(added)
        kept: list[Any] = [entry[2] for entry in owned]
        for kind, part, law, (A, b, w) in added:
            if law is None:
                raise QpwipeValueError(
                    f"FusedStep: {part.name!r} has no compiled law; a controller with a "
                    "Python part steps without the fused call"
                )
            rows = A.shape[0]
            slots = np.zeros(PART_SLOTS, dtype=np.int64)
            slots[PART_KIND], slots[PART_LAW], slots[PART_ROWS] = kind, law_address(law), rows
            slots[PART_BUFFER] = _check_buffer(f"{part.name}.buffer", part.buffer, np.float64,
                                               part.buffer.shape)
            slots[PART_BUFFER_SIZE] = part.buffer.shape[0]
            for slot, what, array, shape in ((PART_A, "A", A, (rows, NX)),
                                             (PART_B, "b", b, (rows,)),
                                             (PART_W, "w", w, (rows,))):
                slots[slot] = _check_buffer(f"{part.name}.{what}", array, np.float64, shape)
            table = np.concatenate((table, slots))
            kept += [law, part.buffer, A, b, w]
        table.setflags(write=False)
        self.table = table
        """The addresses :func:`fused_step` reads its arrays and added laws at (read-only)."""
        self.solver = solver
        """The solver whose workspace and solution the table holds."""
        self.problem = problem
        """The QP whose buffer the table holds."""
        self._arrays = tuple(kept)

    def step(self, state: RobotState) -> SolveResult | None:
        """Check ``state``, assemble, solve and (when solved) finish this cycle after
        ``computeAllTerms`` at ``state``: the solver's ``result`` with its status, iterations
        and the call's time [µs] (the check, the assembly and the torque included), or None
        when the state check refuses ``state`` (the caller names why). A ``TypeError`` for
        arrays of another dtype or layout, or a time that is not a number."""
        start = time.perf_counter_ns()
        code = fused_step(state.q, state.dq, state.f_ext, state.t, self.table)
        if code == STATE_REJECTED:
            return None
        result = self.solver.result
        result.status = STATUS[code]
        result.iterations = int(self.solver.workspace[active_set.ITERATIONS_SLOT])
        result.solve_time_us = (time.perf_counter_ns() - start) * 1e-3
        return result
