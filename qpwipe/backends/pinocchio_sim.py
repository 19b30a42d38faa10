"""A rigid-body plant integrated with Pinocchio's forward dynamics (for tests and quick studies).

No contact model of its own: an optional environment callback returns the wrench the
environment applies to the tool, which is how tests build a spring wall.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, positive_float
from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.errors import BackendError, QpwipeValueError, TorqueLimitError
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

EnvironmentWrench = Callable[[pin.SE3, NDArray[np.float64]], NDArray[np.float64]]
"""``(tool pose in base frame, tool spatial velocity [v; w] base frame) -> wrench`` [N, N m]
that the environment applies to the tool, base frame, moments about the tool point."""


class PinocchioBackend(Backend):
    """Lockstep plant: each ``write`` integrates ``period_s`` with ``substeps`` semi-implicit
    Euler steps of ``pin.aba`` on the model's dynamics (plus viscous joint damping).

    Args:
        model: The robot; a private copy of its Pinocchio model is simulated (so it may be
            perturbed without touching the controller's).
        environment: Optional contact model, see :data:`EnvironmentWrench`.
        joint_damping: Viscous joint damping [N m s/rad], scalar or per joint.
        substeps: Integration steps per control period.
        mass_scale: Factor on every link's inertia, for model-error studies.
        torque_limit: What a torque beyond the model's ``limits.tau_max`` gets: ``"refuse"``
            (the default, as a Franka robot does: :class:`~qpwipe.errors.TorqueLimitError`
            naming the joint, nothing of the command applied) or ``"clip"`` (the motors'
            saturation, for the robot stub's plant).
    """

    torque_convention = TorqueConvention.TOTAL
    paces_itself = False

    def __init__(
        self,
        model: RobotModel,
        environment: EnvironmentWrench | None = None,
        joint_damping: float | NDArray[np.float64] = 0.0,
        substeps: int = 4,
        period_s: float = 1e-3,
        mass_scale: float = 1.0,
        torque_limit: Literal["refuse", "clip"] = "refuse",
    ) -> None:
        if torque_limit not in ("refuse", "clip"):
            raise QpwipeValueError(
                f"torque_limit must be 'refuse' or 'clip', got {torque_limit!r}"
            )
        self.torque_limit = torque_limit
        self._tau_max = np.asarray(model.limits.tau_max, dtype=float).copy()
        self._robot = model
        self._model = model.model.copy()
        scale = positive_float("mass_scale", mass_scale)
        for i in range(1, self._model.njoints):
            inertia = self._model.inertias[i]
            self._model.inertias[i] = pin.Inertia(
                inertia.mass * scale, inertia.lever, inertia.inertia * scale
            )
        self._data = self._model.createData()
        self._tool = model.tool_frame_id
        self._environment = environment
        self._damping = np.broadcast_to(np.asarray(joint_damping, dtype=float), (7,)).copy()
        if int(substeps) < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self._substeps = int(substeps)
        self.period_s = positive_float("period_s", period_s)
        self._tau_applied = np.zeros(7)
        self._state = RobotState(tau_J=self._tau_applied)
        self._wrench_env = np.zeros(6)
        self._tau_next = np.zeros(7)  # the submitted torque [N m], applied by advance()
        self._pending = False
        self.reset()

    def _environment_wrench(self) -> NDArray[np.float64]:
        if self._environment is None:
            self._wrench_env[:] = 0.0
            return self._wrench_env
        pin.forwardKinematics(self._model, self._data, self._state.q, self._state.dq)
        pin.updateFramePlacements(self._model, self._data)
        pose = self._data.oMf[self._tool]
        twist = pin.getFrameVelocity(
            self._model, self._data, self._tool, pin.LOCAL_WORLD_ALIGNED
        ).vector
        self._wrench_env[:] = self._environment(pose, twist)
        return self._wrench_env

    def read(self) -> RobotState:
        """Current state; ``f_ext`` is minus the environment's wrench (Franka's sign)."""
        np.negative(self._environment_wrench(), out=self._state.f_ext)
        return self._state

    def write(self, command: TorqueCommand) -> None:
        """Apply ``command.tau_total`` [N m] for one period: :meth:`submit`, :meth:`advance`."""
        self.submit(command)
        self.advance()

    def submit(self, command: TorqueCommand) -> None:
        """Take ``command.tau_total`` [N m] for the next :meth:`advance`, without advancing time.

        Raises:
            QpwipeValueError: the torque is not 7 finite numbers (nothing is changed then).
            TorqueLimitError: a torque beyond ``tau_max`` with ``torque_limit="refuse"``
                (nothing is changed then: the last command taken stays).
        """
        tau = command.tau_total
        if tau.shape != (7,) or not math.isfinite(float(tau.sum())):
            raise QpwipeValueError(
                f"TorqueCommand.tau_total must be 7 finite numbers, got {tau.tolist()}"
            )
        over = np.abs(tau) > self._tau_max
        if over.any():
            if self.torque_limit == "refuse":
                j = int(np.argmax(np.abs(tau) - self._tau_max))
                raise TorqueLimitError(
                    f"PinocchioBackend.submit at t = {self._state.t:.4f} s: joint {j + 1} torque "
                    f"{tau[j]:.6g} N m is beyond its limit +-{self._tau_max[j]} N m (tau_max); "
                    "the command was refused and nothing of it applied"
                )
            np.clip(tau, -self._tau_max, self._tau_max, out=self._tau_next)
        else:
            np.copyto(self._tau_next, tau)
        self._pending = True

    def advance(self) -> None:
        """Integrate one period with the torque :meth:`submit` took.

        Raises:
            BackendError: no command was submitted since the last step.
        """
        if not self._pending:
            raise BackendError(
                "PinocchioBackend.advance: no command submitted since the last step "
                "(call submit(command) first, or write(command) for both)"
            )
        self._pending = False
        tau = self._tau_next
        h = self.period_s / self._substeps
        s = self._state
        for _ in range(self._substeps):
            wrench = self._environment_wrench()
            pin.computeJointJacobians(self._model, self._data, s.q)
            J = pin.getFrameJacobian(self._model, self._data, self._tool, pin.LOCAL_WORLD_ALIGNED)
            tau_env = J.T @ wrench
            ddq = pin.aba(self._model, self._data, s.q, s.dq, tau + tau_env - self._damping * s.dq)
            s.dq += h * ddq
            s.q += h * s.dq
        s.t += self.period_s
        np.copyto(self._tau_applied, tau)

    def reset(self, q: NDArray[np.float64] | None = None) -> RobotState:
        """Rest at ``q`` [rad] (home by default), time 0."""
        q0 = self._robot.q_home if q is None else finite_vector("q", q, 7)
        np.copyto(self._state.q, q0)
        self._state.dq[:] = 0.0
        self._state.t = 0.0
        self._pending = False
        return self.read()

    def close(self) -> None:
        """Nothing to release."""
