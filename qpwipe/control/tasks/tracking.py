"""Cartesian tracking of the tool: position and orientation with PD(I) feedback and
feedforward, per axis in a selection frame.

The law (:func:`tracking_rows`): the desired tool acceleration, base frame,

    a_des     = a_ref + kp_pos (p_ref - p) + kd_pos (v_ref - v) - dJ_lin dq + S I
    alpha_des = dw_ref + kp_rot log3(R_ref R^T) + kd_rot (w_ref - w) - dJ_ang dq
    I        += ki_pos dt S^T (p_ref - p)   on the axes of nonzero weight, |I_i| <= limit

and six rows ``[S^T J_lin; J_ang] ddq = [S^T a_des; alpha_des]`` with weights
``weight * axis_weights``. The linear rows are expressed in the selection frame ``S`` (the
board frame while wiping: x, y in the board plane, z along its normal), so that the normal axis
can be released (weight 0) to the force task while the two in-plane axes and the orientation
keep being tracked; the integral runs in that frame on the tracked axes only, so a released
axis does not wind up.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import Layout
from qpwipe._validation import finite_vector
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Scalar, offsets
from qpwipe.control.reference import POSE_REFERENCE, PoseReference
from qpwipe.control.tasks.task import N_DDQ, N_VARIABLES, ROWS_SIGNATURE, TASK_FIELDS, Task
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import TERMS
from qpwipe.robot.rotations import check_rotation, log3_into

TRACKING = Layout(
    *TASK_FIELDS,
    ("kp_pos", ()), ("kd_pos", ()), ("kp_rot", ()), ("kd_rot", ()), ("ki_pos", ()),
    ("position_integral_limit_m_s2", ()),
    ("reference", (POSE_REFERENCE.size,)),
    ("selection_rotation", (3, 3)), ("axis_weights", (6,)),
    ("integral", (3,)), ("error", (6,)), ("desired_acceleration", (6,)),
    ("rotation_error", (3, 3)),
)
"""The tracking task's buffer: gains, the pose reference, the selection, the integral, and
what the law writes (errors, desired acceleration; ``rotation_error`` is its scratch)."""
TRACKING_ROWS = 6
_T = offsets(TRACKING)
_R = offsets(POSE_REFERENCE)
_SIZE = TRACKING.size
_TERMS_SIZE = TERMS.size
_M = offsets(TERMS)


@compiled(ROWS_SIGNATURE)
def tracking_rows(
    buffer: np.ndarray, terms: np.ndarray, q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    dt: float, A: np.ndarray, b: np.ndarray, w: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The tracking task's six rows (module docstring); advances the integral by ``dt``."""
    if (buffer.shape[0] < _SIZE or terms.shape[0] != _TERMS_SIZE or A.shape[0] != 6
            or A.shape[1] != N_VARIABLES or b.shape[0] != 6 or w.shape[0] != 6):
        raise ValueError("tracking_rows needs the TRACKING and TERMS buffers, A (6, 8), b and "
                         "w (6,)")
    J = terms[_M.J:_M.J + 6 * N_DDQ].reshape((6, N_DDQ))
    drift = terms[_M.drift:_M.drift + 6]
    twist = terms[_M.twist:_M.twist + 6]
    position = terms[_M.position:_M.position + 3]
    rotation = terms[_M.rotation:_M.rotation + 9].reshape((3, 3))
    ref = _T.reference
    p_ref = buffer[ref + _R.position:ref + _R.position + 3]
    R_ref = buffer[ref + _R.rotation:ref + _R.rotation + 9].reshape((3, 3))
    vel_ref = buffer[ref + _R.spatial_velocity:ref + _R.spatial_velocity + 6]
    acc_ref = buffer[ref + _R.spatial_acceleration:ref + _R.spatial_acceleration + 6]
    S = buffer[_T.selection_rotation:_T.selection_rotation + 9].reshape((3, 3))
    axis_weights = buffer[_T.axis_weights:_T.axis_weights + 6]
    integral = buffer[_T.integral:_T.integral + 3]
    error = buffer[_T.error:_T.error + 6]
    a_des = buffer[_T.desired_acceleration:_T.desired_acceleration + 6]
    R_err = buffer[_T.rotation_error:_T.rotation_error + 9].reshape((3, 3))
    weight = buffer[_T.weight]
    kp_pos, kd_pos = buffer[_T.kp_pos], buffer[_T.kd_pos]
    kp_rot, kd_rot = buffer[_T.kp_rot], buffer[_T.kd_rot]
    ki_pos = buffer[_T.ki_pos]
    limit = buffer[_T.position_integral_limit_m_s2]
    # errors: p_ref - p [m], log3(R_ref R^T) [rad]
    for i in range(3):
        error[i] = p_ref[i] - position[i]
    for i in range(3):
        for j in range(3):
            R_err[i, j] = (R_ref[i, 0] * rotation[j, 0] + R_ref[i, 1] * rotation[j, 1]
                           + R_ref[i, 2] * rotation[j, 2])
    log3_into(R_err, error, 3)
    for i in range(6):
        kp = kp_pos if i < 3 else kp_rot
        kd = kd_pos if i < 3 else kd_rot
        a_des[i] = acc_ref[i] + kp * error[i] + kd * (vel_ref[i] - twist[i]) - drift[i]
    if ki_pos > 0.0:
        for i in range(3):
            if axis_weights[i] > 0.0:
                e_i = S[0, i] * error[0] + S[1, i] * error[1] + S[2, i] * error[2]
                v = integral[i] + ki_pos * dt * e_i
                integral[i] = min(max(v, -limit), limit)
            else:
                integral[i] = min(max(integral[i], -limit), limit)
        for i in range(3):
            a_des[i] += S[i, 0] * integral[0] + S[i, 1] * integral[1] + S[i, 2] * integral[2]
    n = N_DDQ
    for i in range(3):
        for k in range(n):
            A[i, k] = S[0, i] * J[0, k] + S[1, i] * J[1, k] + S[2, i] * J[2, k]
        A[i, n] = 0.0
        b[i] = S[0, i] * a_des[0] + S[1, i] * a_des[1] + S[2, i] * a_des[2]
        w[i] = weight * axis_weights[i]
    for i in range(3, 6):
        for k in range(n):
            A[i, k] = J[i, k]
        A[i, n] = 0.0
        b[i] = a_des[i]
        w[i] = weight * axis_weights[i]


