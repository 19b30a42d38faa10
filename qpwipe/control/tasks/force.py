"""Normal-force regulation: press on the board with a desired force, whatever the model error.

The QP variable ``f_n`` [N] is the normal force the robot commands on the board (it enters the
torque as ``-J_lin^T n f_n``: pressing along ``-n``). While the task is active (in contact) its
law (:func:`force_rows`) asks two rows:

* row 0, weight ``weight``: ``f_n = f_ref`` with
  ``f_ref = clamp(f_des + kp_force e + I, 0, max_force_n)``, ``e = f_des - f_meas``, and
  ``I += ki_force dt e`` clamped to ``+-force_integral_limit_n`` and frozen while ``f_ref``
  saturates in the error's direction (anti-windup); ``f_des`` is the feedforward term;
* row 1, weight ``normal_weight``: ``n^T (J_lin ddq + dJ_lin dq) = kd_normal (v_cmd - n^T v)``
  with ``v_cmd = -admittance_m_s_per_n e`` (0 by default): a damped normal motion, since in
  contact the board, not the robot, decides where the tool is along ``n``.

Each row has its own weight: a force weight of 0 removes row 0 only, and the normal row keeps
damping the normal axis that the tracking task released. ``f_meas = -n^T f_ext[:3]`` is the
measured pressing force (``f_ext`` has Franka's sign, positive for the force the robot applies,
so pressing along ``-n`` reads ``f_meas > 0``). While inactive (free space) both rows have
weight 0 and the bounds of ``f_n`` (:func:`force_variable_bounds`) pin it to zero.
"""

from __future__ import annotations

import numpy as np
from numba import types
from numpy.typing import NDArray

from qpwipe._compiled import R1, F, Layout
from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Flag, Scalar, offsets
from qpwipe.control.tasks.task import (
    FORCE_INDEX,
    N_DDQ,
    N_VARIABLES,
    ROWS_SIGNATURE,
    TASK_FIELDS,
    Task,
)
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import TERMS

FORCE = Layout(
    *TASK_FIELDS,
    ("kp_force", ()), ("ki_force", ()), ("force_integral_limit_n", ()), ("kd_normal", ()),
    ("normal_weight", ()), ("max_force_n", ()), ("admittance_m_s_per_n", ()),
    ("desired_force_n", ()), ("active", ()), ("normal", (3,)),
    ("integral", ()), ("measured_force_n", ()), ("reference_force_n", ()), ("error", (2,)),
)
"""The force task's buffer: gains, the setpoint and the board normal, then the law's state
and outputs (integral, measured and reference forces, errors)."""
FORCE_ROWS = 2
_F = offsets(FORCE)
_SIZE = FORCE.size
_TERMS_SIZE = TERMS.size
_M = offsets(TERMS)


