"""The whiteboard-wiping behaviour: the seed's state machine (its section 2.1), made robust,
along any path on the board with any force profile.

:class:`WipingBehaviour` sets a controller's references every cycle, so that its
:meth:`WipingBehaviour.step` runs the whole task, phase by phase (:class:`Phase`): ``APPROACH``
to above the path's start (or the first probe's point), ``PROBE`` (touches of the board at a
few points, the plane fitted, the stroke planned again on it:
:mod:`qpwipe.behaviours.probe_phase`), ``DESCEND`` to contact (the seed's 5 N), ``WIPE`` (the path
under its time law, pressed with the force profile; a coverage plan's passes with their slides
and lifts), ``RETRACT``, ``RETURN`` home, then ``DONE``; ``FAULT`` with the safe hold on a
solver failure, a guard (:mod:`qpwipe.behaviours.guards`), a rejected state, no contact where
the board should be, or a probed plane tilted too far. The pieces are in
:mod:`qpwipe.behaviours.phases`. Every motion after the approach is planned when the behaviour
is built, so a transition only starts the next one. docs/wiping.md describes each phase, the
passes and links of a coverage plan, and why nothing is planned on a transition.

Everything is in the base frame, in m, s, N, rad.
"""

from __future__ import annotations

from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from qpwipe.behaviours.base import Guard
from qpwipe.behaviours.board import Board, check_on_board
from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.guards import task_guards
from qpwipe.behaviours.phase import Phase
from qpwipe.behaviours.phases import (
    ContactWatch,
    Descent,
    ForceProfile,
    LiftOff,
    PoseSegment,
    Stroke,
)
from qpwipe.behaviours.plan import (
    PassLink,
    WipePlan,
    WipePlanner,
    checked_plan,
    duration_bound_s,
)
from qpwipe.behaviours.probe_phase import ProbePhase
from qpwipe.behaviours.probing import BoardEstimate, BoardProbing
from qpwipe.behaviours.sinks import DrivenController, make_sink
from qpwipe.errors import InvalidStateError
from qpwipe.motion.coverage import CoveragePlan
from qpwipe.motion.paths import ArcLengthPath
from qpwipe.motion.profiles import TimeLaw
from qpwipe.robot.state import RobotState

__all__ = ["APPROACH_REUSE_RAD", "Board", "PassLink", "Phase", "WipingBehaviour",
           "WipingConfig"]

_T = TypeVar("_T")

APPROACH_REUSE_RAD = 1e-5
"""How far [rad] any joint may have moved between :meth:`WipingBehaviour.warm_up` and the
first cycle for that cycle to start the approach planned in the warm-up. Its reference then
starts within about 1e-5 m of the tool (the arm reaches about 1 m); an arm at rest moves
less."""


_WIPE = Phase.WIPE
_FAULT = Phase.FAULT


