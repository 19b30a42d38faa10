"""Tasks and limits added to a controller: how each is checked when added, and how their rows
join the cycle's QP after the compiled assembly of the built-in parts.

With the active-set solver and every added part's law compiled (``rows_function``,
:data:`~qpwipe.control.tasks.task.ROWS_SIGNATURE`), the laws run inside the fused step
(:mod:`qpwipe.control.qp.fused_step`), at the built-ins' speed (``benchmarks/step_latency.py``
prints what a one-row task adds to the step). Otherwise :func:`assemble_added` runs them
between the assembly and the solve: a compiled law through its own call, a Python part
through its method (:meth:`~qpwipe.control.tasks.task.Task.compute_qp_objective`,
:meth:`~qpwipe.control.limits.limit.Limit.compute_qp_inequalities`).
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from qpwipe.control.assembly import add_objective
from qpwipe.control.limits import Limit
from qpwipe.control.solver import QPProblem
from qpwipe.control.tasks import Task
from qpwipe.control.tasks.task import checked_objective, is_rows_function
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.state import RobotState

AddedTask = tuple[Task, Any]
"""An added task and its compiled law (None: the Python path)."""
AddedLimit = tuple[Limit, Any, tuple[NDArray[np.float64], ...]]
"""An added limit, its compiled law (or None) and its rows' views ``(C, l, u)`` of the QP."""


def checked_part(part: Any, kind: type, registry: dict[str, Any]) -> Any:
    """``part``'s compiled law (or None), once it is checked to be a ``kind`` of a new name
    whose law, if any, has the rows signature; else raise naming what is wrong.

    Raises:
        QpwipeValueError: ``part`` is not a ``kind``, its name is in ``registry``, or its
            ``rows_function`` is not compiled for the rows signature.
    """
    what = kind.__name__
    if not isinstance(part, kind):
        raise QpwipeValueError(f"a {what.lower()} must be a {what}, got {type(part).__name__}")
    part = cast(Task | Limit, part)
    if part.name in registry:
        raise QpwipeValueError(f"a {what.lower()} named {part.name!r} already exists")
    rows = type(part).rows_function
    if rows is not None and not is_rows_function(rows):
        raise QpwipeValueError(
            f"{what.lower()} {part.name!r}: rows_function must be compiled for ROWS_SIGNATURE "
            "(qpwipe.control.tasks.task), or None for the Python path"
        )
    return rows


def assemble_added(
    tasks: list[AddedTask], limits: list[AddedLimit], terms: DynamicsTerms,
    problem: QPProblem, state: RobotState, dt: float,
) -> None:
    """The added tasks' rows into ``problem``'s cost (``H``, ``g``) and the added limits' rows
    into their views of ``problem``'s inequalities, for ``state`` and the period ``dt`` [s];
    ``terms`` holds this cycle's model terms. Call after the built-in assembly."""
    q, dq, f_ext = state.q, state.dq, state.f_ext
    for task, rows in tasks:
        if rows is not None:
            rows(task.buffer, terms.buffer, q, dq, f_ext, dt, task.A, task.b, task.w)
            add_objective(problem.buffer, task.A, task.b, task.w)
        else:
            objective = task.compute_qp_objective(terms, state, dt)
            add_objective(problem.buffer, *checked_objective(task.name, objective))
    for limit, rows, (C, lower, upper) in limits:
        if rows is not None:
            rows(limit.buffer, terms.buffer, q, dq, f_ext, dt, C, lower, upper)
        else:
            inequalities = limit.compute_qp_inequalities(terms, state, dt)
            C[...] = inequalities.C
            lower[...] = inequalities.l
            upper[...] = inequalities.u