@compiled(ROWS_SIGNATURE)
def force_rows(
    buffer: np.ndarray, terms: np.ndarray, q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    dt: float, A: np.ndarray, b: np.ndarray, w: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The force task's two rows (module docstring); advances the integral by ``dt`` while
    active and writes the measured and reference forces and the errors to ``buffer``."""
    if (buffer.shape[0] < _SIZE or terms.shape[0] != _TERMS_SIZE or A.shape[0] != 2
            or A.shape[1] != N_VARIABLES or b.shape[0] != 2 or w.shape[0] != 2):
        raise ValueError("force_rows needs the FORCE and TERMS buffers, A (2, 8), b and w (2,)")
    J = terms[_M.J:_M.J + 6 * N_DDQ].reshape((6, N_DDQ))
    drift = terms[_M.drift:_M.drift + 6]
    twist = terms[_M.twist:_M.twist + 6]
    normal = buffer[_F.normal:_F.normal + 3]
    error = buffer[_F.error:_F.error + 2]
    n0, n1, n2 = normal[0], normal[1], normal[2]
    desired = buffer[_F.desired_force_n]
    measured = -(n0 * f_ext[0] + n1 * f_ext[1] + n2 * f_ext[2])
    e_f = desired - measured
    error[0] = e_f
    error[1] = n0 * twist[0] + n1 * twist[1] + n2 * twist[2]
    for r in range(2):
        for k in range(N_VARIABLES):
            A[r, k] = 0.0
        b[r] = 0.0
        w[r] = 0.0
    f_ref = 0.0
    if buffer[_F.active] != 0.0:
        kp_force, ki_force = buffer[_F.kp_force], buffer[_F.ki_force]
        limit, max_force = buffer[_F.force_integral_limit_n], buffer[_F.max_force_n]
        integral = buffer[_F.integral]
        f_unsat = desired + kp_force * e_f + integral
        saturated_high = f_unsat >= max_force and e_f > 0.0
        saturated_low = f_unsat <= 0.0 and e_f < 0.0
        if not (saturated_high or saturated_low):
            integral += ki_force * dt * e_f
            integral = min(max(integral, -limit), limit)
        f_ref = desired + kp_force * e_f + integral
        f_ref = min(max(f_ref, 0.0), max_force)
        buffer[_F.integral] = integral
        A[0, FORCE_INDEX] = 1.0
        b[0] = f_ref
        w[0] = buffer[_F.weight]
        drift_n = n0 * drift[0] + n1 * drift[1] + n2 * drift[2]
        v_cmd = -buffer[_F.admittance_m_s_per_n] * e_f
        for k in range(N_DDQ):
            A[1, k] = n0 * J[0, k] + n1 * J[1, k] + n2 * J[2, k]
        b[1] = buffer[_F.kd_normal] * (v_cmd - error[1]) - drift_n
        w[1] = buffer[_F.normal_weight]
    buffer[_F.reference_force_n] = f_ref
    buffer[_F.measured_force_n] = measured


@compiled(types.UniTuple(F, 2)(R1))
def force_variable_bounds(buffer: np.ndarray) -> tuple[float, float]:  # pragma: no cover
    """The bounds of ``f_n`` [N]: ``[0, max_force_n]`` while active, ``[0, 0]`` otherwise."""
    if buffer.shape[0] < _SIZE:
        raise ValueError("force_variable_bounds needs a FORCE buffer")
    upper = buffer[_F.max_force_n] if buffer[_F.active] != 0.0 else 0.0
    return 0.0, upper


class NormalForceTask(Task):
    """Regulate the force the tool presses along the board normal (module docstring).

    Args:
        name: Task name.
        weight: Weight of the force row [1/N^2].
        kp_force: Proportional gain on the force error [-].
        ki_force: Integral gain [1/s].
        force_integral_limit_n: Anti-windup bound of the integral term [N].
        kd_normal: Damping of the normal motion [1/s].
        normal_weight: Weight of the normal-motion row [1/(m/s^2)^2].
        max_force_n: Upper bound of ``f_ref`` and ``f_n`` [N].
        admittance_m_s_per_n: Normal velocity asked per newton of force error [m/(s N)].
        buffer: Storage (:data:`FORCE` then the rows), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = FORCE
    rows_function = force_rows
    gain_names = ("kp_force", "ki_force", "force_integral_limit_n", "kd_normal",
                  "normal_weight", "max_force_n", "admittance_m_s_per_n")
    kp_force = Scalar("Proportional gain on the force error [-].", minimum=0.0)
    ki_force = Scalar("Integral gain [1/s].", minimum=0.0)
    force_integral_limit_n = Scalar("Anti-windup bound of the integral term [N].", minimum=0.0)
    kd_normal = Scalar("Damping of the normal motion [1/s].", minimum=0.0)
    normal_weight = Scalar("Weight of the normal-motion row.", minimum=0.0)
    max_force_n = Scalar("Upper bound of the commanded normal force [N].", minimum=0.0)
    admittance_m_s_per_n = Scalar("Normal velocity per newton of force error [m/(s N)].",
                                  minimum=0.0)
    desired_force_n = Scalar("Desired pressing force [N].", minimum=0.0)
    active = Flag("True while the task regulates the force (in contact).")
    normal = Array("Board normal (3,), base frame, unit, out of the board (see set_normal).")
    integral = Scalar("The PI law's integral term [N].")
    measured_force_n = Scalar("Pressing force measured at the last cycle [N].")
    reference_force_n = Scalar("The PI law's force reference at the last cycle [N] (0 while "
                               "inactive).")
    error = Array("Last cycle's force error f_des - f_meas [N] and normal velocity n^T v [m/s].")

    def __init__(
        self,
        name: str = "force",
        weight: float = DEFAULTS.force_weight,
        kp_force: float = DEFAULTS.kp_force,
        ki_force: float = DEFAULTS.ki_force,
        force_integral_limit_n: float = DEFAULTS.force_integral_limit_n,
        kd_normal: float = DEFAULTS.kd_normal,
        normal_weight: float = DEFAULTS.normal_weight,
        max_force_n: float = DEFAULTS.max_force_n,
        admittance_m_s_per_n: float = DEFAULTS.admittance_m_s_per_n,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(name, weight, rows=FORCE_ROWS, buffer=buffer)
        positive_float("max_force_n", max_force_n)
        self.set_gains(kp_force=kp_force, ki_force=ki_force,
                       force_integral_limit_n=force_integral_limit_n, kd_normal=kd_normal,
                       normal_weight=normal_weight, max_force_n=max_force_n,
                       admittance_m_s_per_n=admittance_m_s_per_n)
        self.normal = np.array([0.0, 0.0, 1.0])

    def set_normal(self, normal: NDArray[np.float64]) -> None:
        """Set the board normal (base frame, pointing out of the board; normalised here)."""
        n = finite_vector("normal", normal, 3)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise QpwipeValueError(f"normal must be a non-zero vector, got {n.tolist()}")
        self.normal = n / norm

    def set_desired_force(self, force_n: float) -> None:
        """Set the desired pressing force [N] (>= 0, <= max_force_n)."""
        self.desired_force_n = self.check_desired_force(force_n)

    def check_desired_force(self, force_n: float) -> float:
        """``force_n`` as a float if it is a valid desired force [N] (finite, >= 0,
        <= max_force_n), else raise naming the rule."""
        f = nonnegative_float("desired force", force_n)
        if f > self.max_force_n:
            raise QpwipeValueError(
                f"desired force {f} N exceeds the task's max_force_n {self.max_force_n} N"
            )
        return f

    def activate(self, normal: NDArray[np.float64] | None = None) -> None:
        """Start regulating the force (contact established); keeps the integrator."""
        if normal is not None:
            self.set_normal(normal)
        self.active = True

    def deactivate(self) -> None:
        """Stop regulating (free space): ``f_n`` is pinned to 0; integrator cleared."""
        self.active = False
        self.integral = 0.0

    def reset(self) -> None:
        """Clear the force integrator."""
        self.integral = 0.0
