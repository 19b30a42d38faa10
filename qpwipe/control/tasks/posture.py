"""Posture (null-space) task: pull the joints toward a reference configuration.

The law (:func:`posture_rows`): seven rows ``ddq = kp_posture (q_ref - q) - kd_posture dq``,
each of weight ``weight``. With the tracking task taking six of the arm's seven degrees of
freedom, this task decides the remaining (elbow) motion and keeps the arm near a configuration
clear of its limits; its weight is small against the tracking task's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import Layout
from qpwipe._validation import finite_vector
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Scalar, offsets
from qpwipe.control.tasks.task import N_DDQ, N_VARIABLES, ROWS_SIGNATURE, TASK_FIELDS, Task

POSTURE = Layout(
    *TASK_FIELDS, ("kp_posture", ()), ("kd_posture", ()), ("q_ref", (N_DDQ,)),
    ("error", (N_DDQ,)),
)
"""The posture task's buffer: gains, the reference configuration, the last error."""
POSTURE_ROWS = N_DDQ
_P = offsets(POSTURE)
_SIZE = POSTURE.size


@compiled(ROWS_SIGNATURE)
def posture_rows(
    buffer: np.ndarray, terms: np.ndarray, q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    dt: float, A: np.ndarray, b: np.ndarray, w: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The posture task's seven rows (module docstring)."""
    if (buffer.shape[0] < _SIZE or q.shape[0] != N_DDQ or dq.shape[0] != N_DDQ
            or A.shape[0] != N_DDQ or A.shape[1] != N_VARIABLES or b.shape[0] != N_DDQ
            or w.shape[0] != N_DDQ):
        raise ValueError("posture_rows needs a POSTURE buffer, q, dq (7,), A (7, 8), b, w (7,)")
    q_ref = buffer[_P.q_ref:_P.q_ref + N_DDQ]
    error = buffer[_P.error:_P.error + N_DDQ]
    kp, kd, weight = buffer[_P.kp_posture], buffer[_P.kd_posture], buffer[_P.weight]
    for k in range(N_DDQ):
        for j in range(N_VARIABLES):
            A[k, j] = 0.0
        A[k, k] = 1.0
        error[k] = q_ref[k] - q[k]
        b[k] = error[k] * kp - dq[k] * kd
        w[k] = weight


class PostureTask(Task):
    """Ask ``ddq = kp_posture (q_ref - q) - kd_posture dq`` with a small weight.

    Args:
        q_ref: Reference configuration [rad] (7,).
        name: Task name.
        weight: Task weight [1/(rad/s^2)^2], small against the tracking task.
        kp_posture: Stiffness [1/s^2]. kd_posture: damping [1/s].
        buffer: Storage (:data:`POSTURE` then the rows), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = POSTURE
    rows_function = posture_rows
    gain_names = ("kp_posture", "kd_posture")
    kp_posture = Scalar("Stiffness [1/s^2].", minimum=0.0)
    kd_posture = Scalar("Damping [1/s].", minimum=0.0)
    q_ref = Array("Reference configuration [rad] (7,) (assigning copies into it).")
    error = Array("Last cycle's joint error q_ref - q [rad] (7,).")

    def __init__(
        self,
        q_ref: NDArray[np.float64],
        name: str = "posture",
        weight: float = DEFAULTS.posture_weight,
        kp_posture: float = DEFAULTS.kp_posture,
        kd_posture: float = DEFAULTS.kd_posture,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(name, weight, rows=POSTURE_ROWS, buffer=buffer)
        self.q_ref = finite_vector("q_ref", q_ref, N_DDQ)
        self.set_gains(kp_posture=kp_posture, kd_posture=kd_posture)

    def set_reference(self, q_ref: NDArray[np.float64]) -> None:
        """Set the reference configuration [rad]."""
        self.q_ref = finite_vector("q_ref", q_ref, N_DDQ)
