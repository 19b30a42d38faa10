"""Normal-force regulation: press on the board with a desired force, whatever the model error."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.control import _kernels
from qpwipe.control._packed import PackedArray, PackedBool, PackedFloat
from qpwipe.control.tasks.task import FORCE_INDEX, N_DDQ, Objective, Task
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.state import RobotState


class NormalForceTask(Task):
    """Regulate the force the tool presses along the board normal.

    The QP variable ``f_n`` [N] is the normal force the robot commands on the board (it enters
    the torque as ``-J_lin^T n f_n``: pressing along ``-n``). This task asks

    * row 0: ``f_n = f_ref`` with ``f_ref = f_des + kp_force (f_des - f_meas) + I``, where
      ``I = ki_force int(f_des - f_meas) dt`` is clamped to ``+-integral_limit_n`` and frozen
      while ``f_ref`` saturates (anti-windup); ``f_des`` is the feedforward term;
    * row 1 (weight ``normal_weight``): ``n^T (J ddq + dJ dq) = kd_normal (v_cmd - n^T v)``
      with ``v_cmd = -admittance_m_s_per_n (f_des - f_meas)`` (0 by default): a damped normal
      motion, since while in contact the board, not the robot, decides where the tool is
      along ``n``.

    ``f_meas = -n^T f_ext[:3]`` is the measured pressing force (``f_ext`` has Franka's sign,
    positive for the force the robot applies, so pressing along ``-n`` gives ``f_meas > 0``).
    While the task is inactive (free space) the controller pins ``f_n`` to zero.

    Args:
        name: Task name.
        weight: Weight of the force row [1/N^2].
        kp_force: Proportional gain on the force error [-].
        ki_force: Integral gain [1/s].
        integral_limit_n: Anti-windup bound of the integral term [N].
        kd_normal: Damping of the normal motion [1/s].
        normal_weight: Weight of the normal-motion row [1/(m/s^2)^2].
        max_force_n: Upper bound of ``f_ref`` [N].
        admittance_m_s_per_n: Normal velocity asked per newton of force error [m/(s N)].
    """

    scalar_names = _kernels.FORCE_SCALARS
    kp_force = PackedFloat()
    ki_force = PackedFloat()
    integral_limit_n = PackedFloat()
    kd_normal = PackedFloat()
    normal_weight = PackedFloat()
    max_force_n = PackedFloat()
    admittance_m_s_per_n = PackedFloat()
    desired_force_n = PackedFloat()
    """Desired pressing force [N]."""
    active = PackedBool()
    """True while the task regulates the force (in contact)."""
    measured_force_n = PackedFloat()
    """Pressing force measured at the last cycle [N]."""
    reference_force_n = PackedFloat()
    """The PI law's force reference at the last cycle [N] (0 while inactive)."""
    _integral = PackedFloat()
    normal = PackedArray()
    """Board normal (3,), base frame, unit, pointing out of the board; see :meth:`set_normal`."""

    def __init__(
        self,
        name: str = "force",
        weight: float = 1.0,
        kp_force: float = 0.5,
        ki_force: float = 20.0,
        integral_limit_n: float = 20.0,
        kd_normal: float = 20.0,
        normal_weight: float = 1.0,
        max_force_n: float = 60.0,
        admittance_m_s_per_n: float = 0.0,
    ) -> None:
        super().__init__(name, weight, rows=2)
        self.kp_force = nonnegative_float("kp_force", kp_force)
        self.ki_force = nonnegative_float("ki_force", ki_force)
        self.integral_limit_n = nonnegative_float("integral_limit_n", integral_limit_n)
        self.kd_normal = nonnegative_float("kd_normal", kd_normal)
        self.normal_weight = nonnegative_float("normal_weight", normal_weight)
        self.max_force_n = positive_float("max_force_n", max_force_n)
        self.admittance_m_s_per_n = nonnegative_float("admittance_m_s_per_n", admittance_m_s_per_n)
        self.normal = np.array([0.0, 0.0, 1.0])
        self.desired_force_n = 0.0
        self.active = False
        self.measured_force_n = 0.0
        self.reference_force_n = 0.0
        self._integral = 0.0
        self._row = np.zeros(N_DDQ)

    @property
    def gain_names(self) -> tuple[str, ...]:
        return (
            "kp_force",
            "ki_force",
            "integral_limit_n",
            "kd_normal",
            "normal_weight",
            "max_force_n",
            "admittance_m_s_per_n",
        )

    def set_normal(self, normal: NDArray[np.float64]) -> None:
        """Set the board normal (base frame, pointing out of the board; normalised here)."""
        n = finite_vector("normal", normal, 3)
        norm = float(np.linalg.norm(n))
        if norm < 1e-9:
            raise QpwipeValueError(f"normal must be a non-zero vector, got {n.tolist()}")
        self.normal[:] = n / norm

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
        """Stop regulating (free space): the controller pins ``f_n`` to 0; integrator cleared."""
        self.active = False
        self._integral = 0.0

    def measured_force(self, state: RobotState) -> float:
        """Pressing force along ``-n`` [N] from the state's ``f_ext``."""
        f = state.f_ext
        n = self.normal
        return -float(n[0] * f[0] + n[1] * f[1] + n[2] * f[2])

    def compute_error(self, terms: DynamicsTerms, state: RobotState) -> NDArray[np.float64]:
        """Force error f_des - f_meas [N] and normal tool velocity n^T v [m/s]."""
        self.measured_force_n = self.measured_force(state)
        self._error[0] = self.desired_force_n - self.measured_force_n
        v = terms.twist
        n = self.normal
        self._error[1] = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
        return self._error

    def update_reference(self, terms: DynamicsTerms, state: RobotState, dt: float) -> float:
        """Advance the PI law one period ``dt`` [s] and return ``f_ref`` [N] (0 if inactive)."""
        err = self.compute_error(terms, state)
        if not self.active:
            self.reference_force_n = 0.0
            return 0.0
        e = float(err[0])
        f_unsat = self.desired_force_n + self.kp_force * e + self._integral
        saturated_high = f_unsat >= self.max_force_n and e > 0.0
        saturated_low = f_unsat <= 0.0 and e < 0.0
        if not (saturated_high or saturated_low):
            self._integral += self.ki_force * dt * e
            self._integral = min(max(self._integral, -self.integral_limit_n), self.integral_limit_n)
        f_ref = self.desired_force_n + self.kp_force * e + self._integral
        f_ref = min(max(f_ref, 0.0), self.max_force_n)
        self.reference_force_n = f_ref
        return f_ref

    def fill_normal_row(self, terms: DynamicsTerms, row: NDArray[np.float64]) -> float:
        """Write ``n^T J_lin`` into ``row`` (7,) and return the normal row's target
        ``kd_normal (v_cmd - n^T v) - n^T dJ dq`` [m/s^2] (unweighted). Call after
        :meth:`update_reference` (it uses this cycle's errors)."""
        n = self.normal
        np.dot(n, terms.J[:3], out=row)
        d = terms.drift
        drift_n = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        # Admittance: the force error asks for a normal velocity into the board (along -n).
        v_cmd = -self.admittance_m_s_per_n * float(self._error[0])
        return self.kd_normal * (v_cmd - float(self._error[1])) - drift_n

    def compute_qp_objective(
        self, terms: DynamicsTerms, state: RobotState, dt: float
    ) -> Objective:
        A, b = self.A, self.b
        f_ref = self.update_reference(terms, state, dt)
        if not self.active:
            A[:] = 0.0
            b[:] = 0.0
            return Objective(A, b)
        A[0, :] = 0.0
        b[0] = 0.0
        if self.weight > 0.0:
            A[0, FORCE_INDEX] = 1.0
            b[0] = f_ref
            # Normal row, scaled so that its weight relative to the force row is normal_weight.
            scale = math.sqrt(self.normal_weight / self.weight)
        else:
            # The force row is off; the normal row keeps its own weight (the objective is
            # then added with weight 1, see objective_weight).
            scale = math.sqrt(self.normal_weight)
        row = self._row
        target = self.fill_normal_row(terms, row)
        np.multiply(row, scale, out=A[1, :N_DDQ])
        A[1, FORCE_INDEX] = 0.0
        b[1] = scale * target
        return Objective(A, b)

    @property
    def objective_weight(self) -> float:
        """The weight :meth:`compute_qp_objective`'s rows are added with: the task weight, or 1
        when it is 0 (the normal row, whose weight is ``normal_weight``, stays)."""
        return self.weight if self.weight > 0.0 else 1.0

    def reset(self) -> None:
        """Clear the force integrator."""
        self._integral = 0.0
