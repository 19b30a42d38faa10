"""The PROBE phase of the wiping behaviour (:class:`~qpwipe.behaviours.wiping.WipingBehaviour`):
the probes' touches (:class:`~qpwipe.behaviours.probing.BoardProbing`), the task planned
again on the plane they give, and the move to the stroke's start on it.

The planning runs on the 1 kHz loop, a piece a cycle while the last probe lifts
(docs/wiping.md says why): the estimate, the contact switch to the estimated board, the
:class:`~qpwipe.behaviours.plan.WipePlanner` pieces, the move to the stroke's start. The
behaviour makes the plan its own when :meth:`ProbePhase.step` says it is ready, and descends
when the move has ended.

Base frame, m, s, N, rad.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

from qpwipe.behaviours.base import Guard
from qpwipe.behaviours.board import Board
from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.guards import MissingForceGuard
from qpwipe.behaviours.phases import PoseSegment
from qpwipe.behaviours.plan import WipePlan, WipePlanner
from qpwipe.behaviours.probing import BoardEstimate, BoardProbing, choose_probe_points
from qpwipe.behaviours.sinks import ReferenceSink


class ProbePhase:
    """The PROBE phase of a wiping task: ``config.probe_points`` probes of the told ``board``
    on the path of ``told_plan`` (the task planned on the told board) under ``planner``'s
    time law (:func:`~qpwipe.behaviours.probing.choose_probe_points`, the paths of its other
    passes kept clear), the pad held at its orientation; then the task planned again with
    ``planner`` on the estimated board, and checked every cycle by ``guards`` on it.

    :meth:`step` returns :attr:`PROBING` (nothing for the behaviour to do), :attr:`FAILED`
    (:attr:`failure` says why: a probe missed the board, or the estimate is refused),
    :attr:`PLANNED` (:attr:`plan` and :attr:`board_estimate` are ready, once) or
    :attr:`AT_STROKE` (the move to the stroke's start has ended: descend).

    Attributes:
        probing: The :class:`~qpwipe.behaviours.probing.BoardProbing`.
        hover_point: Where the approach ends, above the first probe [m].
        board_estimate: What the probes found (None until :attr:`PLANNED`).
        plan: The :class:`~qpwipe.behaviours.plan.WipePlan` on the estimate (None until then).
        failure: Why the phase failed (None while it has not).
        planning_us: The time [µs] of each piece of planning on the estimate.
    """

    PROBING, FAILED, PLANNED, AT_STROKE = 0, 1, 2, 3

    def __init__(self, sink: ReferenceSink, board: Board, guards: tuple[Guard, ...],
                 planner: WipePlanner, told_plan: WipePlan, config: WipingConfig,
                 events: list[tuple[float, str]]) -> None:
        self.sink = sink
        self.guards = guards
        self.planner = planner
        self.config = config
        self.events = events
        self.wipe_rotation = told_plan.wipe_rotation
        others = [(p.stroke.path, p.stroke.time_law) for p in told_plan.passes[1:]]
        points = choose_probe_points(told_plan.path, planner.time_law, config.probe_points,
                                     others)
        self.probing = BoardProbing(sink, board, points, self.wipe_rotation, config, events)
        self.hover_point = self.probing.hover_point
        self.board_estimate: BoardEstimate | None = None
        self.plan: WipePlan | None = None
        self.failure: str | None = None
        self.planning_us: list[float] = []
        self._reference = sink.reference
        self._replan: Iterator[None] | None = None
        self._to_stroke: PoseSegment | None = None
        self._moving: PoseSegment | None = None
        self._now = 0.0

    def start_at(self, t: float) -> None:
        """Start the first probe's descent at ``t`` [s] (the tool at :attr:`hover_point`)."""
        self.probing.start_at(t)

    def step(self, t: float, measured_n: float) -> int:
        """One PROBE cycle at ``t`` [s] with the pressing force ``measured_n`` [N]: the probes;
        once every probe has touched, a piece of the planning per cycle while the last one
        lifts; then the move to the stroke's start. The reference of this cycle goes into the
        sink's arrays."""
        move = self._moving
        if move is not None:
            move.sample(t, *self._reference)
            return self.AT_STROKE if t >= move.t_end else self.PROBING
        probing = self.probing
        status = probing.step(t, measured_n)
        if status == BoardProbing.MISSED:
            self.failure = (f"no contact: probe {probing.count + 1} descended past where the "
                            f"board can be without reaching {self.config.contact_threshold_n} N")
            return self.FAILED
        outcome = self.PROBING
        if probing.count == len(probing.points) and self._to_stroke is None:
            if self._replan is None:  # the last touch's cycle: a generator, nothing run yet
                self._replan = self._plan_on_estimate()
            else:
                self._now = t
                next(self._replan, None)
                if self.failure is not None:
                    return self.FAILED
                if self._to_stroke is not None:
                    outcome = self.PLANNED
        if status == BoardProbing.LIFTED and self._to_stroke is not None:
            move = self._to_stroke
            move.start_at(t)
            move.sample(t, *self._reference)
            self._moving = move
        return outcome

    def _plan_on_estimate(self) -> Iterator[None]:
        """The task planned again on the probed plane, a piece per ``next``: the estimate, the
        contact switch, the :class:`~qpwipe.behaviours.plan.WipePlanner` pieces, the move to
        the stroke's start. Each piece's time goes to :attr:`planning_us`. An estimate
        :meth:`~qpwipe.behaviours.probing.BoardEstimate.refusal` refuses is a failure."""
        cfg, clock, times = self.config, time.perf_counter, self.planning_us
        probing = self.probing
        start = clock()
        estimate = probing.estimate(self.sink.robot.pad.radius_m)
        refusal = estimate.refusal(cfg.probe_max_tilt_rad)
        if refusal is not None:
            self.failure = refusal
            return
        self.events.append((self._now, estimate.describe()))
        times.append((clock() - start) * 1e6)
        yield
        start = clock()
        self.sink.use_board(estimate.board.R)
        for guard in self.guards:  # the force must appear at the estimated board from now on
            if isinstance(guard, MissingForceGuard):
                guard.set_board(estimate.board)
        times.append((clock() - start) * 1e6)
        yield
        plan = None
        for piece in self.planner.pieces(estimate.board, cfg.probe_clearance_m, times):
            plan = piece
            yield
        start = clock()
        if plan is None:  # pragma: no cover - pieces ends with the plan
            raise RuntimeError("WipePlanner.pieces ended without a plan (internal error)")
        hover = plan.passes[0].descent.hover_point
        self._to_stroke = PoseSegment(probing.end_point, hover, self.wipe_rotation,
                                      plan.wipe_rotation, cfg.approach_velocity_m_s,
                                      cfg.approach_acceleration_m_s2, 0.0)
        self.board_estimate = estimate
        self.plan = plan
        times.append((clock() - start) * 1e6)
