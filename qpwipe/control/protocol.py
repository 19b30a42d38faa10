"""What every qpwipe controller offers the loop and the backends."""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from qpwipe.robot.state import RobotState, TorqueCommand


class TorqueController(Protocol):
    """A 1 kHz joint-torque controller.

    ``step`` and ``hold`` overwrite :attr:`command` in place and return its ``tau_total`` [N m]
    (the total joint torque, gravity included). Hand :attr:`command` to
    :meth:`qpwipe.backends.base.Backend.write`: each backend picks the torque convention it
    needs, so the same controller drives a simulator and a Franka robot unchanged.
    """

    command: TorqueCommand

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """Compute this cycle's torque from ``state``."""
        ...

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """Compute the safe hold torque (every joint braked to rest, then gravity, within the
        torque and rate limits)."""
        ...
