"""The whiteboard-wiping behaviour: the seed's state machine (its section 2.1), made robust,
along any path on the board with any force profile.

:class:`WipingBehaviour` sets a controller's references every cycle, so that its
:meth:`WipingBehaviour.step` runs the whole task (the pieces: :mod:`qpwipe.behaviours.phases`):

``APPROACH``
    a :class:`~qpwipe.behaviours.phases.PoseSegment` from the tool's pose to
    ``hover_height_m`` above the path's start point;
``DESCEND``
    along the board normal, slowly, until the pressing force exceeds ``contact_threshold_n``
    (the seed's 5 N; a :class:`~qpwipe.behaviours.phases.Descent`); the force task takes
    over the normal from the measured force;
``WIPE``
    the path under its time law (by default the config's circle, ``laps`` laps under one
    trapezoid over the arc length) pressed with the force profile (by default the ramp to
    ``wipe_force_n``): a :class:`~qpwipe.behaviours.phases.Stroke`;
``RETRACT``
    the force ramped down, the normal handed back to tracking, the tool lifted along the
    normal until free (a :class:`~qpwipe.behaviours.phases.LiftOff`);
``RETURN``
    a move home; then ``DONE`` (holding).
``FAULT``
    on a solver failure, a guard's reason (a joint beyond its limit), a state the controller
    rejects, or no contact where the board should be: the safe hold torque from then on, with
    the reason recorded.

Every motion after the approach is planned when the behaviour is built, and the contact switch
is checked then; a transition only starts the next motion (``start_at``) and flips the switch:
planning on the transition's cycle cost 0.35-4.9 ms in the paced loop, with the planning code
cold after seconds unused (docs/benchmarks.md, "The transitions").

The descent, stroke and lift-off of one path make a
:class:`~qpwipe.behaviours.phases.ContactPass`; the behaviour holds a tuple of them
(:attr:`WipingBehaviour.passes`) and a tuple of guards (:attr:`WipingBehaviour.guards`,
checked every cycle before anything moves), the places where more passes and more guards go.

Everything is in the base frame, in m, s, N, rad.
"""

from __future__ import annotations

import enum
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from qpwipe.behaviours.base import Guard
from qpwipe.behaviours.board import Board, check_on_board, path_in_base
from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.guards import LimitGuard
from qpwipe.behaviours.phases import (
    ContactPass,
    ContactRamp,
    ContactWatch,
    Descent,
    ForceProfile,
    LiftOff,
    PoseSegment,
    Stroke,
    lap_time_law,
    wipe_orientation,
)
from qpwipe.behaviours.sinks import DrivenController, make_sink
from qpwipe.errors import InvalidStateError
from qpwipe.motion.paths import ArcLengthPath, CircularPath
from qpwipe.motion.profiles import TimeLaw
from qpwipe.robot.state import RobotState

__all__ = ["APPROACH_REUSE_RAD", "Board", "Phase", "WipingBehaviour", "WipingConfig"]

_T = TypeVar("_T")

APPROACH_REUSE_RAD = 1e-5
"""How far [rad] any joint may have moved between :meth:`WipingBehaviour.warm_up` and the
first cycle for that cycle to start the approach planned in the warm-up. Its reference then
starts within about 1e-5 m of the tool (the arm reaches about 1 m); an arm at rest moves
less."""


class Phase(enum.IntEnum):
    """Phases of the wiping task, in the order they normally happen."""

    APPROACH = 0
    DESCEND = 1
    WIPE = 2
    RETRACT = 3
    RETURN = 4
    DONE = 5
    FAULT = 6


_WIPE = Phase.WIPE
_FAULT = Phase.FAULT


