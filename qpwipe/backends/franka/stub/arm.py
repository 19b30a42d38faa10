"""The simulated arm behind the stub: the plant, the gravity compensation the robot adds, and
the hold that stops the arm where a motion ended.

Like the robot, the stub adds gravity itself: the plant receives ``tau_J_d + g(q)`` with ``g``
from the stub's own :class:`~qpwipe.robot.model.RobotModel`. While no motion runs the commanded
torque is zero above gravity and the arm holds where the motion ended: it settles under gravity
compensation plus joint damping (and a weak spring, so a plant whose model differs from the
stub's cannot drift), then, once at rest, the plant is *frozen* (not stepped) until the next
motion. Brakes are not modelled; the plant is never reset after the start (MuJoCo's board keeps
its ink).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe.backends.base import Backend
from qpwipe.backends.franka.stub.stats import StubStats
from qpwipe.errors import BackendError
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

HOLD_STIFFNESS = np.array([200.0, 200.0, 200.0, 200.0, 50.0, 50.0, 20.0])
"""Joint stiffness [N m/rad] that stops the arm where a motion ended (idle hold)."""
HOLD_DAMPING = np.array([20.0, 20.0, 20.0, 20.0, 5.0, 5.0, 2.0])
"""Joint damping [N m s/rad] of the idle hold."""
REST_SPEED = 1e-4
"""Joint speed [rad/s] below which (for :data:`REST_CYCLES` cycles) the settling arm is frozen."""
REST_CYCLES = 20
"""Consecutive cycles below :data:`REST_SPEED` after which the settling arm is frozen."""


class Arm:
    """The plant, stepped one period at a time with gravity added, or held at rest.

    Args:
        model: The stub's robot model (gravity ``g(q)``, torque limits).

    Attributes:
        gravity: ``g(q)`` at the current state [N m], shape (7,).
        tau_total: The torque the plant received in its last step (``tau_J``) [N m], shape (7,).
        settling: True while the idle hold is stepping the arm towards rest.
        revision: Counts the plant steps (what the state encoder's cached kinematics depend on).

    Args:
        model: The robot.
        stats: Where the largest true pad force [N] the plant's states report goes
            (:attr:`StubStats.peak_contact_force_n`; ``pad_normal_force_n`` of a simulated
            contact).
    """

    def __init__(self, model: RobotModel, stats: StubStats) -> None:
        self._model = model.model
        self._data = self._model.createData()
        self._tau_max = np.asarray(model.limits.tau_max, dtype=float)
        self._plant: Backend | None = None
        self._state: RobotState | None = None
        self._command = TorqueCommand()
        self._hold_q = np.zeros(7)
        self._rest_cycles = 0
        self.gravity: NDArray[np.float64] = np.zeros(7)
        self.tau_total: NDArray[np.float64] = np.zeros(7)
        self.settling = False
        self.revision = 0
        self._stats = stats

    @property
    def plant(self) -> Backend | None:
        """The plant (None before :meth:`attach`)."""
        return self._plant

    @property
    def state(self) -> RobotState:
        """The plant's latest state (raises :class:`~qpwipe.errors.BackendError` before
        :meth:`attach`)."""
        if self._state is None:
            raise BackendError("robot stub: the plant is not set up (internal error; start first)")
        return self._state

    def attach(self, plant: Backend, q0: NDArray[np.float64]) -> None:
        """Take ``plant``, reset it to ``q0`` [rad] and hold it there: ``tau_J = g(q0)``."""
        self._plant = plant
        self._state = plant.reset(q0)
        self._fill_gravity()
        np.copyto(self.tau_total, self.gravity)
        self.revision += 1

    def drive(self, tau_d: NDArray[np.float64]) -> None:
        """One period with the commanded torque ``tau_d`` [N m] above gravity."""
        plant = self._attached_plant()
        self._fill_gravity()
        cmd = self._command
        np.add(tau_d, self.gravity, out=cmd.tau_total)
        np.copyto(cmd.gravity, self.gravity)
        np.copyto(cmd.tau_without_gravity, tau_d)
        plant.write(cmd)
        np.copyto(self.tau_total, cmd.tau_total)
        self._state = state = plant.read()
        self.revision += 1
        self._record_contact(state)

    def hold(self) -> None:
        """Stop the arm where it is: it settles under the idle hold, then is frozen."""
        np.copyto(self._hold_q, self.state.q)
        self.settling = True
        self._rest_cycles = 0

    def release(self) -> None:
        """A motion takes the arm over: no more idle hold."""
        self.settling = False

    def settle_step(self) -> None:
        """One cycle of the idle hold: ``g(q) + K (q_hold - q) - D dq`` (clipped to
        ``tau_max``), zero commanded torque; frozen once at rest."""
        plant = self._attached_plant()
        state = self.state
        self._fill_gravity()
        cmd = self._command
        hold = self.gravity + HOLD_STIFFNESS * (self._hold_q - state.q)
        hold -= HOLD_DAMPING * state.dq
        np.clip(hold, -self._tau_max, self._tau_max, out=cmd.tau_total)
        np.copyto(cmd.gravity, self.gravity)
        np.subtract(cmd.tau_total, self.gravity, out=cmd.tau_without_gravity)
        plant.write(cmd)
        np.copyto(self.tau_total, cmd.tau_total)
        self._state = state = plant.read()
        self.revision += 1
        self._record_contact(state)
        if float(np.abs(state.dq).max()) < REST_SPEED:
            self._rest_cycles += 1
            if self._rest_cycles >= REST_CYCLES:
                self.settling = False
        else:
            self._rest_cycles = 0

    def _record_contact(self, state: RobotState) -> None:
        force = getattr(state, "pad_normal_force_n", 0.0)
        if force > self._stats.peak_contact_force_n:
            self._stats.peak_contact_force_n = float(force)

    def _attached_plant(self) -> Backend:
        if self._plant is None:
            raise BackendError("robot stub: the plant is not set up (internal error; start first)")
        return self._plant

    def _fill_gravity(self) -> None:
        self.gravity[:] = pin.computeGeneralizedGravity(self._model, self._data, self.state.q)


__all__ = ["HOLD_DAMPING", "HOLD_STIFFNESS", "REST_CYCLES", "REST_SPEED", "Arm"]
