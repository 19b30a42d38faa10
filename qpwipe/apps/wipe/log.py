"""The wipe job's per-cycle log: :class:`WipeLog`, filled from the loop's hook."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.behaviours.wiping import WipingBehaviour
from qpwipe.control.solver import SolveStatus
from qpwipe.robot.state import RobotState, TorqueCommand

_STATUS_CODES = {status: i for i, status in enumerate(SolveStatus)}

LOG_FIELDS = ("t", "phase", "q", "dq", "tau", "tau_cmd", "p_des", "p_act", "f_des", "f_meas",
              "f_ext", "solver_status", "solve_us", "step_us", "safe", "coverage")
"""The arrays of a :class:`WipeLog`, in the order ``log.npz`` and ``log.stream`` hold them."""


class WipeLog:
    """Per-cycle log in preallocated arrays (filled by :meth:`record` from the loop's hook).

    Attributes (first ``n`` rows valid): ``t`` [s], ``phase`` (:class:`Phase` value), ``q``
    [rad], ``dq`` [rad/s], ``tau`` total torque [N m], ``tau_cmd`` torque without gravity
    [N m], ``p_des`` and ``p_act`` tool position [m] (base frame), ``f_des`` and ``f_meas``
    pressing force [N], ``f_true`` the true pressing force [N] (the simulator's contact force
    along the board normal, at the sample the measurement was taken from; zeros and left out
    of :meth:`arrays` when the backend has none, see ``true_force``), ``f_ext`` measured wrench
    [N, N m] (base frame, Franka's sign), ``solver_status`` (index into :class:`SolveStatus`),
    ``solve_us`` and ``step_us`` [µs], ``safe`` (safe-hold cycles).

    Args:
        capacity: Rows allocated.
        behaviour: The behaviour whose references and measured force are logged.
        true_force: The backend's states carry the true pressing force
            (``pad_normal_force_n``, as :class:`~qpwipe.backends.mujoco.SimRobotState`).
    """

    def __init__(self, capacity: int, behaviour: WipingBehaviour,
                 true_force: bool = False) -> None:
        self.capacity = capacity
        self.has_true_force = true_force
        self.n = 0
        self.behaviour = behaviour
        c = capacity
        self.t = np.zeros(c)
        self.phase = np.zeros(c, dtype=np.int8)
        self.q = np.zeros((c, 7))
        self.dq = np.zeros((c, 7))
        self.tau = np.zeros((c, 7))
        self.tau_cmd = np.zeros((c, 7))
        self.p_des = np.zeros((c, 3))
        self.p_act = np.zeros((c, 3))
        self.f_des = np.zeros(c)
        self.f_meas = np.zeros(c)
        self.f_true = np.zeros(c)
        self.f_ext = np.zeros((c, 6))
        self.solver_status = np.zeros(c, dtype=np.int8)
        self.solve_us = np.zeros(c)
        self.step_us = np.zeros(c)
        self.safe = np.zeros(c, dtype=bool)
        self.coverage = np.zeros(c)
        self._coverage_source: Callable[[], float] | None = None
        self._diag = getattr(behaviour.controller, "diagnostics", None)

    @property
    def has_coverage(self) -> bool:
        """True when the backend reports the cleaning coverage (a simulator with ink)."""
        return self._coverage_source is not None

    def set_coverage_source(self, source: Callable[[], float] | None) -> None:
        """Where :meth:`record` reads the cleaning coverage (a sim backend's ``coverage``)."""
        self._coverage_source = source

    def record(self, cycle: int, state: RobotState, command: TorqueCommand) -> None:
        """The loop's ``on_cycle`` hook: copy this cycle into row ``n``."""
        i = self.n
        if i >= self.capacity:
            return
        b = self.behaviour
        self.t[i] = state.t
        self.phase[i] = int(b.phase)
        self.q[i] = state.q
        self.dq[i] = state.dq
        self.tau[i] = command.tau_total
        self.tau_cmd[i] = command.tau_without_gravity
        self.p_des[i] = b.reference_position
        self.p_act[i] = b.controller.terms.position
        self.f_des[i] = b.desired_force_n
        self.f_meas[i] = b.measured_force_n
        if self.has_true_force:
            self.f_true[i] = state.pad_normal_force_n  # type: ignore[attr-defined]
        self.f_ext[i] = state.f_ext
        self.safe[i] = command.safe
        diag = self._diag
        if diag is not None:
            self.solver_status[i] = _STATUS_CODES[diag.status]
            self.solve_us[i] = diag.solve_time_us
            self.step_us[i] = diag.step_time_us
        if self._coverage_source is not None:
            self.coverage[i] = self._coverage_source()
        self.n = i + 1

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The valid rows of every array, by name."""
        n = self.n
        return {name: getattr(self, name)[:n] for name in self.field_names}

    @property
    def field_names(self) -> tuple[str, ...]:
        """The arrays this log fills, in the order ``log.npz`` and ``log.stream`` hold them:
        :data:`LOG_FIELDS`, and ``f_true`` when the backend gives the true force."""
        return (*LOG_FIELDS, "f_true") if self.has_true_force else LOG_FIELDS
