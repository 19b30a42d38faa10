"""A small Tikhonov term on the whole QP variable, so that the QP is strictly convex.

The law (:func:`regularization_rows`): eight rows ``x = 0`` of weight ``weight``: ``ddq``
[rad/s^2] and ``f_n`` [N] stay bounded even where the other tasks leave directions free (at a
singularity, or ``f_n`` in free space).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import Layout
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import offsets
from qpwipe.control.tasks.task import N_VARIABLES, ROWS_SIGNATURE, TASK_FIELDS, Task

REGULARIZATION = Layout(*TASK_FIELDS)
"""The regularisation's buffer: its weight."""
REGULARIZATION_ROWS = N_VARIABLES
_G = offsets(REGULARIZATION)


@compiled(ROWS_SIGNATURE)
def regularization_rows(
    buffer: np.ndarray, terms: np.ndarray, q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    dt: float, A: np.ndarray, b: np.ndarray, w: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The regularisation's eight rows ``x = 0``."""
    if (buffer.shape[0] < 1 or A.shape[0] != N_VARIABLES or A.shape[1] != N_VARIABLES
            or b.shape[0] != N_VARIABLES or w.shape[0] != N_VARIABLES):
        raise ValueError("regularization_rows needs A (8, 8), b and w (8,)")
    weight = buffer[_G.weight]
    for k in range(N_VARIABLES):
        for j in range(N_VARIABLES):
            A[k, j] = 0.0
        A[k, k] = 1.0
        b[k] = 0.0
        w[k] = weight


class RegularizationTask(Task):
    """Ask ``x = 0`` with a tiny weight (module docstring).

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = REGULARIZATION
    rows_function = regularization_rows

    def __init__(self, name: str = "regularization",
                 weight: float = DEFAULTS.regularization_weight,
                 buffer: NDArray[np.float64] | None = None) -> None:
        super().__init__(name, weight, rows=REGULARIZATION_ROWS, buffer=buffer)
