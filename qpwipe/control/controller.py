"""The QP controller: one weighted QP per 1 ms cycle, ``Controller.step(state) -> tau``.

See docs/formulation.md for the formulation. In short, the QP variable is
``x = [ddq (7) [rad/s^2]; f_n [N]]`` and the torque follows from the rigid-body dynamics with
the measured contact wrench,

    tau = M ddq + h + J_lin^T f_fric - J_lin^T n f_n

where ``f_fric`` is the sliding friction along the reference's sliding direction, the
measured friction coefficient times the latest measured pressing force (compensated instead of
fought with stiffness) and ``f_n`` is the normal force the robot
commands along ``-n``. The tasks (tracking, force, posture, regularisation)
make the cost; joint position, velocity, torque and torque-rate limits are hard constraints.

Torque convention: :meth:`Controller.step` returns the *total* joint torque [N m], gravity
included, and fills :attr:`Controller.command` with both conventions; give that command to a
backend's ``write`` and the backend picks what it needs (a simulator the total torque, a Franka
robot the torque without gravity).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.control import _kernels
from qpwipe.control._packed import Packed, PackedArray, PackedBool, PackedFloat
from qpwipe.control.constraints import JointAccelerationBounds, TorqueBounds
from qpwipe.control.safe_stop import SafeStop
from qpwipe.control.solver import ProxQPSolver, QPProblem, QPSolver, SolverSettings, SolveStatus
from qpwipe.control.tasks import (
    FORCE_INDEX,
    N_DDQ,
    N_VARIABLES,
    CartesianTrackingTask,
    NormalForceTask,
    PostureTask,
    RegularizationTask,
    Task,
)
from qpwipe.errors import QpwipeValueError, TaskNotFound
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.rotations import check_rotation
from qpwipe.robot.state import RobotState, TorqueCommand
from qpwipe.robot.state_check import StateChecker


@dataclass(slots=True)
class ControllerConfig:
    """Gains, weights and limits of the QP controller (every field has a unit).

    Attributes:
        dt: Control period [s].
        tracking_weight, force_weight, posture_weight, regularization_weight: task weights.
        kp_pos [1/s^2], kd_pos [1/s], kp_rot [1/s^2], kd_rot [1/s], ki_pos [1/s^3]:
            tracking gains (desired-acceleration PD(I) on the tool).
        kp_force [-], ki_force [1/s], force_integral_limit_n [N], max_force_n [N]:
            force PI; ``max_force_n`` bounds the commanded normal force.
        kd_normal [1/s], normal_weight: damping of the normal motion while in contact.
        admittance_m_s_per_n [m/(s N)]: normal velocity asked per newton of force error (0 =
            pure explicit force control).
        posture_kp [1/s^2], posture_kd [1/s]: posture task gains.
        friction_compensation [-]: fraction of the measured sliding friction fed forward while
            in contact (1 = full compensation, 0 = none); see :meth:`_friction_feedforward`.
        friction_max_coefficient [-]: the fed-forward friction's coefficient (filtered
            friction over filtered pressing force) is at most this.
        sliding_speed_m_s [m/s]: below this in-plane reference speed nothing is fed forward.
        wrench_filter_hz [Hz]: first-order low-pass on the measured wrench from which the
            friction feedforward estimates its coefficient (0 = off); the feedforward's scale
            is the latest pressing force, and the force task uses the unfiltered measurement.
        safe_damping [N m s/rad]: joint damping of the safe hold torque.
        safe_brake_time_s [s]: time constant of the safe hold's braking of every joint to
            rest (:class:`~qpwipe.control.safe_stop.SafeStop`).
        position_margin_rad [rad], velocity_margin [-], braking_fraction [-],
            torque_margin [-], rate_margin [-]: margins of the hard limits.
        state_limit_tolerance_rad [rad]: how far beyond a position limit a state may be
            before ``step`` rejects it.
        solver: proxsuite settings.
    """

    dt: float = 1e-3
    tracking_weight: float = 1.0
    force_weight: float = 1.0
    posture_weight: float = 1e-3
    regularization_weight: float = 1e-6
    kp_pos: float = 900.0
    kd_pos: float = 60.0
    kp_rot: float = 400.0
    kd_rot: float = 40.0
    ki_pos: float = 6000.0
    kp_force: float = 0.2
    ki_force: float = 30.0
    force_integral_limit_n: float = 20.0
    max_force_n: float = 60.0
    kd_normal: float = 20.0
    admittance_m_s_per_n: float = 0.0
    normal_weight: float = 1.0
    posture_kp: float = 25.0
    posture_kd: float = 10.0
    friction_compensation: float = 1.0
    friction_max_coefficient: float = 1.0
    sliding_speed_m_s: float = 1e-3
    wrench_filter_hz: float = 30.0
    safe_damping: float = 5.0
    safe_brake_time_s: float = 0.05
    position_margin_rad: float = 0.02
    velocity_margin: float = 0.05
    braking_fraction: float = 0.5
    torque_margin: float = 0.02
    rate_margin: float = 0.05
    state_limit_tolerance_rad: float = 0.05
    solver: SolverSettings = field(default_factory=SolverSettings)

    def __post_init__(self) -> None:
        positive_float("dt", self.dt)
        for name in (
            "tracking_weight", "force_weight", "posture_weight", "regularization_weight",
            "kp_pos", "kd_pos", "kp_rot", "kd_rot", "ki_pos", "kp_force", "ki_force",
            "force_integral_limit_n", "kd_normal", "normal_weight", "posture_kp", "posture_kd",
            "wrench_filter_hz", "safe_damping", "state_limit_tolerance_rad",
            "friction_max_coefficient", "sliding_speed_m_s", "admittance_m_s_per_n",
        ):
            nonnegative_float(name, getattr(self, name))
        positive_float("max_force_n", self.max_force_n)
        positive_float("safe_brake_time_s", self.safe_brake_time_s)
        if self.regularization_weight <= 0.0:
            raise QpwipeValueError(
                "regularization_weight must be > 0: it keeps the QP strictly convex"
            )
        if not 0.0 <= self.friction_compensation <= 1.0:
            raise QpwipeValueError(
                f"friction_compensation must be in [0, 1], got {self.friction_compensation}"
            )


@dataclass(slots=True)
class StepDiagnostics:
    """What happened in the last :meth:`Controller.step` (overwritten every cycle).

    Attributes:
        cycle: Number of steps since construction or :meth:`Controller.reset`.
        status: The QP's :class:`~qpwipe.control.solver.SolveStatus`.
        iterations: Solver iterations.
        solve_time_us, build_time_us, dynamics_time_us, step_time_us: timings [µs]:
            dynamics is the state check and Pinocchio's ``computeAllTerms``, build the tool
            terms and the QP assembly, solve the solver's call, step the whole step.
        safe_fallback: True when the safe hold torque was returned instead of the QP's.
        failures: Total number of failed solves.
        tracking_error: Tool position error p_ref - p [m] and orientation error [rad], base,
            at the last step's assembly.
        torque_upper_active, torque_lower_active: joints whose torque bound is active.
        acceleration_upper_active, acceleration_lower_active: joints at an acceleration bound.
        results: The built-in tasks' residuals, the force error and the QP's normal force, in
            the order of :data:`qpwipe.control._kernels.RESULTS_NAMES` (read them by name through
            the properties below).
        extra_residuals: The residuals of tasks added with ``Controller.add_task``, by name.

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
        default_factory=lambda: np.zeros(_kernels.RESULTS_SIZE)
    )
    extra_residuals: dict[str, float] = field(default_factory=dict)

    @property
    def task_residuals(self) -> dict[str, float]:
        """Each task's residual ``||A x - b||`` at the solution (task weight taken out), by
        task name."""
        values = self.results[:len(_BUILTIN_TASKS)]
        residuals = {
            name: float(value) for name, value in zip(_BUILTIN_TASKS, values, strict=True)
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


_DIAGNOSTIC_SCALARS = ("cycle", "status", "iterations", "solve_time_us", "build_time_us",
                       "dynamics_time_us", "step_time_us", "safe_fallback", "failures")
_BUILTIN_TASKS = ("tracking", "force", "posture", "regularization")
_RESULT_FORCE_ERROR = _kernels.RESULTS_NAMES.index("force_error_n")
_RESULT_COMMANDED_FORCE = _kernels.RESULTS_NAMES.index("commanded_force_n")


class ContactSwitch:
    """The contact switch of one controller on one board, checked and prepared once
    (:meth:`Controller.contact_switch`).

    :meth:`enter` and :meth:`leave` write every parameter they change (the selection frame,
    the axis weights and their square roots, the force task's normal, activity, integrator
    and desired force) into the controller's parameter buffer in one compiled scatter: a
    transition on the 1 kHz path runs no checks and a handful of Python operations, where
    each numpy call costs 3-20 µs when its code has not run for seconds.

    Attributes:
        rotation: The board frame in the base frame (3, 3), checked.
        contact_weights: The tracking axis weights in contact (6,), checked.
        normal: The board normal (3,), base frame, unit, out of the board.

    The three are read-only: the switch writes what it was prepared with (make a new one for
    another board or other weights).
    """

    __slots__ = ("_enter_indices", "_enter_values", "_force", "_leave_indices",
                 "_leave_values", "_params", "contact_weights", "normal", "rotation")

    def __init__(self, controller: Controller, rotation: NDArray[np.float64],
                 contact_weights: NDArray[np.float64]) -> None:
        normal = rotation[:, 2]
        self.rotation = rotation
        self.contact_weights = contact_weights
        self.normal = normal / float(np.linalg.norm(normal))
        for array in (self.rotation, self.contact_weights, self.normal):
            array.setflags(write=False)  # what the switch was prepared with: a snapshot
        self._params = controller._params
        self._force = controller.force
        offsets = _kernels.PARAMS.offsets
        force_scalar = {name: offsets["force.scalars"] + i
                        for i, name in enumerate(_kernels.FORCE_SCALARS)}

        def selection(weights: NDArray[np.float64]) -> tuple[list[int], list[float]]:
            indices: list[int] = []
            values: list[float] = []
            for name, block in (("tracking.selection_rotation", rotation.ravel()),
                                ("tracking.axis_weights", weights),
                                ("tracking._sqrt_w", np.sqrt(weights)),
                                ("tracking._selected", (weights[:3] > 0.0).astype(float))):
                indices += range(offsets[name], offsets[name] + block.size)
                values += block.tolist()
            return indices, values

        # entering: the normal, active; the desired force goes in the last slot at enter()
        indices, values = selection(contact_weights)
        indices += [*range(offsets["force.normal"], offsets["force.normal"] + 3),
                    force_scalar["active"], force_scalar["desired_force_n"]]
        values += [*self.normal.tolist(), 1.0, 0.0]
        self._enter_indices = np.array(indices, dtype=np.int64)
        self._enter_values = np.array(values, dtype=np.float64)
        # leaving: all six axes tracked, inactive, integrator cleared (the normal is kept)
        indices, values = selection(np.ones(6))
        indices += [force_scalar["active"], force_scalar["_integral"]]
        values += [0.0, 0.0]
        self._leave_indices = np.array(indices, dtype=np.int64)
        self._leave_values = np.array(values, dtype=np.float64)
        # numba resolves a kernel's argument types on its first call (about 250 µs, 0.9 ms in
        # the paced loop): pay it here with an empty scatter, not on the contact's cycle
        _kernels.scatter(self._params, self._enter_indices[:0], self._enter_values[:0])

    def enter(self, desired_force_n: float | None = None) -> None:
        """Hand the board normal to the force task, release the axes whose contact weight is
        zero and start regulating (the force integrator is kept). ``desired_force_n`` [N]
        replaces the force task's desired force when given; it is checked first, and a
        refused force changes nothing.

        Raises:
            QpwipeValueError: ``desired_force_n`` is negative, not finite or above the force
                task's ``max_force_n``.
        """
        force = self._force
        values = self._enter_values
        values[-1] = (force.desired_force_n if desired_force_n is None
                      else force.check_desired_force(desired_force_n))
        _kernels.scatter(self._params, self._enter_indices, values)

    def leave(self) -> None:
        """Track all six axes again (the board frame stays the selection frame) and stop
        regulating the force (its integrator cleared)."""
        _kernels.scatter(self._params, self._leave_indices, self._leave_values)


class Controller(Packed):
    """QP-based task-space torque controller for a 7-DoF Franka arm.

    Args:
        robot: The robot model (a default Panda with the wiping pad when None).
        config: Gains, weights and margins.
        solver: Another QP solver (e.g. :class:`~qpwipe.control.solver.QpsolversSolver`);
        proxsuite's
            dense solver, built once and warm-started, by default.

    Usage::

        ctrl = Controller()
        ctrl.tracking.set_reference(p, v, a, R)      # base frame, m, m/s, m/s^2
        tau = ctrl.step(state)                       # total torque [N m], gravity included
        backend.write(ctrl.command)                  # the backend picks its convention
    """

    scalar_names = _kernels.CONTROLLER_SCALARS
    dt = PackedFloat()
    """Control period [s]."""
    _wrench_filtered = PackedBool()
    _filter_alpha = PackedFloat()
    _friction_gain = PackedFloat()
    _friction_max_coefficient = PackedFloat()
    _sliding_speed_m_s = PackedFloat()

    tau_d_prev = PackedArray()
    """The last torque commanded without gravity [N m] (7,): the rate limit's memory."""
    _limits_pack = PackedArray()

    # Views of the compiled path's buffers (see _bind_compiled_buffers)
    _A7: NDArray[np.float64]
    _b7: NDArray[np.float64]
    _nJ: NDArray[np.float64]
    _d: NDArray[np.float64]
    _a_des: NDArray[np.float64]
    _R_err: NDArray[np.float64]
    _wrench: NDArray[np.float64]
    _friction_force: NDArray[np.float64]
    _results: NDArray[np.float64]

    def __init__(
        self,
        robot: RobotModel | None = None,
        config: ControllerConfig | None = None,
        solver: QPSolver | None = None,
    ) -> None:
        self._init_scalars()
        self.robot = robot if robot is not None else RobotModel()
        self.config = config if config is not None else ControllerConfig()
        cfg = self.config
        self.dt = cfg.dt
        limits = self.robot.limits
        self.terms = DynamicsTerms(self.robot)
        self.tracking = CartesianTrackingTask(
            weight=cfg.tracking_weight, kp_pos=cfg.kp_pos, kd_pos=cfg.kd_pos,
            kp_rot=cfg.kp_rot, kd_rot=cfg.kd_rot, ki_pos=cfg.ki_pos,
        )
        self.force = NormalForceTask(
            weight=cfg.force_weight, kp_force=cfg.kp_force, ki_force=cfg.ki_force,
            integral_limit_n=cfg.force_integral_limit_n, kd_normal=cfg.kd_normal,
            normal_weight=cfg.normal_weight, max_force_n=cfg.max_force_n,
            admittance_m_s_per_n=cfg.admittance_m_s_per_n,
        )
        self.posture = PostureTask(
            self.robot.q_home, weight=cfg.posture_weight, kp=cfg.posture_kp, kd=cfg.posture_kd
        )
        self.regularization = RegularizationTask(weight=cfg.regularization_weight)
        self.tasks: dict[str, Task] = {
            t.name: t for t in (self.tracking, self.force, self.posture, self.regularization)
        }
        self.acceleration_bounds = JointAccelerationBounds(
            limits, cfg.dt, cfg.position_margin_rad, cfg.velocity_margin, cfg.braking_fraction
        )
        self.torque_bounds = TorqueBounds(limits, cfg.dt, cfg.torque_margin, cfg.rate_margin)
        self._safe_stop = SafeStop(limits, self.torque_bounds, cfg.safe_brake_time_s,
                                   cfg.safe_damping, cfg.dt)
        self.problem = QPProblem(N_VARIABLES, N_DDQ)
        self.solver: QPSolver = (
            solver if solver is not None else ProxQPSolver(N_VARIABLES, N_DDQ, cfg.solver)
        )
        self.command = TorqueCommand()
        self.diagnostics = StepDiagnostics()
        self._limits = limits
        self._wrench_filtered = False
        self._friction_gain = cfg.friction_compensation
        self._friction_max_coefficient = cfg.friction_max_coefficient
        self._sliding_speed_m_s = cfg.sliding_speed_m_s
        self._filter_alpha = (
            1.0
            if cfg.wrench_filter_hz <= 0.0
            else 1.0 - math.exp(-2.0 * math.pi * cfg.wrench_filter_hz * cfg.dt)
        )
        self._state_checker = StateChecker(limits, cfg.state_limit_tolerance_rad)
        self._tmp7 = np.zeros(N_DDQ)
        self._tmp6 = np.zeros(6)
        self._bind_compiled_buffers()
        self._extra_tasks: list[Task] = []

    def _bind_compiled_buffers(self) -> None:
        """Lay the arrays the compiled path reads and writes out in a few buffers (see
        :class:`qpwipe.control._kernels.Layout`): the tasks' and the controller's parameters and
        state (PARAMS: references, gains, weights, integrators, the limits' constants, the
        last command), the controller's work arrays (fused rows 0-5 tracking, row 6 the
        normal motion; the torque offset; the wrench filter; the bounds), the command and
        the active-bound flags. The Python attributes become views of these buffers."""
        acc, trq = self.acceleration_bounds, self.torque_bounds
        if self.problem.layout.offsets != _kernels.PROBLEM.offsets:
            raise RuntimeError("the controller's QP does not have the compiled layout")
        self.tau_d_prev = np.zeros(N_DDQ)
        self._limits_pack = np.concatenate(
            [acc._limit, acc._dq_max2, acc._two_a, trq.tau_max, trq.max_step]
        )
        self._params = np.zeros(_kernels.PARAMS.size)
        for key, view in _kernels.PARAMS.views(self._params).items():
            owner_name, attribute = key.split(".")
            owner = self if owner_name == "controller" else getattr(self, owner_name)
            if attribute == "scalars":
                owner.pack_scalars(view)
            else:
                owner.pack_array(attribute, view)
        self._work = np.zeros(_kernels.WORK.size)
        work = _kernels.WORK.views(self._work)
        for name in ("A7", "b7", "nJ", "d", "a_des", "R_err", "wrench", "friction_force",
                     "results"):
            setattr(self, f"_{name}", work[name])
        acc.lower, acc.upper = work["acc_lo"], work["acc_up"]
        trq.lower, trq.upper = work["tau_lo"], work["tau_up"]
        self._command_buffer = np.zeros(_kernels.COMMAND.size)
        command = _kernels.COMMAND.views(self._command_buffer)
        self.command.tau_total = command["tau_total"]
        self.command.gravity = command["gravity"]
        self.command.tau_without_gravity = command["tau_without_gravity"]
        self._active = np.zeros((4, N_DDQ), dtype=bool)
        diag = self.diagnostics
        diag.results = self._results
        diag.tracking_error = self.tracking._error
        diag.torque_upper_active, diag.torque_lower_active = self._active[0], self._active[1]
        diag.acceleration_upper_active = self._active[2]
        diag.acceleration_lower_active = self._active[3]

    # ----------------------------------------------------------------- configuration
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

    def enter_contact(
        self,
        board_rotation: NDArray[np.float64],
        desired_force_n: float,
        axis_weights: NDArray[np.float64] | None = None,
    ) -> None:
        """Hand the board normal to the force task.

        Args:
            board_rotation: Board frame in the base frame (columns: in-plane x, in-plane y,
                normal pointing out of the board).
            desired_force_n: Pressing force [N].
            axis_weights: Tracking axis weights [x, y, z, rx, ry, rz] (board-frame linear
                axes); by default the normal axis z is released, the rest tracked.
        """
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
        if axis_weights is None:
            weights = np.array([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
        else:
            weights = finite_vector("axis_weights", axis_weights, 6)
            if np.any(weights < 0.0):
                raise QpwipeValueError(f"axis_weights must be >= 0, got {weights.tolist()}")
        return ContactSwitch(self, R, weights)

    @property
    def in_contact(self) -> bool:
        """True while the force task regulates the normal force."""
        return self.force.active

    def reset(self, tau_d_prev: NDArray[np.float64] | None = None) -> None:
        """Forget integrators and the rate limiter's memory.

        Args:
            tau_d_prev: Last torque commanded *without gravity* [N m]; zero (the robot at rest
                under its own gravity compensation) by default.
        """
        self.tau_d_prev[:] = 0.0 if tau_d_prev is None else finite_vector(
            "tau_d_prev", tau_d_prev, N_DDQ
        )
        for task in self.tasks.values():
            task.reset()
        self._wrench_filtered = False
        self.diagnostics.cycle = 0

    def warm_up(
        self,
        state: RobotState,
        steps: int = 3,
        reference: tuple[NDArray[np.float64], ...] | None = None,
    ) -> None:
        """Pay the first-call costs before the first cycle, leaving the controller as it was.

        The first :meth:`step` of a process costs 1-2 ms instead of tens of µs: Pinocchio's,
        numba's and proxsuite's first calls (proxsuite's ``init`` allocates and factorises),
        cold caches. A control loop calls this once before its first tick
        (:attr:`qpwipe.realtime.loop.LoopConfig.warm_up_steps`), so that cost is not a missed cycle.

        Runs ``steps`` steps on ``state`` tracking ``reference`` (each from the controller's
        state on entry: the same QP every time) and one :meth:`hold` (a stop's first
        command), then restores every gain, reference,
        integrator, the rate limiter's memory, the wrench filter, the command and the
        diagnostics. The solver stays initialised and warm-starts the first real step from the
        warm-up's solution: when ``reference`` is the first cycle's, that is the first QP's
        own solution, found again in one iteration. Tasks added with :meth:`add_task` keep what
        their own ``update`` did in the warm-up steps.

        Args:
            state: A state like the first cycle's (e.g. ``Backend.peek()``).
            steps: Warm-up steps (>= 1).
            reference: The tool reference of the first cycle, base frame: ``(p [m], v [m/s],
                a [m/s^2], R (3x3), w [rad/s], dw [rad/s^2])``; None holds the tool's pose
                at ``state`` at rest.

        Raises:
            InvalidStateError: ``state`` is unusable (see :meth:`step`); nothing is changed.
            QpwipeValueError: ``steps`` is not an int >= 1, or ``reference`` is malformed.
        """
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise QpwipeValueError(f"warm_up: steps must be an int >= 1, got {steps!r}")
        if reference is not None and (not isinstance(reference, tuple) or len(reference) != 6):
            raise QpwipeValueError(
                "warm_up: reference must be a tuple (p, v, a, R, w, dw), got "
                f"{type(reference).__name__}"
            )
        self.check_state(state)
        buffers = [(b, b.copy()) for b in (self._params, self._work, self._command_buffer,
                                           self._active)]
        safe = self.command.safe
        has_reference = self.tracking.has_reference
        diag = self.diagnostics
        saved = {name: getattr(diag, name) for name in _DIAGNOSTIC_SCALARS}
        extra_residuals = dict(diag.extra_residuals)
        try:
            if reference is None:
                pose = self.robot.tool_pose(state.q)
                self.tracking.set_reference(pose.translation, rotation=pose.rotation)
            else:
                p, v, a, R, w, dw = reference
                self.tracking.set_reference(p, v, a, R, w, dw)
            held = self._params.copy()
            for _ in range(steps):
                self._params[:] = held  # every warm-up step solves the same QP
                self.step(state)
            self.hold(state)  # and a stop's first command
        finally:
            for buffer, copy in buffers:
                buffer[...] = copy
            self.command.safe = safe
            self.tracking.has_reference = has_reference
            for name, value in saved.items():
                setattr(diag, name, value)
            diag.extra_residuals.clear()
            diag.extra_residuals.update(extra_residuals)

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
        self._state_checker.check(state)
        terms = self.terms
        pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
        t1 = time.perf_counter_ns()
        self._build(state)
        t2 = time.perf_counter_ns()
        result = self.solver.solve(self.problem)
        diag = self.diagnostics
        diag.cycle += 1
        diag.status = result.status
        diag.iterations = result.iterations
        diag.solve_time_us = result.solve_time_us
        if result.status is SolveStatus.SOLVED:
            x = result.x
            _kernels.finish(
                x, self._params, self.problem.buffer, self._work, terms.buffer,
                self._command_buffer, self._active,
            )
            self.command.safe = False
            diag.safe_fallback = False
            if self._extra_tasks:
                for task in self._extra_tasks:
                    diag.extra_residuals[task.name] = task.residual(x)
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

    def add_task(self, task: Task) -> None:
        """Add a task of your own (any :class:`~qpwipe.control.tasks.Task`); it is assembled
        through the
        generic ``compute_qp_objective`` path after the built-in tasks."""
        if task.name in self.tasks:
            raise QpwipeValueError(f"a task named {task.name!r} already exists")
        self.tasks[task.name] = task
        self._extra_tasks.append(task)

    def build_problem_generic(self, state: RobotState) -> QPProblem:
        """Assemble this cycle's QP through every task's generic ``compute_qp_objective`` into
        a new :class:`QPProblem` (a reference for tests; ``step`` uses the fused assembly).
        Advances stateful tasks (integrators) like ``step`` does."""
        self.check_state(state)
        self.terms.update(state.q, state.dq)
        problem = QPProblem(N_VARIABLES, N_DDQ)
        problem.clear_cost()
        for task in self.tasks.values():
            if task.weight > 0.0:
                A, b = task.compute_qp_objective(self.terms, state, self.dt)
                problem.add_least_squares(A, b, task.weight)
        self._fill_constraints(state, problem)
        return problem

    # ----------------------------------------------------------------- internals
    def _build(self, state: RobotState) -> None:
        """This cycle's tool terms and QP for the built-in tasks (the same H, g, C, l, u, lb,
        ub as the generic path), one compiled call (:func:`qpwipe.control._kernels.assemble`) after
        ``computeAllTerms``; then any extra task through its generic objective."""
        terms = self.terms
        _kernels.assemble(
            state.q, state.dq, state.f_ext, *terms.pinocchio_views, terms.buffer, self._params,
            self.problem.buffer, self._work,
        )
        if self._extra_tasks:
            problem, dt = self.problem, self.dt
            for task in self._extra_tasks:
                if task.weight > 0.0:
                    A, b = task.compute_qp_objective(terms, state, dt)
                    problem.add_least_squares(A, b, task.weight)

    def _fill_constraints(self, state: RobotState, problem: QPProblem) -> None:
        """Bounds and torque rows (the generic path's; ``_build`` does the same compiled)."""
        terms = self.terms
        lo, up = self.acceleration_bounds.update(state.q, state.dq)
        problem.lb[:N_DDQ] = lo
        problem.ub[:N_DDQ] = up
        problem.lb[FORCE_INDEX] = 0.0
        problem.ub[FORCE_INDEX] = self.force.max_force_n if self.force.active else 0.0
        # Torque rows: tau = M ddq - J_lin^T n f_n + d, d = h + J_lin^T f_fric.
        C = problem.C
        C[:, :N_DDQ] = terms.M
        np.dot(self.force.normal, terms.J[:3], out=self._nJ)
        np.negative(self._nJ, out=C[:, FORCE_INDEX])
        d = self._d
        np.copyto(d, terms.h)
        w = self._filtered_wrench(state.f_ext)
        if (self.force.active and self._friction_gain > 0.0
                and self._friction_feedforward(w, state.f_ext)):
            np.dot(self._friction_force, terms.J[:3], out=self._tmp7)
            d += self._tmp7
        tau_lo, tau_up = self.torque_bounds.update(terms.g, self.tau_d_prev)
        np.subtract(tau_lo, d, out=problem.l)
        np.subtract(tau_up, d, out=problem.u)

    def _friction_feedforward(self, w: NDArray[np.float64], f_ext: NDArray[np.float64]) -> bool:
        """Sliding friction to feed forward [N], base frame, into ``_friction_force``, from the
        filtered wrench ``w`` and this cycle's measured wrench ``f_ext`` (both Franka's sign);
        returns False (and zeros) when nothing is fed forward.

        The friction is ``mu_hat f_meas`` along the reference velocity's in-plane direction
        ``u``: the coefficient ``mu_hat = (u^T w_f) / (-n^T w_f)``, the filtered friction over
        the filtered pressing force, at most ``friction_max_coefficient``, and the scale
        ``f_meas = -n^T f_ext``, the *latest* pressing force. Friction follows the normal force
        at every instant; a feedforward scaled by the filtered force lags it, and that lag
        closes a loop through the arm's inertial coupling of tangential force into normal
        force which goes unstable at period 2 (the control rate's Nyquist frequency) above a
        friction of about 0.63 (docs/formulation.md, "Stability in contact at high
        friction"). Scaled by the latest force, the feedforward cancels the friction's response
        to the normal force's fluctuations; only the slow coefficient estimate is filtered.

        Only the component along ``u`` is fed forward, only while the reference slides.
        Compensating the whole measured tangential wrench would be positive feedback wherever
        the board holds the pad (static friction, moments from the pressure distribution):
        the compensation would grow the reaction it measures.
        """
        n = self.force.normal
        v = self.tracking.v_ref
        n0, n1, n2 = float(n[0]), float(n[1]), float(n[2])
        v0, v1, v2 = float(v[0]), float(v[1]), float(v[2])
        v_n = n0 * v0 + n1 * v1 + n2 * v2
        u0, u1, u2 = v0 - v_n * n0, v1 - v_n * n1, v2 - v_n * n2
        speed = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        f = self._friction_force
        if speed < self.config.sliding_speed_m_s:
            f[:] = 0.0
            return False
        u0, u1, u2 = u0 / speed, u1 / speed, u2 / speed
        w0, w1, w2 = float(w[0]), float(w[1]), float(w[2])
        along = u0 * w0 + u1 * w1 + u2 * w2
        pressing = -(n0 * w0 + n1 * w1 + n2 * w2)
        pressing_now = -(n0 * float(f_ext[0]) + n1 * float(f_ext[1]) + n2 * float(f_ext[2]))
        if along <= 0.0 or pressing <= 0.0 or pressing_now <= 0.0:
            f[:] = 0.0
            return False
        coefficient = min(along / pressing, self.config.friction_max_coefficient)
        magnitude = self._friction_gain * coefficient * pressing_now
        f[0], f[1], f[2] = magnitude * u0, magnitude * u1, magnitude * u2
        return magnitude > 0.0

    def _filtered_wrench(self, f_ext: NDArray[np.float64]) -> NDArray[np.float64]:
        w = self._wrench
        if not self._wrench_filtered or self._filter_alpha >= 1.0:
            np.copyto(w, f_ext)
            self._wrench_filtered = True
        else:
            np.subtract(f_ext, w, out=self._tmp6)
            self._tmp6 *= self._filter_alpha
            w += self._tmp6
        return w

    def _safe_torque(self, state: RobotState) -> None:
        terms = self.terms
        tau = self._safe_stop.torque(terms.M, terms.h, terms.g, state.dq, self.tau_d_prev)
        self.command.set_total(tau, terms.g)
        self.command.safe = True
        np.copyto(self.tau_d_prev, self.command.tau_without_gravity)