class WipingBehaviour:
    """The wiping state machine on top of a controller: a
    :class:`~qpwipe.behaviours.base.Behaviour`.

    Args:
        controller: The QP :class:`~qpwipe.control.controller.Controller` or the impedance
            baseline (:class:`~qpwipe.baselines.impedance.ImpedanceController`).
        board: The board's surface as told (:class:`Board` default: horizontal at
            z = 0.02 m); with ``config.probe_points`` the behaviour finds the real one by touch
            and wipes on it.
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
            (:class:`~qpwipe.behaviours.phases.ContactRamp`). With a plan, its clock starts at
            each contact and its ``s_m`` is the arc length along each stroke.
        plan: A :class:`~qpwipe.motion.coverage.CoveragePlan` in the board frame (instead of
            ``path`` and ``time_law``): its passes and transitions, see docs/wiping.md.

    Attributes:
        phase: Current :class:`Phase`.
        phase_starts: Time [s] each phase began, by phase name.
        fault_reason: Why the task faulted (None while it has not).
        done: True once the task has completed (holding at home).
        events: Human-readable events with their times, for the run's log.
        path: The path in the base frame (a plan's first pass); ``time_law`` its time law;
            ``force_profile``.
        plan: The plan given (None without).
        passes: The planned :class:`~qpwipe.behaviours.phases.ContactPass` of each path.
        links: The :class:`PassLink` from each pass to the next (``len(passes) - 1``).
        pass_index: Index of the pass under way (or last run).
        guards: The :class:`~qpwipe.behaviours.base.Guard` checked every cycle.
        desired_force_n, measured_force_n: This cycle's pressing forces [N] (along
            :attr:`normal`).
        touch_point, hover_point: Where the path starts and the approach ends [m].
        surface: The board the stroke is planned on: ``board`` until the probes found it,
            the estimate (``board_estimate.board``) from then on; ``normal``, ``board_R`` and
            ``wipe_rotation`` are its normal, frame and the pad's orientation on it.
        probing: The :class:`~qpwipe.behaviours.probing.BoardProbing` (None without probes).
        board_estimate: What the probes found
            (:class:`~qpwipe.behaviours.probing.BoardEstimate`; None until then).
        planning_us: The time [µs] of each piece of planning the stroke on the estimate.

    Raises:
        QpwipeValueError: a board rotation that is not a rotation, an unsupported controller,
            a path, time law, force profile or plan that is not one (or a path off the board,
            or one too narrow to probe: :func:`~qpwipe.behaviours.probing.choose_probe_points`),
            a plan given with a path or a time law, or a coverage pattern without a plan.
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
        plan: CoveragePlan | None = None,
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
        self.guards: tuple[Guard, ...] = task_guards(self.sink, self.board, cfg)
        self._guard_checks = tuple(guard.check for guard in self.guards)
        self._watch = ContactWatch(cfg.contact_lost_threshold_n, self.events)
        # every motion after the approach planned here, once (docs/wiping.md says why)
        self.plan = checked_plan(plan, path, time_law, cfg.pattern)
        self.planner = WipePlanner(self.sink, self.board, cfg, path, path_frame, time_law,
                                   force_profile, self._watch, self.events, self.home_position,
                                   self.home_rotation, coverage=self.plan)
        self.time_law, self.force_profile = self.planner.time_law, self.planner.force_profile
        told_plan = self.planner.plan(self.board, cfg.hover_height_m)
        self._use(told_plan)
        for planned in self.passes:
            check_on_board(self.board, planned.stroke.path, planned.stroke.time_law)
        for link in self.links:
            if link.slide is not None:
                check_on_board(self.board, link.slide.path, link.slide.time_law)
        self._on_slide = False
        self._contact_t = 0.0
        self._contact_force = 0.0
        self.hover_point = self._pass.descent.hover_point
        self._probe_phase: ProbePhase | None = None
        self.probing: BoardProbing | None = None
        self.board_estimate: BoardEstimate | None = None
        self.planning_us: list[float] = []
        if cfg.probe_points:
            self._probe_phase = ProbePhase(self.sink, self.board, self.guards, self.planner,
                                           told_plan, cfg, self.events)
            self.probing = self._probe_phase.probing
            self.planning_us = self._probe_phase.planning_us
            self.hover_point = self._probe_phase.hover_point
        self._approach: PoseSegment | None = None
        self._t0 = 0.0
        self._started = False
        self._planned_approach: tuple[NDArray[np.float64], PoseSegment] | None = None
        """The joint positions [rad] the warm-up planned the approach from, and that plan."""

    # ---------------------------------------------------------------- planning
    def _use(self, plan: WipePlan) -> None:
        """Make ``plan`` the task's: its board, path, pad orientation, passes, move home."""
        self.surface, self.path, self.wipe_rotation = plan.surface, plan.path, plan.wipe_rotation
        self.normal, self.board_R = plan.surface.normal, plan.surface.R
        self.passes, self.links = plan.passes, plan.links
        self.pass_index = 0
        self._pass = plan.passes[0]
        self._stroke = self._pass.stroke
        self._return = plan.back
        self.touch_point = self._pass.stroke.start_point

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
                if self._probe_phase is not None:
                    self._enter(Phase.PROBE, t)
                    self._probe_phase.start_at(t)
                else:
                    self._enter(Phase.DESCEND, t)
                    self._pass.descent.start_at(t)
            return
        if phase is Phase.PROBE:
            self._probe(t)
            return
        if phase is Phase.DESCEND:
            status = self._pass.descent.step(t, self.measured_force_n)
            if status == Descent.CONTACT:
                force = self.measured_force_n
                self.events.append((t, f"contact at {force:.2f} N"))
                self._enter(Phase.WIPE, t)
                # The position rests on the path's start while the force settles; the
                # orientation and angular rates stay as set here for the whole stroke.
                self._contact_t, self._contact_force = t, force
                self._stroke = self._pass.stroke
                self._stroke.start_at(t, force)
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
                if self.pass_index + 1 < len(self.passes):
                    # a lift between two passes: travel to the next one's hover point
                    travel = self._require(self.links[self.pass_index].travel)
                    self._next_pass()
                    self._enter(Phase.APPROACH, t)
                    travel.start_at(t)
                    self._approach = travel
                else:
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

    def _probe(self, t: float) -> None:
        """One PROBE cycle at ``t`` [s] (:class:`~qpwipe.behaviours.probe_phase.ProbePhase`):
        the task made the plan on the estimate once it is ready, DESCEND once the move to
        the stroke's start has ended, FAULT when a probe missed or the estimate is refused."""
        probe = self._require(self._probe_phase)
        outcome = probe.step(t, self.measured_force_n)
        if outcome == ProbePhase.AT_STROKE:
            self._enter(Phase.DESCEND, t)
            self._pass.descent.start_at(t)
        elif outcome == ProbePhase.PLANNED:
            self.board_estimate = probe.board_estimate
            self._use(self._require(probe.plan))  # from here on the board is the estimate
        elif outcome == ProbePhase.FAILED:
            self._fault(t, str(probe.failure))

    def _wipe(self, t: float) -> None:
        """One WIPE cycle at time ``t`` [s]: the stroke (force, path, contact watch) and, when
        it ends, the next stroke in contact (a slide, or the pass after one) or the lift-off."""
        stroke = self._stroke
        ended = stroke.step(t, self.measured_force_n)
        self.desired_force_n = stroke.force_n
        if not ended:
            return
        following: Stroke | None = None
        if self._on_slide:
            self._on_slide = False
            self._next_pass()
            following = self._pass.stroke
        elif self.pass_index < len(self.links):
            link = self.links[self.pass_index]
            if link.slide is not None:
                self._on_slide = True
                following = link.slide
            elif link.travel is None:  # a slide of no length: the next pass starts here
                self._next_pass()
                following = self._pass.stroke
        if following is None:
            self._enter(Phase.RETRACT, t)
            self._pass.lift_off.start_at(t, stroke.force_n)
            return
        # The ended stroke left the reference at rest on its end point, the start of the next
        # one, which holds it there for this cycle and moves from the next.
        self._stroke = following
        following.start_at(t, self._contact_force, self._contact_t)

    def _next_pass(self) -> None:
        self.pass_index += 1
        self._pass = self.passes[self.pass_index]

    @staticmethod
    def _require(value: _T | None) -> _T:
        """The phase's motion object; its absence is a bug in the state machine, not input."""
        if value is None:
            raise RuntimeError("WipingBehaviour: phase entered without its motion (internal error)")
        return value

    @property
    def expected_duration_s(self) -> float:
        """A generous upper bound on the task's duration [s] (for log preallocation)."""
        return duration_bound_s(self.config, float(np.linalg.norm(self.hover_point
                                                                  - self.home_position)),
                                self._return.profile.t_f, self.passes, self.links, self.probing)