class CartesianTrackingTask(Task):
    """Track a tool pose reference, per axis in a selection frame (module docstring).

    Args:
        name: Task name.
        weight: Task weight [1/(m/s^2)^2].
        kp_pos: Position stiffness [1/s^2]. kd_pos: position damping [1/s].
        kp_rot: Orientation stiffness [1/s^2]. kd_rot: orientation damping [1/s].
        ki_pos: Integral gain on the position error [1/s^3].
        position_integral_limit_m_s2: Bound on each component of the integral term
            ``ki_pos int(e)`` [m/s^2] (anti-windup).
        buffer: Storage (:data:`TRACKING` then the rows), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = TRACKING
    rows_function = tracking_rows
    gain_names = ("kp_pos", "kd_pos", "kp_rot", "kd_rot", "ki_pos",
                  "position_integral_limit_m_s2")
    kp_pos = Scalar("Position stiffness [1/s^2].", minimum=0.0)
    kd_pos = Scalar("Position damping [1/s].", minimum=0.0)
    kp_rot = Scalar("Orientation stiffness [1/s^2].", minimum=0.0)
    kd_rot = Scalar("Orientation damping [1/s].", minimum=0.0)
    ki_pos = Scalar("Integral gain on the position error [1/s^3].", minimum=0.0)
    position_integral_limit_m_s2 = Scalar("Bound of each integral component [m/s^2].",
                                          minimum=0.0)
    selection_rotation = Array("The selection frame's axes in the base frame (3, 3).")
    axis_weights = Array("Per-axis weights [x, y, z, rx, ry, rz] (6,), linear axes in the "
                         "selection frame.")
    integral = Array("The integral term I [m/s^2] (3,), selection frame.")
    error = Array("Last cycle's position error p_ref - p [m] and orientation error "
                  "log3(R_ref R^T) [rad] (6,), base frame.")
    desired_acceleration = Array("Last cycle's [a_des; alpha_des] [m/s^2; rad/s^2] (6,), "
                                 "base frame, drift included.")

    def __init__(
        self,
        name: str = "tracking",
        weight: float = DEFAULTS.tracking_weight,
        kp_pos: float = DEFAULTS.kp_pos,
        kd_pos: float = DEFAULTS.kd_pos,
        kp_rot: float = DEFAULTS.kp_rot,
        kd_rot: float = DEFAULTS.kd_rot,
        ki_pos: float = DEFAULTS.ki_pos,
        position_integral_limit_m_s2: float = DEFAULTS.position_integral_limit_m_s2,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(name, weight, rows=TRACKING_ROWS, buffer=buffer)
        self.set_gains(kp_pos=kp_pos, kd_pos=kd_pos, kp_rot=kp_rot, kd_rot=kd_rot,
                       ki_pos=ki_pos, position_integral_limit_m_s2=position_integral_limit_m_s2)
        self.reference = PoseReference(self._views["reference"])
        """The pose reference the law tracks (write it in place, or :meth:`set_reference`)."""
        self.selection_rotation = np.eye(3)
        self.axis_weights = np.ones(6)

    def set_reference(
        self,
        position: NDArray[np.float64],
        velocity: NDArray[np.float64] | None = None,
        acceleration: NDArray[np.float64] | None = None,
        rotation: NDArray[np.float64] | None = None,
        angular_velocity: NDArray[np.float64] | None = None,
        angular_acceleration: NDArray[np.float64] | None = None,
    ) -> None:
        """:meth:`PoseReference.set` on :attr:`reference` (checked; base frame, m, s, rad)."""
        self.reference.set(position, velocity, acceleration, rotation, angular_velocity,
                           angular_acceleration)

    def set_selection(
        self, rotation: NDArray[np.float64], axis_weights: NDArray[np.float64]
    ) -> None:
        """Set the selection frame (base-frame rotation whose columns are its axes) and the six
        per-axis weights ``[x, y, z, rx, ry, rz]`` (linear axes in the selection frame,
        angular axes in the base frame); a zero weight releases that axis."""
        R = check_rotation("selection rotation", rotation)
        w = check_axis_weights(axis_weights)
        self.selection_rotation = R
        self.axis_weights = w

    def reset(self) -> None:
        """Clear the position integral."""
        self.integral[:] = 0.0


def check_axis_weights(axis_weights: object) -> NDArray[np.float64]:
    """``axis_weights`` as six finite numbers >= 0, or raise naming the rule."""
    w = finite_vector("axis_weights", axis_weights, 6)
    if np.any(w < 0.0):
        raise QpwipeValueError(f"axis_weights must be >= 0, got {w.tolist()}")
    return w
