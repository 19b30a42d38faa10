"""The controller's QP of every cycle of a wiping run, recorded for solver tests and benchmarks.

:func:`record_wipe_qps` runs the wiping task of a scenario on the MuJoCo backend (lockstep, as
fast as it goes) and, after each :meth:`~qpwipe.control.controller.Controller.step`, copies the
cycle's :class:`~qpwipe.control.solver.QPProblem` (H, g, C, l, u, lb, ub) and the solution
the controller's solver returned (the scenario's ``[solver]``, warm-started, as the controller calls
it). Cycles on which the behaviour held instead of stepping (a fault's hold, the end) have no QP
and are skipped. :class:`RecordedQPs` holds the stacked arrays, in float64, and saves them to
``.npz``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.scenario import Scenario
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours.wiping import Board, WipingBehaviour
from qpwipe.control.controller import Controller
from qpwipe.control.solver import QPProblem, QPSolver, SolveStatus
from qpwipe.errors import QpwipeValueError
from qpwipe.realtime.config import LoopConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

_PROBLEM_FIELDS = ("H", "g", "C", "l", "u", "lb", "ub")
_STATUS_CODES = {status: code for code, status in enumerate(SolveStatus)}


@dataclass(slots=True)
class RecordedQPs:
    """The QPs of ``count`` control cycles, stacked along the first axis.

    Attributes:
        H (count, n, n), g (count, n), C (count, n_in, n), l, u (count, n_in),
            lb, ub (count, n): the problems (see :mod:`qpwipe.control.solver` for the form;
            x = [ddq [rad/s^2]; f_n [N]], the rows in N m).
        x: The controller's solver's solution of each (count, n).
        status: That solve's :class:`~qpwipe.control.solver.SolveStatus`, as its index in
            the enum's order (``RecordedQPs.status_of(k)`` gives the member).
        iterations: That solve's iteration count.
        tau: The total joint torque the controller commanded on that cycle [N m] (count, 7).
        t: The state's time [s]. phase: The behaviour's phase (its int value).
    """

    H: NDArray[np.float64]
    g: NDArray[np.float64]
    C: NDArray[np.float64]
    l: NDArray[np.float64]  # noqa: E741 - the problem's name for the lower row bound
    u: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    x: NDArray[np.float64]
    status: NDArray[np.int64]
    iterations: NDArray[np.int64]
    tau: NDArray[np.float64]
    t: NDArray[np.float64]
    phase: NDArray[np.int64]

    @property
    def count(self) -> int:
        """Number of recorded cycles."""
        return int(self.H.shape[0])

    def status_of(self, k: int) -> SolveStatus:
        """The recorded solve status of cycle ``k``."""
        return list(SolveStatus)[int(self.status[k])]

    def problem(self, k: int, out: QPProblem | None = None) -> QPProblem:
        """Cycle ``k``'s problem, copied into ``out`` (a new :class:`QPProblem` when None)."""
        n, n_in = self.H.shape[1], self.C.shape[1]
        problem = out if out is not None else QPProblem(n, n_in)
        for name in _PROBLEM_FIELDS:
            np.copyto(getattr(problem, name), getattr(self, name)[k])
        return problem

    def buffers(self) -> NDArray[np.float64]:
        """Every cycle's problem as a :class:`QPProblem` ``buffer`` (count, buffer size): H,
        g, C, l, u, lb, ub flattened one after another, the problem's layout."""
        return np.concatenate(
            [getattr(self, name).reshape(self.count, -1) for name in _PROBLEM_FIELDS], axis=1)

    def save(self, path: str | Path) -> None:
        """Write every array to a compressed ``.npz``."""
        np.savez_compressed(path, **{name: getattr(self, name) for name in self.__slots__})

    @classmethod
    def load(cls, path: str | Path) -> RecordedQPs:
        """Read a file written by :meth:`save`.

        Raises:
            QpwipeValueError: an array is missing (a file of another version).
        """
        with np.load(path) as data:
            missing = [name for name in cls.__slots__ if name not in data]
            if missing:
                raise QpwipeValueError(f"{path} has no {', '.join(missing)} (saved by another "
                                       "version of RecordedQPs): record the run again")
            return cls(**{name: np.array(data[name]) for name in cls.__slots__})