class WipingBehaviour:
    """The wiping state machine on top of a controller: a
    :class:`~qpwipe.behaviours.base.Behaviour`.

    Args:
        controller: The QP :class:`~qpwipe.control.controller.Controller` or the impedance
            baseline (:class:`~qpwipe.baselines.impedance.ImpedanceController`).
        board: The board's surface (:class:`Board` default: horizontal at z = 0.02 m).
        config: Task parameters.
        path: The path to wipe along, any :class:`~qpwipe.motion.trajectory.ArcLengthPath`
            on the board (within :data:`~qpwipe.behaviours.board.PATH_PLANE_TOLERANCE_M`
            of its plane); None: the
            config's circle (``circle_center``, ``radius_m``).
        path_frame: ``"base"``: ``path`` is in the base frame; ``"board"``: in the board frame
            (origin at ``board.surface_point``, axes the columns of ``board.rotation``; on the
            board is ``z = 0``).
        time_law: The arc length [m] over time along ``path``, any
            :class:`~qpwipe.motion.trajectory.TimeLaw`; None: the seed's trapezoid over
            ``laps`` times the path's length in ``laps * lap_duration_s``.
        force_profile: The pressing force from contact on, a
            :class:`~qpwipe.behaviours.phases.ForceProfile`; None: the seed's ramp from the
            contact force to ``wipe_force_n`` over ``force_ramp_s``
            (:class:`~qpwipe.behaviours.phases.ContactRamp`).

    Attributes:
        phase: Current :class:`Phase`.
        phase_starts: Time [s] each phase began, by phase name.
        fault_reason: Why the task faulted (None while it has not).
        done: True once the task has completed (holding at home).
        events: Human-readable events with their times, for the run's log.
        path: The path in the base frame; ``time_law`` its time law; ``force_profile``.
        passes: The planned :class:`~qpwipe.behaviours.phases.ContactPass` of each path.
        guards: The :class:`~qpwipe.behaviours.base.Guard` checked every cycle.
        desired_force_n, measured_force_n: This cycle's pressing forces [N].
        touch_point, hover_point: Where the path starts and the approach ends [m].

    Raises:
        QpwipeValueError: a board rotation that is not a rotation, an unsupported controller,
            or a path, time law or force profile that is not one (or a path off the board).
    """

    def __init__(
        self,
        controller: DrivenController,
        board: Board | None = None,
        config: WipingConfig | None = None,
        *,
        path: ArcLengthPath | None = None,
        path_frame: Literal["base", "board"] = "base",
        time_law: TimeLaw | None = None,
        force_profile: ForceProfile | None = None,
    ) -> None:
        self.controller = controller
        self.board = board if board is not None else Board()
        self.sink = make_sink(controller, self.board.R)
        self.command = self.sink.command
        # the sink's per-cycle methods, bound once (the 1 kHz path)
        self._sink_step = self.sink.step
        self._sink_failed = self.sink.solver_failed
        self.config = config if config is not None else WipingConfig()
        cfg = self.config
        robot = self.sink.robot
        self.limits = robot.limits
        home = robot.tool_pose(robot.q_home)
        self.home_position = home.translation.copy()
        self.home_rotation = home.rotation.copy()
        n = self.board.normal
        self.normal = n
        self.board_R = self.board.R
        self.wipe_rotation = wipe_orientation(self.home_rotation, n)
        if path is None:
            centre = self.board.project(np.asarray(cfg.circle_center, dtype=float))
            self.path: ArcLengthPath = CircularPath(centre, cfg.radius_m, normal=n)
        else:
            self.path = path_in_base(self.board, path, path_frame)
        self.time_law = (lap_time_law(self.path, cfg.laps, cfg.lap_duration_s)
                         if time_law is None else time_law)
        self.force_profile = (ContactRamp(cfg.wipe_force_n, cfg.force_ramp_s)
                              if force_profile is None else force_profile)
        self.phase = Phase.APPROACH
        self.phase_starts: dict[str, float] = {}
        self.fault_reason: str | None = None
        self.events: list[tuple[float, str]] = []
        self.desired_force_n = 0.0
        self.measured_force_n = 0.0
        self.done = False
        # The reference of this cycle, base frame. With the QP controller these are the
        # tracking task's own arrays (written in place, no copy per cycle).
        self.reference = self.sink.reference
        self._p, self._v, self._a, self._R, self._w, self._dw = self.reference
        self.guards: tuple[Guard, ...] = (LimitGuard(self.limits),)
        self._guard_checks = tuple(guard.check for guard in self.guards)
        self._watch = ContactWatch(cfg.contact_lost_threshold_n, self.events)
        # every motion after the approach planned here, once (the module docstring says why)
        self.passes: tuple[ContactPass, ...] = (
            self._plan_pass(self.path, self.time_law, self.force_profile),
        )
        for planned in self.passes:
            check_on_board(self.board, planned.stroke.path, planned.stroke.time_law)
        self._pass = self.passes[0]
        self.touch_point = self._pass.stroke.start_point
        self.hover_point = self._pass.descent.hover_point
        self._return = PoseSegment(
            self.passes[-1].lift_off.end_point, self.home_position, self.wipe_rotation,
            self.home_rotation, cfg.approach_velocity_m_s, cfg.approach_acceleration_m_s2, 0.0,
        )
        self._approach: PoseSegment | None = None
        self._t0 = 0.0
        self._started = False
        self._planned_approach: tuple[NDArray[np.float64], PoseSegment] | None = None
        """The joint positions [rad] the warm-up planned the approach from, and that plan."""

    # ---------------------------------------------------------------- planning
    def _plan_pass(self, path: ArcLengthPath, time_law: TimeLaw,
                   force_profile: ForceProfile) -> ContactPass:
        """Descent to the path's start, the stroke along it, the lift-off at its end."""
        cfg, n, R, sink = self.config, self.normal, self.wipe_rotation, self.sink
        stroke = Stroke(sink, path, time_law, force_profile, R, cfg.force_ramp_s, self._watch)
        hover = stroke.start_point + cfg.hover_height_m * n
        descent = Descent(sink.reference, hover, n, R, cfg.hover_height_m + cfg.descend_depth_m,
                          cfg.descend_speed_m_s, cfg.contact_threshold_n)
        lift_off = LiftOff(sink, stroke.end_point, n, R, cfg.retract_distance_m,
                           cfg.retract_speed_m_s, cfg.force_ramp_s, cfg.release_threshold_n,
                           self.events)
        return ContactPass(descent, stroke, lift_off)

    # ---------------------------------------------------------------- helpers
    @property
    def reference_position(self) -> NDArray[np.float64]:
        """The tool position reference of this cycle [m], base frame."""
        return self._p

    @property
    def contact_lost_cycles(self) -> int:
        """Cycles of WIPE (after the force ramp) with the force below
        ``contact_lost_threshold_n``."""
        return self._watch.lost_cycles

    @property
    def contact_losses(self) -> int:
        """Separate contact losses during WIPE."""
        return self._watch.losses

    def _enter(self, phase: Phase, t: float) -> None:
        self.phase = phase
        self.phase_starts.setdefault(phase.name, t)
        self.events.append((t, f"enter {phase.name}"))
        self._t0 = t

    def _fault(self, t: float, reason: str) -> None:
        if self.phase is not Phase.FAULT:
            # the controller leaves contact mode (the hold does not use it; a later task on
            # the same controller starts in free space)
            self.sink.release()
            self.fault_reason = reason
            self._enter(Phase.FAULT, t)
            self.events.append((t, f"fault: {reason}"))

    # ---------------------------------------------------------------- the cycle
    def warm_up(self, state: RobotState, steps: int = 3) -> None:
        """Pay the first cycle's costs before it: plan the approach from ``state`` and sample
        it, run the guards once (numba resolves a kernel's types on its first call), then the
        controller's warm-up on that first reference
        (:meth:`qpwipe.control.controller.Controller.warm_up`; nothing for the impedance
        baseline).

        The first cycle starts the planned approach when the arm is still where it was at
        ``state`` (every joint within :data:`APPROACH_REUSE_RAD`), and plans a new one from
        its own state otherwise. The phase, events and references are not touched. Does
        nothing once the behaviour has started (its first cycle has paid those costs).

        Raises:
            InvalidStateError: ``state`` is unusable (the controller's check names the field);
                nothing is changed.
        """
        if self._started:
            return
        self.sink.check_state(state)
        first = (np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3))
        approach = self._approach_from(state)
        approach.sample(state.t, *first)
        for check in self._guard_checks:
            check(state)
        self.sink.warm_up(state, steps, first)
        self._planned_approach = (state.q.copy(), approach)

    def _first_approach(self, state: RobotState) -> PoseSegment:
        """The approach of the first cycle: the one planned in the warm-up, started now, if
        the arm has not moved since; else one planned from ``state``."""
        planned, self._planned_approach = self._planned_approach, None
        if planned is not None:
            q_planned, approach = planned
            if float(np.abs(state.q - q_planned).max()) <= APPROACH_REUSE_RAD:
                approach.start_at(state.t)
                return approach
        return self._approach_from(state)

    def _approach_from(self, state: RobotState) -> PoseSegment:
        """The approach move from the tool's pose at ``state`` to the hover point."""
        position, rotation = self.sink.tool_pose(state)
        cfg = self.config
        return PoseSegment(position, self.hover_point, rotation, self.wipe_rotation,
                           cfg.approach_velocity_m_s, cfg.approach_acceleration_m_s2, state.t)

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """Advance the state machine, set references, and compute this cycle's torque [N m].

        Raises:
            InvalidStateError: the controller rejects ``state`` (the field named); the
                behaviour enters FAULT first.
        """
        t = state.t
        if not self._started:
            self._started = True
            self._enter(Phase.APPROACH, t)
            try:
                # before planning from it: a state the planning cannot read is named
                self.sink.check_state(state)
            except InvalidStateError as exc:
                self._fault(t, f"state rejected: {exc}")
                raise
            self._approach = self._first_approach(state)
        f, n = state.f_ext, self.normal
        self.measured_force_n = -float(n[0] * f[0] + n[1] * f[1] + n[2] * f[2])
        if self.phase is not _FAULT:
            for check in self._guard_checks:
                reason = check(state)
                if reason is not None:
                    self._fault(t, reason)
                    break
        if self.phase is _FAULT:
            return self.sink.hold(state)
        self._update_phase(t)
        if self.phase is _FAULT:
            return self.sink.hold(state)
        try:
            tau = self._sink_step(state)
        except InvalidStateError as exc:
            self._fault(t, f"state rejected: {exc}")
            raise
        if self._sink_failed():
            self._fault(t, f"solver failure ({self.sink.failure_status()})")
        return tau

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """Safe hold torque (gravity plus damping, rate limited), as the controller computes."""
        return self.sink.hold(state)

    def _update_phase(self, t: float) -> None:
        phase = self.phase
        if phase is _WIPE:  # the phase of most cycles first
            self._wipe(t)
            return
        if phase is Phase.APPROACH:
            approach = self._require(self._approach)
            approach.sample(t, self._p, self._v, self._a, self._R, self._w, self._dw)
            if t >= approach.t_end:
                self._enter(Phase.DESCEND, t)
                self._pass.descent.start_at(t)
            return
        if phase is Phase.DESCEND:
            status = self._pass.descent.step(t, self.measured_force_n)
            if status == Descent.CONTACT:
                force = self.measured_force_n
                self.events.append((t, f"contact at {force:.2f} N"))
                self._enter(Phase.WIPE, t)
                # The position rests on the path's start while the force settles; the
                # orientation and angular rates stay as set here for the whole stroke.
                self._pass.stroke.start_at(t, force)
                self._wipe(t)
            elif status == Descent.MISSED:
                self._fault(t, "no contact: descended past the board without reaching "
                               f"{self.config.contact_threshold_n} N")
            return
        if phase is Phase.RETRACT:
            lift_off = self._pass.lift_off
            status = lift_off.step(t, self.measured_force_n)
            self.desired_force_n = lift_off.force_n
            if status == LiftOff.FREE:
                self._enter(Phase.RETURN, t)
                self._return.start_at(t)
            return
        if phase is Phase.RETURN:
            back = self._return
            back.sample(t, self._p, self._v, self._a, self._R, self._w, self._dw)
            if t >= back.t_end:
                self._enter(Phase.DONE, t)
            return
        if phase is Phase.DONE:
            self.reference.hold(self.home_position, self.home_rotation)
            if t >= self._t0 + self.config.done_hold_s:
                self.done = True

    def _wipe(self, t: float) -> None:
        """One WIPE cycle at time ``t`` [s]: the stroke (force, path, contact watch) and the
        end of the phase."""
        stroke = self._pass.stroke
        ended = stroke.step(t, self.measured_force_n)
        self.desired_force_n = stroke.force_n
        if ended:
            self._enter(Phase.RETRACT, t)
            self._pass.lift_off.start_at(t, stroke.force_n)

    @staticmethod
    def _require(value: _T | None) -> _T:
        """The phase's motion object; its absence is a bug in the state machine, not input."""
        if value is None:
            raise RuntimeError("WipingBehaviour: phase entered without its motion (internal error)")
        return value

    @property
    def expected_duration_s(self) -> float:
        """A generous upper bound on the task's duration [s] (for log preallocation)."""
        cfg = self.config
        approach = float(np.linalg.norm(self.hover_point - self.home_position))
        travel = (approach / cfg.approach_velocity_m_s
                  + cfg.approach_velocity_m_s / cfg.approach_acceleration_m_s2
                  + self._return.profile.t_f)
        descend = (cfg.hover_height_m + cfg.descend_depth_m) / cfg.descend_speed_m_s + 1.0
        retract = cfg.retract_distance_m / cfg.retract_speed_m_s + 1.0
        return (travel + descend + 2 * cfg.force_ramp_s + float(self.time_law.t_f) + retract
                + cfg.done_hold_s + 2.0)
