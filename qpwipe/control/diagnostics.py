"""What the last control cycle did: one object, overwritten in place every cycle."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from qpwipe.control.assembly import RESULTS_NAMES
from qpwipe.control.solver import SolveStatus

BUILTIN_TASKS = RESULTS_NAMES[:4]
"""The built-in tasks, in the order of their residuals in ``results``."""
_RESULT_FORCE_ERROR = RESULTS_NAMES.index("force_error_n")
_RESULT_COMMANDED_FORCE = RESULTS_NAMES.index("commanded_force_n")


@dataclass(slots=True)
class StepDiagnostics:
    """What happened in the last :meth:`~qpwipe.control.controller.Controller.step`.

    Attributes:
        cycle: Number of steps since construction or ``Controller.reset``.
        status: The QP's :class:`~qpwipe.control.solver.SolveStatus`.
        iterations: Solver iterations.
        solve_time_us, build_time_us, dynamics_time_us, step_time_us: timings [µs]:
            dynamics is Pinocchio's ``computeAllTerms`` (and the state check, but for the
            active-set solver's fused call), build the tool terms and the QP assembly (0 in
            the fused call), solve the solver's call (the fused call: the state check, the
            assembly, the solve and the torque), step the whole step.
        safe_fallback: True when the safe hold torque was returned instead of the QP's.
        failures: Total number of failed solves.
        tracking_error: Tool position error p_ref - p [m] and orientation error [rad], base,
            at the last step's assembly.
        torque_upper_active, torque_lower_active: joints whose torque bound is active.
        acceleration_upper_active, acceleration_lower_active: joints at an acceleration bound.
        results: The built-in tasks' residuals, the force error and the QP's normal force, in
            the order of :data:`qpwipe.control.assembly.RESULTS_NAMES` (read them by name
            through the properties below).
        added_residuals: What computes the residuals of the tasks added to the controller,
            by name, when :attr:`extra_residuals` is read (the controller sets it).

    The arrays are the controller's own (views, written in place by each step); the
    residuals and forces in ``results`` are those of the last successful solve.
    """

    cycle: int = 0
    status: SolveStatus = SolveStatus.NOT_RUN
    iterations: int = 0
    solve_time_us: float = 0.0
    build_time_us: float = 0.0
    dynamics_time_us: float = 0.0
    step_time_us: float = 0.0
    safe_fallback: bool = False
    failures: int = 0
    tracking_error: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))
    torque_upper_active: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(7, bool))
    torque_lower_active: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(7, bool))
    acceleration_upper_active: NDArray[np.bool_] = field(
        default_factory=lambda: np.zeros(7, bool)
    )
    acceleration_lower_active: NDArray[np.bool_] = field(
        default_factory=lambda: np.zeros(7, bool)
    )
    results: NDArray[np.float64] = field(
        default_factory=lambda: np.zeros(len(RESULTS_NAMES))
    )
    added_residuals: Callable[[], dict[str, float]] | None = field(default=None, repr=False)

    @property
    def extra_residuals(self) -> dict[str, float]:
        """The residuals of the tasks added to the controller, by name, at the last step's
        solution (NaN after a failed solve): computed when read, so that an added task costs
        the step nothing after the solve."""
        return self.added_residuals() if self.added_residuals is not None else {}

    @property
    def task_residuals(self) -> dict[str, float]:
        """Each task's residual at the solution, by task name: the norm of its rows' errors
        ``A x - b`` over the rows in use (weights not applied), in the task's units."""
        values = self.results[:len(BUILTIN_TASKS)]
        residuals = {
            name: float(value) for name, value in zip(BUILTIN_TASKS, values, strict=True)
        }
        residuals.update(self.extra_residuals)
        return residuals

    @property
    def force_error_n(self) -> float:
        """Desired minus measured pressing force [N] (0 when not in contact)."""
        return float(self.results[_RESULT_FORCE_ERROR])

    @property
    def commanded_force_n(self) -> float:
        """The QP's normal force f_n [N]."""
        return float(self.results[_RESULT_COMMANDED_FORCE])


SCALAR_FIELDS = ("cycle", "status", "iterations", "solve_time_us", "build_time_us",
                 "dynamics_time_us", "step_time_us", "safe_fallback", "failures")
"""The fields a warm-up saves and restores (the arrays are the controller's own buffers)."""
