"""The seed's controller: franka_ros' ``cartesian_impedance_example_controller``, as a baseline.

The law, per 1 ms cycle (all vectors in the base frame, at the tool frame):

    e        = [p - p_d ; -R vec(quat(R)^-1 quat(R_d))]      (franka_ros' orientation error)
    tau_task = J^T (-K e - D J dq)
    tau_null = (I - J^T pinv(J^T)) (k_ns (q_ns - q) - 2 sqrt(k_ns) dq)
    tau_d    = tau_task + tau_null + C(q, dq) dq              (the robot adds gravity)

with ``D = 2 sqrt(K)`` per axis, targets and stiffness low-pass filtered with factor 0.005 per
cycle, and each joint's commanded torque moved at most 1 N m per cycle from the last command
(franka_ros' ``saturateTorqueRate``). It implements the same ``step(state)`` API as
:class:`qpwipe.control.controller.Controller` and fills the same
:class:`~qpwipe.robot.state.TorqueCommand`.

A cycle is Pinocchio's ``computeAllTerms`` and one compiled call
(:func:`qpwipe.baselines._impedance_law.impedance_cycle`: state check, tool terms, law,
saturation, command, filters), so that a benchmark against it measures the law, not numpy's
per-call overhead on 7-vectors; the null-space projector is applied through a 6 x 6 solve with
``J J^T`` instead of a pseudo-inverse (see that module). :func:`orientation_error` is the
law's orientation error computed with Pinocchio's quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.baselines import _impedance_law as _law
from qpwipe.errors import InvalidStateError, QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.rotations import check_rotation
from qpwipe.robot.state import RobotState, TorqueCommand
from qpwipe.robot.state_check import STATE_OK, StateChecker

STATE_TOLERANCE_RAD = 0.05
"""How far beyond a position limit [rad] a measured joint may be before a state is refused."""
_I_KNS, _I_FILTER, _I_STEP, _I_INIT = (
    _law.SCALARS.index(name)
    for name in ("nullspace_stiffness", "filter_factor", "max_torque_step_nm", "initialised")
)


@dataclass(slots=True)
class ImpedanceConfig:
    """Gains of the franka_ros Cartesian impedance law.

    Attributes:
        translational_stiffness: K for x, y, z [N/m] (franka_ros default 200, range 0-400).
        rotational_stiffness: K for the three rotations [N m/rad] (default 10, range 0-30).
        damping_stiffness: The translational stiffness [N/m] whose critical damping
            ``2 sqrt(K)`` is used. None means ``translational_stiffness``; the seed varied K and
            left the damping at its nominal value, which is what a number here reproduces.
        damping_rotational_stiffness: The same for rotations [N m/rad]; None means
            ``rotational_stiffness``.
        nullspace_stiffness: k_ns [N m/rad] (franka_ros' dynamic-reconfigure default 0.5).
        filter_factor: Low-pass factor per cycle on targets and stiffness (0.005; 1 = off).
        max_torque_step_nm: Torque-rate saturation per cycle [N m] (1.0 = 1000 N m/s).
        dt: Control period [s].
    """

    translational_stiffness: float = 200.0
    rotational_stiffness: float = 10.0
    damping_stiffness: float | None = None
    damping_rotational_stiffness: float | None = None
    nullspace_stiffness: float = 0.5
    filter_factor: float = 0.005
    max_torque_step_nm: float = 1.0
    dt: float = 1e-3

    def __post_init__(self) -> None:
        nonnegative_float("translational_stiffness", self.translational_stiffness)
        nonnegative_float("rotational_stiffness", self.rotational_stiffness)
        if self.damping_stiffness is not None:
            nonnegative_float("damping_stiffness", self.damping_stiffness)
        if self.damping_rotational_stiffness is not None:
            nonnegative_float("damping_rotational_stiffness", self.damping_rotational_stiffness)
        nonnegative_float("nullspace_stiffness", self.nullspace_stiffness)
        if not 0.0 < self.filter_factor <= 1.0:
            raise QpwipeValueError(f"filter_factor must be in (0, 1], got {self.filter_factor}")
        positive_float("max_torque_step_nm", self.max_torque_step_nm)
        positive_float("dt", self.dt)


def orientation_error(R: NDArray[np.float64], R_d: NDArray[np.float64]) -> NDArray[np.float64]:
    """franka_ros' orientation error [rad-ish], base frame: ``-R vec(q^-1 q_d)`` with the
    quaternions' sign aligned (``vec`` is the quaternion's vector part, sin(angle/2) axis)."""
    quat = pin.Quaternion(R)
    quat_d = pin.Quaternion(R_d)
    if quat_d.coeffs() @ quat.coeffs() < 0.0:
        quat = pin.Quaternion(-quat.coeffs())
    err = quat.inverse() * quat_d
    return -R @ np.array([err.x, err.y, err.z])


class ImpedanceController:
    """franka_ros' Cartesian impedance example controller (the seed's), on qpwipe's API.

    ``step`` returns the total torque [N m] (the law's ``tau_d`` plus gravity) and fills
    :attr:`command` like :class:`qpwipe.control.controller.Controller` does; the equilibrium pose
    is set through :meth:`set_target` (position [m] and rotation, base frame) and filtered per
    cycle.

    Attributes (views of the compiled law's buffer, :data:`~qpwipe.baselines._impedance_law.LAW`,
    written by every :meth:`step`): ``position_target`` [m] and ``rotation_target``, the pose set
    by :meth:`set_target`; ``position_d`` [m] and :attr:`quat_d`, the filtered equilibrium;
    ``stiffness_target`` and ``stiffness`` [N/m x3, N m/rad x3], ``damping`` [N s/m x3,
    N m s/rad x3]; ``q_nullspace`` [rad], the null-space posture; ``tau_d_prev`` [N m], the last
    command without gravity; ``error``, the last pose error ``[p - p_d; orientation]`` [m, rad].
    """

    def __init__(self, robot: RobotModel | None = None, config: ImpedanceConfig | None = None):
        self.robot = robot if robot is not None else RobotModel()
        self.config = config if config is not None else ImpedanceConfig()
        cfg = self.config
        self.terms = DynamicsTerms(self.robot)
        self._checker = StateChecker(self.robot.limits, STATE_TOLERANCE_RAD)
        self._law = np.zeros(_law.LAW.size)
        views = _law.LAW.views(self._law)
        self._scalars = views["scalars"]
        self.q_nullspace = views["q_nullspace"]
        self.tau_d_prev = views["tau_d_prev"]
        self.position_target = views["position_target"]
        self.rotation_target = views["rotation_target"]
        self.position_d = views["position_d"]
        self._quat_d = views["quat_d"]
        self.stiffness_target = views["stiffness_target"]
        self.stiffness = views["stiffness"]
        self.damping = views["damping"]
        self.error = views["error"]
        self.command = TorqueCommand(tau_total=views["tau_total"], gravity=views["gravity"],
                                     tau_without_gravity=views["tau_without_gravity"])
        views["q_lo"][:] = self.robot.limits.q_min - STATE_TOLERANCE_RAD
        views["q_hi"][:] = self.robot.limits.q_max + STATE_TOLERANCE_RAD
        self.q_nullspace[:] = self.robot.q_home
        self.rotation_target[:] = np.eye(3)
        self._quat_d[:] = (0.0, 0.0, 0.0, 1.0)
        self.stiffness_target[:3] = cfg.translational_stiffness
        self.stiffness_target[3:] = cfg.rotational_stiffness
        self.stiffness[:] = self.stiffness_target
        k_dt = cfg.translational_stiffness
        if cfg.damping_stiffness is not None:
            k_dt = cfg.damping_stiffness
        k_dr = cfg.rotational_stiffness
        if cfg.damping_rotational_stiffness is not None:
            k_dr = cfg.damping_rotational_stiffness
        self.damping[:] = 2.0 * np.sqrt(np.array([k_dt] * 3 + [k_dr] * 3))
        self.nullspace_stiffness = cfg.nullspace_stiffness
        self._scalars[_I_FILTER] = cfg.filter_factor
        self._scalars[_I_STEP] = cfg.max_torque_step_nm
        self._initialised = False
        self._cycle_args = (*self.terms.pinocchio_views, self.terms.buffer, self._law)

    @property
    def nullspace_stiffness(self) -> float:
        """k_ns [N m/rad], the null-space posture stiffness (damping ``2 sqrt(k_ns)``)."""
        return float(self._scalars[_I_KNS])

    @nullspace_stiffness.setter
    def nullspace_stiffness(self, value: float) -> None:
        self._scalars[_I_KNS] = nonnegative_float("nullspace_stiffness", value)

    @property
    def quat_d(self) -> pin.Quaternion:
        """The filtered equilibrium orientation (a copy), base frame."""
        return pin.Quaternion(self._quat_d.copy())

    @property
    def _initialised(self) -> bool:
        return bool(self._scalars[_I_INIT])

    @_initialised.setter
    def _initialised(self, value: bool) -> None:
        self._scalars[_I_INIT] = 1.0 if value else 0.0

    def set_target(self, position: NDArray[np.float64], rotation: NDArray[np.float64] | None = None
                   ) -> None:
        """Set the equilibrium pose target (base frame, [m]); it is reached through the filter."""
        self.position_target[:] = finite_vector("position", position, 3)
        if rotation is not None:
            self.rotation_target[:] = check_rotation("rotation", rotation)
        if not self._initialised:
            self.position_d[:] = self.position_target
            self._quat_d[:] = pin.Quaternion(self.rotation_target).coeffs()
            self._initialised = True

    def set_stiffness(self, translational: float, rotational: float | None = None) -> None:
        """Change the stiffness target [N/m, N m/rad]; the damping stays as configured."""
        self.stiffness_target[:3] = nonnegative_float("translational", translational)
        if rotational is not None:
            self.stiffness_target[3:] = nonnegative_float("rotational", rotational)

    def reset(self, tau_d_prev: NDArray[np.float64] | None = None) -> None:
        """Forget the last command (zero torque above gravity by default) and the filters."""
        self.tau_d_prev[:] = 0.0 if tau_d_prev is None else finite_vector(
            "tau_d_prev", tau_d_prev, 7)
        self._initialised = False

    def check_state(self, state: RobotState) -> None:
        """Raise :class:`~qpwipe.errors.InvalidStateError` naming the field if ``state`` is
        unusable (NaN/inf, a wrong shape or a joint beyond its limit)."""
        self._checker.check(state)

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """One cycle of the impedance law; returns the total torque [N m], gravity included
        (the same array as ``self.command.tau_total``, overwritten next cycle).

        Raises:
            InvalidStateError: the state has NaN/inf, a wrong shape or a joint beyond its limit;
                the controller is unchanged.
        """
        terms = self.terms
        try:
            # NaN/inf or a joint beyond its limit pass through Pinocchio (its data is rewritten
            # next cycle) and are refused by the compiled call before it writes anything; what
            # Pinocchio or the call's signature refuse (shape, dtype, type) is named here
            pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
            code = _law.impedance_cycle(state.q, state.dq, state.f_ext, state.t,
                                        *self._cycle_args)
        except (TypeError, ValueError, RuntimeError) as error:
            self._checker.check(state)
            raise InvalidStateError("q, dq, f_ext", str(error)) from error
        if code != STATE_OK:
            self._checker.check(state)
            raise InvalidStateError("q, dq, f_ext, t", "refused by the state check")
        self.command.safe = False
        return self.command.tau_total

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """Safe hold: gravity plus joint damping, within the 1 N m per cycle rate."""
        self._checker.check(state)
        self.terms.update(state.q, state.dq)
        step = self.config.max_torque_step_nm
        tau_d = self.tau_d_prev + np.clip(-5.0 * state.dq - self.tau_d_prev, -step, step)
        self.tau_d_prev[:] = tau_d
        self.command.set_total(tau_d + self.terms.g, self.terms.g)
        self.command.safe = True
        return self.command.tau_total