def record_wipe_qps(scenario: Scenario | None = None, max_cycles: int | None = None,
                    solver: QPSolver | None = None) -> RecordedQPs:
    """Run the wiping task of ``scenario`` (defaults when None) in simulation and record the
    controller's QP of every cycle it stepped, up to ``max_cycles`` control cycles; the
    controller solves with ``solver`` (the scenario's ``[solver]`` when None), whose solutions are
    recorded.

    Raises:
        QpwipeValueError: the scenario does not run the QP controller, or no QP was recorded.
    """
    scenario = scenario if scenario is not None else Scenario()
    if scenario.run.controller != "qp":
        raise QpwipeValueError("record_wipe_qps needs the QP controller, the scenario runs "
                               f"{scenario.run.controller!r}")
    robot = RobotModel(pad=scenario.scene.pad)
    controller = Controller(robot, scenario.controller, solver=solver)
    backend = MujocoBackend(scenario.scene, scenario.sensor)
    try:
        point = backend.board_surface_point
        board = Board((float(point[0]), float(point[1]), float(point[2])),
                      tuple(tuple(r) for r in backend.board_rotation.tolist()))
        behaviour = WipingBehaviour(controller, board, scenario.task)
        limit_s = scenario.run.max_duration_s or behaviour.expected_duration_s
        capacity = int(np.ceil(limit_s / backend.period_s)) + 10
        if max_cycles is not None:
            capacity = min(capacity, max_cycles + 5)
        problem = controller.problem
        n = problem.n
        arrays = {name: np.zeros((capacity, *getattr(problem, name).shape))
                  for name in _PROBLEM_FIELDS}
        x = np.zeros((capacity, n))
        status = np.zeros(capacity, dtype=np.int64)
        iterations = np.zeros(capacity, dtype=np.int64)
        torques = np.zeros((capacity, controller.command.tau_total.shape[0]))
        times = np.zeros(capacity)
        phases = np.zeros(capacity, dtype=np.int64)
        count = [0]
        stepped = [controller.diagnostics.cycle]

        def hook(cycle: int, state: RobotState, command: TorqueCommand) -> None:
            diagnostics = controller.diagnostics
            if diagnostics.cycle == stepped[0] or count[0] >= capacity:
                return  # the behaviour held: no QP this cycle
            stepped[0] = diagnostics.cycle
            k = count[0]
            for name in _PROBLEM_FIELDS:
                arrays[name][k] = getattr(problem, name)
            x[k] = controller.solver.result.x
            status[k] = _STATUS_CODES[diagnostics.status]
            iterations[k] = diagnostics.iterations
            torques[k] = command.tau_total
            times[k] = state.t
            phases[k] = int(behaviour.phase)
            count[0] = k + 1

        def should_stop() -> bool:
            return behaviour.done or behaviour.phase.name == "FAULT"

        loop = ControlLoop(behaviour, backend, LoopConfig(realtime=False, capacity=capacity),
                           on_cycle=hook)
        loop.run(max_cycles=capacity - 5, should_stop=should_stop)
    finally:
        backend.close()
    k = count[0]
    if k == 0:
        raise QpwipeValueError("record_wipe_qps: the run stepped the controller on no cycle")
    return RecordedQPs(
        **{name: array[:k].copy() for name, array in arrays.items()},
        x=x[:k].copy(), status=status[:k].copy(), iterations=iterations[:k].copy(),
        tau=torques[:k].copy(),
        t=times[:k].copy(), phase=phases[:k].copy(),
    )
