"""The tool's pose reference: one preallocated sample of a pose trajectory (TSID's
``TrajectorySample``), which the tracking task reads in place.

Everything is in the base frame: position [m], rotation (3x3), velocity [m/s], angular
velocity [rad/s], acceleration [m/s^2], angular acceleration [rad/s^2].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, F2, R1, R2, Layout, void
from qpwipe._validation import finite_vector
from qpwipe.control._jit import compiled
from qpwipe.control.parameters import Array, Parameters, offsets
from qpwipe.robot.rotations import check_rotation

POSE_REFERENCE = Layout(
    ("position", (3,)), ("rotation", (3, 3)), ("spatial_velocity", (6,)),
    ("spatial_acceleration", (6,)),
)
"""A :class:`PoseReference`'s buffer: the velocity and acceleration as 6-vectors [linear;
angular], so that a law treats both halves in one loop."""
_P = offsets(POSE_REFERENCE)
POSE_REFERENCE_SIZE = POSE_REFERENCE.size


@compiled(void(R1, R1, R1, R2, R1, R1, F1))
def copy_reference(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, R: np.ndarray, w: np.ndarray,
    dw: np.ndarray, reference: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``(p, v, a, R, w, dw)`` into a :class:`PoseReference` buffer (unchecked but for the
    shapes: the 1 kHz path's copy)."""
    if (p.shape[0] != 3 or v.shape[0] != 3 or a.shape[0] != 3 or w.shape[0] != 3
            or dw.shape[0] != 3 or R.shape[0] != 3 or R.shape[1] != 3
            or reference.shape[0] != POSE_REFERENCE_SIZE):
        raise ValueError("the reference must be p, v, a, w, dw of shape (3,) and R (3, 3)")
    for i in range(3):
        reference[_P.position + i] = p[i]
        reference[_P.spatial_velocity + i] = v[i]
        reference[_P.spatial_velocity + 3 + i] = w[i]
        reference[_P.spatial_acceleration + i] = a[i]
        reference[_P.spatial_acceleration + 3 + i] = dw[i]
        for j in range(3):
            reference[_P.rotation + 3 * i + j] = R[i, j]


@compiled(void(R1, R2, F1, F1, F1, F2, F1, F1))
def hold_reference(
    point: np.ndarray, R: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray,
    R_out: np.ndarray, w: np.ndarray, dw: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """A pose at rest into six arrays: ``p = point`` [m], ``R_out = R``, and ``v``, ``a``,
    ``w``, ``dw`` zero; one call where six numpy calls cost 3-20 µs each when their code has
    not run for seconds."""
    if (point.shape[0] != 3 or p.shape[0] != 3 or v.shape[0] != 3 or a.shape[0] != 3
            or w.shape[0] != 3 or dw.shape[0] != 3 or R.shape[0] != 3 or R.shape[1] != 3
            or R_out.shape[0] != 3 or R_out.shape[1] != 3):
        raise ValueError("hold_reference needs point, p, v, a, w, dw of shape (3,) and R, "
                         "R_out of shape (3, 3)")
    for i in range(3):
        p[i] = point[i]
        v[i] = 0.0
        a[i] = 0.0
        w[i] = 0.0
        dw[i] = 0.0
        for j in range(3):
            R_out[i, j] = R[i, j]



class PoseReference(Parameters):
    """A tool pose reference, base frame, preallocated.

    :meth:`set` checks its arguments (the API for users); :meth:`copy_from` and :meth:`hold`
    are the 1 kHz path's unchecked writes, and the arrays below may be written in place (they
    are the storage the tracking task's law reads).

    Args:
        buffer: Storage (:data:`POSE_REFERENCE`), e.g. a view of a tracking task's buffer; a
            new one when None. The reference starts at the origin, identity rotation, at rest.
    """

    layout = POSE_REFERENCE
    position = Array("Position [m] (3,).")
    rotation = Array("Orientation (3, 3), a rotation matrix.")
    spatial_velocity = Array("[velocity [m/s]; angular velocity [rad/s]] (6,).")
    spatial_acceleration = Array("[acceleration [m/s^2]; angular acceleration [rad/s^2]] (6,).")

    def __init__(self, buffer: NDArray[np.float64] | None = None) -> None:
        super().__init__(buffer)
        self.buffer[:] = 0.0
        self.rotation[...] = np.eye(3)
        self.velocity = self.spatial_velocity[:3]
        """Linear velocity [m/s] (3,), a view: write it in place."""
        self.angular_velocity = self.spatial_velocity[3:]
        """Angular velocity [rad/s] (3,), a view."""
        self.acceleration = self.spatial_acceleration[:3]
        """Linear acceleration [m/s^2] (3,), a view."""
        self.angular_acceleration = self.spatial_acceleration[3:]
        """Angular acceleration [rad/s^2] (3,), a view."""

    def set(
        self,
        position: NDArray[np.float64],
        velocity: NDArray[np.float64] | None = None,
        acceleration: NDArray[np.float64] | None = None,
        rotation: NDArray[np.float64] | None = None,
        angular_velocity: NDArray[np.float64] | None = None,
        angular_acceleration: NDArray[np.float64] | None = None,
    ) -> None:
        """Set the reference from checked values: position [m], velocity [m/s], acceleration
        [m/s^2], rotation (unchanged when None), angular velocity [rad/s] and acceleration
        [rad/s^2]; omitted rates are zero. A refused value changes nothing.

        Raises:
            QpwipeValueError: a value is not finite, of the wrong shape, or ``rotation`` is
                not a rotation matrix.
        """
        zero = np.zeros(3)
        values = (
            finite_vector("position", position, 3),
            zero if velocity is None else finite_vector("velocity", velocity, 3),
            zero if acceleration is None else finite_vector("acceleration", acceleration, 3),
            self.rotation.copy() if rotation is None else check_rotation("rotation", rotation),
            zero if angular_velocity is None
            else finite_vector("angular_velocity", angular_velocity, 3),
            zero if angular_acceleration is None
            else finite_vector("angular_acceleration", angular_acceleration, 3),
        )
        p, v, a, R, w, dw = (np.ascontiguousarray(value) for value in values)
        copy_reference(p, v, a, R, w, dw, self.buffer)

    def copy_from(
        self, p: NDArray[np.float64], v: NDArray[np.float64], a: NDArray[np.float64],
        R: NDArray[np.float64], w: NDArray[np.float64], dw: NDArray[np.float64],
    ) -> None:
        """Copy ``(p, v, a, R, w, dw)`` in, unchecked but for the shapes (float64 arrays,
        C-contiguous); one compiled call."""
        copy_reference(p, v, a, R, w, dw, self.buffer)

    def copy(self, other: PoseReference) -> None:
        """Make this reference equal to ``other``."""
        np.copyto(self.buffer, other.buffer)

    def hold(self, point: NDArray[np.float64], R: NDArray[np.float64]) -> None:
        """At rest at ``point`` [m] with orientation ``R`` (unchecked but for the shapes)."""
        hold_reference(point, R, self.position, self.velocity, self.acceleration, self.rotation,
                       self.angular_velocity, self.angular_acceleration)
