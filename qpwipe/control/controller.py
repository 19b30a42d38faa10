"""The QP controller: one weighted QP per 1 ms cycle, ``Controller.step(state) -> tau``.

See docs/formulation.md for the formulation. In short, the QP variable is
``x = [ddq (7) [rad/s^2]; f_n [N]]`` and the torque follows from the rigid-body dynamics with
the measured contact wrench, ``tau = M ddq + h + J_lin^T f_fric - J_lin^T n f_n``
(:mod:`qpwipe.control.torque_map`), where ``f_fric`` is the measured sliding friction fed
forward (:mod:`qpwipe.control.friction`) and ``f_n`` the normal force the robot commands along
``-n``. The tasks (:mod:`qpwipe.control.tasks`: tracking, force, posture, regularisation, and
any of your own) make the cost; joint position, velocity, torque and torque-rate limits
(:mod:`qpwipe.control.limits`, and any of your own) are hard constraints. One compiled call
assembles the built-in parts (:mod:`qpwipe.control.assembly`).

Torque convention: :meth:`Controller.step` returns the *total* joint torque [N m], gravity
included, and fills :attr:`Controller.command` with both conventions; give that command to a
backend's ``write`` and the backend picks what it needs (a simulator the total torque, a Franka
robot the torque without gravity).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import NoReturn

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, nonnegative_float
from qpwipe.control.added import AddedLimit, AddedTask, assemble_added, checked_part
from qpwipe.control.assembly import CORE, PARTS, assemble, finish
from qpwipe.control.config import ControllerConfig
from qpwipe.control.contact import ContactSwitch
from qpwipe.control.diagnostics import SCALAR_FIELDS, StepDiagnostics
from qpwipe.control.friction import FrictionFeedforward
from qpwipe.control.limits import JointAccelerationBounds, Limit, TorqueBounds
from qpwipe.control.qp.active_set_solver import ActiveSetSolver
from qpwipe.control.qp.fused_step import FusedStep
from qpwipe.control.qp.solvers import make_solver
from qpwipe.control.reference import PoseReference
from qpwipe.control.safe_stop import SafeStop
from qpwipe.control.solver import QPProblem, QPSolver, SolveStatus
from qpwipe.control.tasks import (
    N_DDQ,
    N_VARIABLES,
    CartesianTrackingTask,
    NormalForceTask,
    PostureTask,
    RegularizationTask,
    Task,
)
from qpwipe.control.tasks.task import rows_residual
from qpwipe.control.tasks.tracking import check_axis_weights
from qpwipe.control.torque_map import COMMAND
from qpwipe.errors import QpwipeValueError, TaskNotFound
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.rotations import check_rotation
from qpwipe.robot.state import RobotState, TorqueCommand
from qpwipe.robot.state_check import StateChecker

__all__ = ["ContactSwitch", "Controller", "ControllerConfig", "StepDiagnostics"]

_BUILTIN_TASKS = ("tracking", "force", "posture", "regularization")
_PROBLEM_FIELDS = ["H", "g", "C", "l", "u", "lb", "ub"]


class Controller:
    """QP-based task-space torque controller for a 7-DoF Franka arm.

    Args:
        robot: The robot model (a default Panda with the wiping pad when None).
        config: Gains, weights and margins.
        solver: Another QP solver (e.g. :class:`~qpwipe.control.solver.QpsolversSolver`), of
            8 variables and ``7 + `` the limits' rows; by default the one
            ``config.solver.name`` names, built once and warm-started.
        tasks: Tasks of your own, after the built-in ones (:meth:`add_task`).
        limits: Limits of your own, rows after the torque rows (:meth:`add_limit`).

    Usage::

        ctrl = Controller()
        ctrl.tracking.set_reference(p, v, a, R)      # base frame, m, m/s, m/s^2
        tau = ctrl.step(state)                       # total torque [N m], gravity included
        backend.write(ctrl.command)                  # the backend picks its convention
    """

    def __init__(
        self,
        robot: RobotModel | None = None,
        config: ControllerConfig | None = None,
        solver: QPSolver | None = None,
        tasks: Iterable[Task] = (),
        limits: Iterable[Limit] = (),
    ) -> None:
        self.robot = robot if robot is not None else RobotModel()
        self.config = config if config is not None else ControllerConfig()
        cfg = self.config
        limits_of_robot = self.robot.limits
        self.terms = DynamicsTerms(self.robot)
        self.parts_buffer = np.zeros(PARTS.size)
        """Every built-in part's parameters and state (:data:`~qpwipe.control.assembly.PARTS`)."""
        parts = PARTS.views(self.parts_buffer)
        core = CORE.views(parts["core"])
        core["dt"][...] = cfg.dt
        self._dt = cfg.dt
        self.tracking = CartesianTrackingTask(
            weight=cfg.tracking_weight, kp_pos=cfg.kp_pos, kd_pos=cfg.kd_pos,
            kp_rot=cfg.kp_rot, kd_rot=cfg.kd_rot, ki_pos=cfg.ki_pos,
            position_integral_limit_m_s2=cfg.position_integral_limit_m_s2,
            buffer=parts["tracking"],
        )
        self.force = NormalForceTask(
            weight=cfg.force_weight, kp_force=cfg.kp_force, ki_force=cfg.ki_force,
            force_integral_limit_n=cfg.force_integral_limit_n, kd_normal=cfg.kd_normal,
            normal_weight=cfg.normal_weight, max_force_n=cfg.max_force_n,
            admittance_m_s_per_n=cfg.admittance_m_s_per_n, buffer=parts["force"],
        )
        self.posture = PostureTask(
            self.robot.q_home, weight=cfg.posture_weight, kp_posture=cfg.kp_posture,
            kd_posture=cfg.kd_posture, buffer=parts["posture"],
        )
        self.regularization = RegularizationTask(weight=cfg.regularization_weight,
                                                 buffer=parts["regularization"])
        self.acceleration_bounds = JointAccelerationBounds(
            limits_of_robot, cfg.dt, cfg.position_margin_rad, cfg.velocity_margin,
            cfg.braking_fraction, buffer=parts["joint_bounds"],
        )
        self.torque_bounds = TorqueBounds(limits_of_robot, cfg.dt, cfg.torque_margin,
                                          cfg.rate_margin, buffer=parts["torque_bounds"])
        self.friction = FrictionFeedforward(
            cfg.dt, cfg.friction_compensation, cfg.friction_max_coefficient,
            cfg.sliding_speed_m_s, cfg.wrench_filter_hz, buffer=parts["friction"],
        )
        self.safe_stop = SafeStop(limits_of_robot, cfg.safe_brake_time_s, cfg.safe_damping,
                                  cfg.dt)
        """The safe hold's braking law (:meth:`hold`, and a failed solve's fallback)."""
        self.tasks: dict[str, Task] = {
            t.name: t for t in (self.tracking, self.force, self.posture, self.regularization)
        }
        """Every task by name: the built-in ones, then those added."""
        self.limits: dict[str, Limit] = {}
        """The limits added, by name (the joint and torque limits are always there)."""
        self._extra_tasks: list[AddedTask] = []
        self._limit_rows: list[AddedLimit] = []
        self._own_solver = solver is None
        self.solver: QPSolver = (
            solver if solver is not None else make_solver(cfg.solver, N_VARIABLES, N_DDQ)
        )
        self.command = TorqueCommand()
        self._command_buffer = np.zeros(COMMAND.size)
        command = COMMAND.views(self._command_buffer)
        self.command.tau_total = command["tau_total"]
        self.command.gravity = command["gravity"]
        self.command.tau_without_gravity = command["tau_without_gravity"]
        self._active = np.zeros((4, N_DDQ), dtype=bool)
        diag = self.diagnostics = StepDiagnostics()
        diag.results = core["results"]
        diag.tracking_error = self.tracking.error
        diag.torque_upper_active, diag.torque_lower_active = self._active[0], self._active[1]
        diag.acceleration_upper_active = self._active[2]
        diag.acceleration_lower_active = self._active[3]
        diag.added_residuals = self._added_residuals
        self._state_checker = StateChecker(limits_of_robot, cfg.state_limit_tolerance_rad)
        for limit in limits:
            checked_part(limit, Limit, self.limits)
            self.limits[limit.name] = limit
        self._size_problem()
        for task in tasks:
            self.add_task(task)

    # ----------------------------------------------------------------- configuration
    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self._dt

    @property
    def tau_d_prev(self) -> NDArray[np.float64]:
        """The last torque commanded without gravity [N m] (7,): the rate limit's memory."""
        return self.torque_bounds.tau_d_prev

    def task(self, name: str) -> Task:
        """Return the task called ``name``; raises :class:`TaskNotFound` listing valid names."""
        try:
            return self.tasks[name]
        except KeyError:
            raise TaskNotFound(f"no task {name!r}; tasks are {sorted(self.tasks)}") from None

    def set_task_weight(self, name: str, weight: float) -> None:
        """Change a task's weight at run time (>= 0; the regularisation must stay > 0)."""
        w = nonnegative_float(f"{name}.weight", weight)
        task = self.task(name)
        if task is self.regularization and w <= 0.0:
            raise QpwipeValueError("regularization weight must be > 0: it keeps the QP convex")
        task.weight = w

    def set_task_gains(self, name: str, **gains: float) -> None:
        """Change gains of a task by name, e.g. ``set_task_gains("tracking", kp_pos=400)``."""
        self.task(name).set_gains(**gains)

    def add_task(self, task: Task) -> None:
        """Add a task of your own (a :class:`~qpwipe.control.tasks.Task`), assembled after the
        built-in ones every cycle: through its compiled law when it has one (inside the fused
        step: the built-ins' speed), else through its Python ``compute_qp_objective``.

        Raises:
            QpwipeValueError: not a Task, its name is taken, or its ``rows_function`` is not
                compiled for :data:`~qpwipe.control.tasks.task.ROWS_SIGNATURE`.
        """
        rows = checked_part(task, Task, self.tasks)
        self.tasks[task.name] = task
        self._extra_tasks.append((task, rows))
        self._fuse()

    def remove_task(self, name: str) -> Task:
        """Remove the task added under ``name`` and return it (a built-in task stays: set its
        weight to 0 instead)."""
        task = self.task(name)
        if name in _BUILTIN_TASKS:
            raise QpwipeValueError(
                f"{name!r} is a built-in task: set its weight to 0 (set_task_weight) instead"
            )
        del self.tasks[name]
        self._extra_tasks = [(t, rows) for t, rows in self._extra_tasks if t is not task]
        self._fuse()
        return task

    def add_limit(self, limit: Limit) -> None:
        """Add a limit of your own (a :class:`~qpwipe.control.limits.Limit`): its rows follow
        the torque rows. The QP grows by its rows and the default solver is built again (the
        next step initialises it); a solver given to the constructor cannot grow.

        Raises:
            QpwipeValueError: not a Limit, its name is taken, its ``rows_function`` is not
                compiled for ``LIMIT_ROWS_SIGNATURE``, or the solver was given.
        """
        checked_part(limit, Limit, self.limits)
        if not self._own_solver:
            raise QpwipeValueError(
                "add_limit: this controller's solver was given to it and has a fixed size; "
                "construct the controller with limits=[...] and a solver of that size"
            )
        self.limits[limit.name] = limit
        self._size_problem()

    def remove_limit(self, name: str) -> Limit:
        """Remove the limit added under ``name`` and return it (the QP shrinks; see
        :meth:`add_limit`)."""
        if name not in self.limits:
            raise QpwipeValueError(f"no limit {name!r}; limits are {sorted(self.limits)}")
        if not self._own_solver:
            raise QpwipeValueError("remove_limit: this controller's solver has a fixed size")
        limit = self.limits.pop(name)
        self._size_problem()
        return limit

    def enter_contact(
        self,
        board_rotation: NDArray[np.float64],
        desired_force_n: float,
        axis_weights: NDArray[np.float64] | None = None,
    ) -> None:
        """Hand the board normal to the force task and press with ``desired_force_n`` [N]:
        ``contact_switch(board_rotation, axis_weights).enter(desired_force_n)``."""
        self.contact_switch(board_rotation, axis_weights).enter(desired_force_n)

    def leave_contact(self, board_rotation: NDArray[np.float64] | None = None) -> None:
        """Track all six axes again and stop regulating the force."""
        R = self.tracking.selection_rotation if board_rotation is None else board_rotation
        self.contact_switch(R).leave()

    def contact_switch(
        self,
        board_rotation: NDArray[np.float64],
        axis_weights: NDArray[np.float64] | None = None,
    ) -> ContactSwitch:
        """:meth:`enter_contact` and :meth:`leave_contact` checked once, switched later.

        A state machine that knows its board before it runs makes the switch then and calls
        ``enter()``/``leave()`` on the 1 kHz path: they only copy checked arrays, where the
        checks cost 15 µs, and 200-450 µs when their code has not run for seconds.

        Args:
            board_rotation: Board frame in the base frame (columns: in-plane x, in-plane y,
                normal out of the board).
            axis_weights: Tracking axis weights in contact [x, y, z, rx, ry, rz] (board-frame
                linear axes); by default the normal axis z is released, the rest tracked.

        Raises:
            QpwipeValueError: ``board_rotation`` is not a rotation matrix, or the weights are
                not six finite numbers >= 0.
        """
        R = check_rotation("board_rotation", board_rotation)
        weights = (np.array([1.0, 1.0, 0.0, 1.0, 1.0, 1.0]) if axis_weights is None
                   else check_axis_weights(axis_weights))
        return ContactSwitch(self.tracking, self.force, self.parts_buffer, R, weights)

    @property
    def in_contact(self) -> bool:
        """True while the force task regulates the normal force."""
        return self.force.active

    def reset(self, tau_d_prev: NDArray[np.float64] | None = None) -> None:
        """Forget integrators, the wrench filter and the rate limiter's memory.

        Args:
            tau_d_prev: Last torque commanded *without gravity* [N m]; zero (the robot at rest
                under its own gravity compensation) by default.
        """
        self.tau_d_prev[:] = 0.0 if tau_d_prev is None else finite_vector(
            "tau_d_prev", tau_d_prev, N_DDQ
        )
        for task in self.tasks.values():
            task.reset()
        self.friction.reset()
        self.diagnostics.cycle = 0

    def warm_up(
        self,
        state: RobotState,
        steps: int = 3,
        reference: PoseReference | None = None,
    ) -> None:
        """Pay the first-call costs before the first cycle, leaving the controller as it was.

        A process's first :meth:`step` costs 1-2 ms, not tens of µs (first calls, proxsuite's
        ``init``, cold caches); a loop calls this before its first tick
        (:attr:`qpwipe.realtime.loop.LoopConfig.warm_up_steps`). Runs ``steps`` steps on
        ``state`` tracking ``reference`` (the same QP each time) and one :meth:`hold`, then
        restores every buffer (parts, added parts, command) and the diagnostics. The solver
        stays warm: with the first cycle's ``reference``, the first QP solves in one iteration.

        Args:
            state: A state like the first cycle's (e.g. ``Backend.peek()``).
            steps: Warm-up steps (>= 1).
            reference: The tool reference of the first cycle (copied); None holds the tool's
                pose at ``state`` at rest.

        Raises:
            InvalidStateError: ``state`` is unusable (see :meth:`step`); nothing is changed.
            QpwipeValueError: ``steps`` is not an int >= 1, or ``reference`` is not a
                :class:`~qpwipe.control.reference.PoseReference`.
        """
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise QpwipeValueError(f"warm_up: steps must be an int >= 1, got {steps!r}")
        if reference is not None and not isinstance(reference, PoseReference):
            raise QpwipeValueError(
                f"warm_up: reference must be a PoseReference, got {type(reference).__name__}"
            )
        self.check_state(state)
        buffers = [self.parts_buffer, self._command_buffer, self._active]
        buffers += [task.buffer for task, _ in self._extra_tasks]
        buffers += [limit.buffer for limit in self.limits.values()]
        saved = [(buffer, buffer.copy()) for buffer in buffers]
        safe = self.command.safe
        diag = self.diagnostics
        scalars = {name: getattr(diag, name) for name in SCALAR_FIELDS}
        try:
            if reference is None:
                pose = self.robot.tool_pose(state.q)
                self.tracking.set_reference(pose.translation, rotation=pose.rotation)
            else:
                self.tracking.reference.copy(reference)
            held = [buffer.copy() for buffer in buffers]
            for _ in range(steps):
                for buffer, copy in zip(buffers, held, strict=True):
                    buffer[...] = copy  # every warm-up step solves the same QP
                self.step(state)
            self.hold(state)  # and a stop's first command
        finally:
            for buffer, copy in saved:
                buffer[...] = copy
            self.command.safe = safe
            for name, value in scalars.items():
                setattr(diag, name, value)

    # ----------------------------------------------------------------- the 1 kHz path
    def check_state(self, state: RobotState) -> None:
        """Raise :class:`InvalidStateError` naming the field if ``state`` is unusable."""
        self._state_checker.check(state)

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """Compute this cycle's joint torques from ``state``.

        Returns:
            The total joint torque [N m] (7,), gravity included; the same array as
            ``self.command.tau_total`` (overwritten next cycle). ``self.command`` also holds the
            torque without gravity that a Franka robot expects.

        Raises:
            InvalidStateError: ``state`` has NaN/inf, a wrong shape, or a joint beyond its
                limit by more than ``state_limit_tolerance_rad``; the controller is unchanged.
        """
        t0 = time.perf_counter_ns()
        terms, problem, fused = self.terms, self.problem, self._fused
        if fused is not None and fused.solver is self.solver and fused.problem is problem:
            try:  # the fused call checks the state before it writes anything
                pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
                t1 = t2 = time.perf_counter_ns()
                checked = fused.step(state)  # check, assemble (added laws), solve, finish
            except Exception:
                self._state_checker.check(state)  # a state's fault named, else the error again
                raise
            result = checked if checked is not None else self._refuse(state)
        else:
            fused = None
            self._state_checker.check(state)
            pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
            t1 = time.perf_counter_ns()
            assemble(state.q, state.dq, state.f_ext, terms.pinocchio_addresses, terms.buffer,
                     self.parts_buffer, problem.buffer)
            if self._extra_tasks or self._limit_rows:
                assemble_added(self._extra_tasks, self._limit_rows, terms, problem, state,
                               self._dt)
            t2 = time.perf_counter_ns()
            result = self.solver.solve(problem)
        diag = self.diagnostics
        diag.cycle += 1
        diag.status = result.status
        diag.iterations = result.iterations
        diag.solve_time_us = result.solve_time_us
        if result.status is SolveStatus.SOLVED:
            x = result.x
            if fused is None:
                finish(x, self.parts_buffer, problem.buffer, terms.buffer,
                       self._command_buffer, self._active)
            self.command.safe = False
            diag.safe_fallback = False
        else:
            diag.failures += 1
            diag.safe_fallback = True
            self._safe_torque(state)
        t3 = time.perf_counter_ns()
        diag.dynamics_time_us = (t1 - t0) * 1e-3
        diag.build_time_us = (t2 - t1) * 1e-3
        diag.step_time_us = (t3 - t0) * 1e-3
        return self.command.tau_total

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """Safe hold torque: every joint braked to rest through the arm's dynamics, then held
        against gravity, within the torque and rate limits (:mod:`qpwipe.control.safe_stop`).

        Returns the total torque [N m]; ``self.command.safe`` is True.
        """
        self.check_state(state)
        self.terms.update(state.q, state.dq)
        self._safe_torque(state)
        return self.command.tau_total

    # ----------------------------------------------------------------- internals
    def _added_residuals(self) -> dict[str, float]:
        """The added tasks' residuals at the last step's solution (NaN after a failed solve),
        computed when asked rather than every cycle."""
        solved = self.diagnostics.status is SolveStatus.SOLVED
        x = self.solver.result.x
        return {task.name: float(rows_residual(task.A, task.b, task.w, x)) if solved else math.nan
                for task, _ in self._extra_tasks}

    def _refuse(self, state: RobotState) -> NoReturn:
        self._state_checker.check(state)  # raises InvalidStateError naming the field
        raise RuntimeError("the fused step refused a state the state check accepts")

    def _safe_torque(self, state: RobotState) -> None:
        self.safe_stop.torque(self.terms.buffer, state.dq, self.torque_bounds.buffer,
                              self._command_buffer)
        self.command.safe = True

    def _size_problem(self) -> None:
        """The QP and (unless given) the solver for 8 variables and ``7 +`` the limits' rows;
        each added limit's rows are views of the QP's."""
        n_in = N_DDQ + sum(limit.rows for limit in self.limits.values())
        self.problem = QPProblem(N_VARIABLES, n_in)
        if list(self.problem.layout.offsets) != _PROBLEM_FIELDS:
            raise RuntimeError("the QP's buffer does not have the assembly's layout")
        if self._own_solver and self.solver.n_in != n_in:
            self.solver = make_solver(self.config.solver, N_VARIABLES, n_in)
        elif (self.solver.n, self.solver.n_in) != (N_VARIABLES, n_in):
            raise QpwipeValueError(
                f"the solver was built for n={self.solver.n}, n_in={self.solver.n_in}; the QP "
                f"has n={N_VARIABLES}, n_in={n_in}"
            )
        self._limit_rows = []
        row = N_DDQ
        P = self.problem
        for limit in self.limits.values():
            views = (P.C[row:row + limit.rows], P.l[row:row + limit.rows],
                     P.u[row:row + limit.rows])
            self._limit_rows.append((limit, type(limit).rows_function, views))
            row += limit.rows
        self._fuse()

    def _fuse(self) -> None:
        """One compiled call for the assembly, the added parts' laws, the active-set solve and
        the torque; a Python part, or another solver, steps through the parts."""
        laws = [law for _, law in self._extra_tasks] + [law for _, law, _ in self._limit_rows]
        solver = self.solver
        self._fused = (FusedStep(self, solver)
                       if isinstance(solver, ActiveSetSolver) and None not in laws else None)
