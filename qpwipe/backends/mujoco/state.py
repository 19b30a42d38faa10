"""The MuJoCo backend's state: a :class:`~qpwipe.robot.state.RobotState` with what only a
simulator knows (the true contact force and wrench, the ink's coverage, clipping)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from qpwipe.robot.state import RobotState


@dataclass(slots=True)
class SimRobotState(RobotState):
    """A :class:`~qpwipe.robot.state.RobotState` with the simulator's extra fields.

    Attributes:
        perturbed: True when the simulated robot is deliberately different from the controller's
            nominal model (:class:`qpwipe.backends.mujoco.config.Perturbation`).
        pad_normal_force_n: True (noise-free) force [N] with which the pad presses on the board,
            along the board's inward normal (>= 0), from the same contact sample as the ideal
            mode's ``f_ext`` before the sensor's noise and filter (what ``qpwipe wipe`` logs as
            ``f_true`` and computes its force metrics from).
        contact_wrench: True (noise-free) pad-board wrench [N, N m] (6,), as ``f_ext`` in the
            ideal mode: base frame, about the tool point, the robot-on-board sign (its component
            along the board's inward normal is ``pad_normal_force_n``).
        coverage: Fraction of the ink wiped so far, in [0, 1].
        torque_clipped: True when this cycle's command exceeded the torque limits and was clipped.
    """

    perturbed: bool = False
    pad_normal_force_n: float = 0.0
    contact_wrench: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))
    coverage: float = 0.0
    torque_clipped: bool = False

    def copy(self) -> SimRobotState:
        """Return an independent copy of this sample."""
        return SimRobotState(
            t=self.t,
            q=self.q.copy(),
            dq=self.dq.copy(),
            f_ext=self.f_ext.copy(),
            tau_J=None if self.tau_J is None else self.tau_J.copy(),
            perturbed=self.perturbed,
            pad_normal_force_n=self.pad_normal_force_n,
            contact_wrench=self.contact_wrench.copy(),
            coverage=self.coverage,
            torque_clipped=self.torque_clipped,
        )


__all__ = ["SimRobotState"]
