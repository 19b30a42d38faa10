"""The contact switch: hand the board's normal axis to the force task and back, in one
prepared write."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, IR1, R1, void
from qpwipe.control._jit import compiled
from qpwipe.control.parameters import Field, Parameters
from qpwipe.control.tasks.force import NormalForceTask
from qpwipe.control.tasks.tracking import CartesianTrackingTask


@compiled(void(F1, IR1, R1))
def scatter(
    buffer: np.ndarray, indices: np.ndarray, values: np.ndarray
) -> None:  # pragma: no cover - compiled
    """``buffer[indices] = values`` in one compiled call (every index checked before any is
    written)."""
    if indices.shape[0] != values.shape[0]:
        raise ValueError("scatter needs as many indices as values")
    n = buffer.shape[0]
    for k in range(indices.shape[0]):
        if indices[k] < 0 or indices[k] >= n:
            raise IndexError("scatter: an index outside the buffer")
    for k in range(indices.shape[0]):
        buffer[indices[k]] = values[k]


class _Writes:
    """Indices and values of a prepared write into the controller's parts buffer."""

    def __init__(self, root: NDArray[np.float64]) -> None:
        self.root = root
        self.indices: list[int] = []
        self.values: list[float] = []

    def set(self, part: Parameters, field: Field, value: object) -> None:
        self.indices += part.field_slots(field, self.root)
        self.values += np.asarray(value, dtype=np.float64).ravel().tolist()

    def arrays(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        return np.array(self.indices, dtype=np.int64), np.array(self.values, dtype=np.float64)


class ContactSwitch:
    """The contact switch of one controller on one board, checked and prepared once
    (:meth:`Controller.contact_switch <qpwipe.control.controller.Controller.contact_switch>`).

    :meth:`enter` and :meth:`leave` write every parameter they change (the tracking task's
    selection frame and axis weights; the force task's normal, activity, integral and desired
    force) into the controller's buffer in one compiled scatter: a transition on the 1 kHz
    path runs no checks and a handful of Python operations, where each numpy call costs
    3-20 µs when its code has not run for seconds.

    Args:
        tracking, force: The controller's tracking and force tasks, whose buffers are views
            of ``buffer``.
        buffer: The controller's buffer of built-in parts
            (:attr:`~qpwipe.control.controller.Controller.parts_buffer`).
        rotation: The board frame in the base frame (3, 3), checked by the caller.
        contact_weights: The tracking axis weights in contact (6,), checked by the caller.

    Attributes:
        rotation: The board frame in the base frame (3, 3), checked.
        contact_weights: The tracking axis weights in contact (6,), checked.
        normal: The board normal (3,), base frame, unit, out of the board.

    The three are read-only: the switch writes what it was prepared with (make a new one for
    another board or other weights).
    """

    __slots__ = ("_buffer", "_enter_indices", "_enter_values", "_force", "_leave_indices",
                 "_leave_values", "contact_weights", "normal", "rotation")

    def __init__(self, tracking: CartesianTrackingTask, force: NormalForceTask,
                 buffer: NDArray[np.float64], rotation: NDArray[np.float64],
                 contact_weights: NDArray[np.float64]) -> None:
        normal = rotation[:, 2]
        self.rotation = rotation
        self.contact_weights = contact_weights
        self.normal = normal / float(np.linalg.norm(normal))
        for array in (self.rotation, self.contact_weights, self.normal):
            array.setflags(write=False)  # what the switch was prepared with: a snapshot
        self._buffer = buffer
        self._force = force
        T, F = CartesianTrackingTask, NormalForceTask
        # entering: the board's selection, the normal, active; the desired force goes last
        enter = _Writes(self._buffer)
        enter.set(tracking, T.selection_rotation, rotation)
        enter.set(tracking, T.axis_weights, contact_weights)
        enter.set(force, F.normal, self.normal)
        enter.set(force, F.active, 1.0)
        enter.set(force, F.desired_force_n, 0.0)
        self._enter_indices, self._enter_values = enter.arrays()
        # leaving: all six axes tracked, inactive, integral cleared (the normal is kept)
        leave = _Writes(self._buffer)
        leave.set(tracking, T.selection_rotation, rotation)
        leave.set(tracking, T.axis_weights, np.ones(6))
        leave.set(force, F.active, 0.0)
        leave.set(force, F.integral, 0.0)
        self._leave_indices, self._leave_values = leave.arrays()
        # numba resolves a call's argument types on its first call (about 250 µs, 0.9 ms in the
        # paced loop): pay it here with an empty scatter, not on the contact's cycle
        scatter(self._buffer, self._enter_indices[:0], self._enter_values[:0])

    def enter(self, desired_force_n: float | None = None) -> None:
        """Hand the board normal to the force task, release the axes whose contact weight is
        zero and start regulating (the force integral is kept). ``desired_force_n`` [N]
        replaces the force task's desired force when given; it is checked first, and a
        refused force changes nothing.

        Raises:
            QpwipeValueError: ``desired_force_n`` is negative, not finite or above the force
                task's ``max_force_n``.
        """
        force = self._force
        values = self._enter_values
        values[-1] = (force.desired_force_n if desired_force_n is None
                      else force.check_desired_force(desired_force_n))
        scatter(self._buffer, self._enter_indices, values)

    def leave(self) -> None:
        """Track all six axes again (the board frame stays the selection frame) and stop
        regulating the force (its integral cleared)."""
        scatter(self._buffer, self._leave_indices, self._leave_values)
