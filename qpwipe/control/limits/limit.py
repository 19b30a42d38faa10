"""Limits of your own: hard inequality rows ``l <= C x <= u`` over the QP variable.

The controller's own hard limits (joint position and velocity as bounds on ``ddq``,
:mod:`~qpwipe.control.limits.joints`; the torque box and rate, :mod:`~qpwipe.control.limits.torque`)
are always there. A :class:`Limit` adds rows after the seven torque rows: like a task, its law is
one compiled function with :data:`LIMIT_ROWS_SIGNATURE`,

    rows(buffer, terms, q, dq, f_ext, dt, C, l, u)

that writes this cycle's ``C`` (rows, 8), ``l`` and ``u`` (rows,) from its buffer, the model
terms, the state and the period; it runs on the compiled path, writing straight into the QP's
rows. Without one, a limit implements :meth:`Limit.compute_qp_inequalities` in Python (mink's
``compute_qp_inequalities``). Use ``-inf``/``inf`` for a one-sided row.
"""

from __future__ import annotations

from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import Layout
from qpwipe.control._jit import LAW_SIGNATURE
from qpwipe.control.parameters import Parameters
from qpwipe.control.tasks.task import N_VARIABLES
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.state import RobotState

LIMIT_ROWS_SIGNATURE = LAW_SIGNATURE
"""A limit law's signature: ``rows(buffer, terms, q, dq, f_ext, dt, C, l, u) -> None``."""


class Inequalities(NamedTuple):
    """Rows ``l <= C x <= u`` over the QP variable (arrays owned by the limit)."""

    C: NDArray[np.float64]
    l: NDArray[np.float64]  # noqa: E741 - the usual name of the lower bound of C x
    u: NDArray[np.float64]


class Limit(Parameters):
    """A hard constraint of your own (see the module docstring for the contract).

    Args:
        name: Unique name among the controller's limits.
        rows: Number of inequality rows.
        buffer: Storage (the layout's fields then ``C``, ``l``, ``u``), or None for a new one.
    """

    layout = Layout()
    rows_function: ClassVar[Any] = None
    """The limit's compiled law (:data:`LIMIT_ROWS_SIGNATURE`), or None for the Python path."""

    def __init__(self, name: str, rows: int, buffer: NDArray[np.float64] | None = None) -> None:
        if not isinstance(rows, int) or rows < 1:
            raise QpwipeValueError(f"limit {name!r}: rows must be an int >= 1, got {rows!r}")
        super().__init__(buffer, extra=rows * (N_VARIABLES + 2))
        self.name = name
        self.rows = rows
        start = type(self).layout.size
        end = start + rows * N_VARIABLES
        self.C = self.buffer[start:end].reshape((rows, N_VARIABLES))
        """The last rows computed by :meth:`compute_qp_inequalities` (rows, 8)."""
        self.l = self.buffer[end:end + rows]
        self.u = self.buffer[end + rows:end + 2 * rows]

    def compute_qp_inequalities(
        self, terms: DynamicsTerms, state: RobotState, dt: float
    ) -> Inequalities:
        """This cycle's rows from the compiled law; a limit without one overrides this."""
        rows = type(self).rows_function
        if rows is None:
            raise NotImplementedError(
                f"{type(self).__name__} has no rows_function: implement compute_qp_inequalities"
            )
        rows(self.buffer, terms.buffer, state.q, state.dq, state.f_ext, dt, self.C, self.l,
             self.u)
        return Inequalities(self.C, self.l, self.u)
