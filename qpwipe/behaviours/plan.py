"""The wiping task's motions on one board: :class:`WipePlan` (the path on the board, its
contact passes and the links between them, the move home), made by :class:`WipePlanner`.

A plan is made at once for the board the behaviour is told about, when the behaviour is built,
and again, one piece per call, for the board the probes found
(:mod:`qpwipe.behaviours.probing`): that one is planned on the 1 kHz loop, a piece a cycle,
because each piece costs 0.1-1 ms (more with its code cold after seconds unused), which one
cycle affords beside the controller and all of them together would not.

On a probed board the path is the told one carried with the board
(:func:`~qpwipe.behaviours.board.board_moved_to`): same arc length, so the same time law; the
config's circle is made again on the new plane, around the carried centre. A coverage plan
(:class:`~qpwipe.motion.coverage.CoveragePlan`, in the board frame) is lifted onto the board:
one pass per planned pass, one :class:`PassLink` between consecutive ones.

Base frame, m, s, N, rad.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from qpwipe.behaviours.board import Board, BoardPath, board_moved_to, path_in_base
from qpwipe.behaviours.config import WipingConfig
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
from qpwipe.behaviours.probing import BoardProbing
from qpwipe.behaviours.sinks import ReferenceSink
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.coverage import CoveragePlan, Transition
from qpwipe.motion.path_timing import VelocityLimitedProfile
from qpwipe.motion.paths import ArcLengthPath, CircularPath
from qpwipe.motion.profiles import TimeLaw

__all__ = ["PassLink", "WipePlan", "WipePlanner", "checked_plan", "duration_bound_s"]

FloatArray = NDArray[np.float64]


class PassLink(NamedTuple):
    """How a plan's pass leads to the next one: ``slide`` (a stroke in contact along the
    planned transition, settling for no time) or ``travel`` (after the pass's lift-off, the move
    in the air to the next pass's hover point); at most one is set (neither: a slide of no
    length, the next pass starts where this one ends)."""

    slide: Stroke | None
    travel: PoseSegment | None


@dataclass(frozen=True)
class WipePlan:
    """The task's motions on one board.

    Attributes:
        surface: The board they are planned on.
        path: The path on it, base frame.
        wipe_rotation: The pad's orientation on it (face down along its normal).
        passes: The :class:`~qpwipe.behaviours.phases.ContactPass` of the path (of each of
            a coverage plan's passes).
        links: The :class:`PassLink` from each pass to the next (``len(passes) - 1``).
        back: The move home from where the last lift-off ends.
    """

    surface: Board
    path: ArcLengthPath
    wipe_rotation: FloatArray
    passes: tuple[ContactPass, ...]
    links: tuple[PassLink, ...]
    back: PoseSegment


class WipePlanner:
    """Plans the wiping task on a board: ``path`` (None: ``config``'s circle) given in
    ``path_frame`` on the ``told`` board, under ``time_law`` (None: the seed's trapezoid over
    ``laps`` laps, :func:`~qpwipe.behaviours.phases.lap_time_law`), pressed with
    ``force_profile`` (None: :class:`~qpwipe.behaviours.phases.ContactRamp` to
    ``wipe_force_n``), the pad's orientation the one nearest ``home_rotation``, home at
    ``home_position``. With ``coverage`` (a plan in the board frame, instead of ``path`` and
    ``time_law``), its passes under
    :class:`~qpwipe.motion.path_timing.VelocityLimitedProfile` at the plan's limits.

    Attributes:
        told_path: The path on the told board, base frame (a plan's first pass).
        time_law, force_profile: As given, or the defaults.

    Raises:
        QpwipeValueError: a path that is not an ``ArcLengthPath``, a bad ``path_frame``, or
            ``laps`` other than 1 on a path that is not periodic.
    """

    def __init__(self, sink: ReferenceSink, told: Board, config: WipingConfig,
                 path: ArcLengthPath | None, path_frame: str, time_law: TimeLaw | None,
                 force_profile: ForceProfile | None, watch: ContactWatch,
                 events: list[tuple[float, str]], home_position: FloatArray,
                 home_rotation: FloatArray, coverage: CoveragePlan | None = None) -> None:
        self.sink = sink
        self.told = told
        self.config = cfg = config
        self.watch = watch
        self.events = events
        self.home_position = home_position
        self.home_rotation = home_rotation
        self._given_path, self._path_frame = path, path_frame
        self.coverage = coverage
        self.told_path = self.path_on(told)
        if coverage is not None:
            time_law = VelocityLimitedProfile(coverage.passes[0].path, coverage.limits)
        self.time_law = (lap_time_law(self.told_path, cfg.laps, cfg.lap_duration_s)
                         if time_law is None else time_law)
        self.force_profile = (ContactRamp(cfg.wipe_force_n, cfg.force_ramp_s)
                              if force_profile is None else force_profile)

    def path_on(self, surface: Board) -> ArcLengthPath:
        """The path on ``surface``, base frame: on the told board as given; on another, the
        config's circle made again around its carried centre, or the given path carried with
        the board."""
        cfg, told, path = self.config, self.told, self._given_path
        if self.coverage is not None:
            return self.coverage.passes[0].lifted(surface.point, surface.R)
        if path is None:
            centre = told.project(np.asarray(cfg.circle_center, dtype=float))
            if surface is not told:
                centre = surface.point + surface.R @ (told.R.T @ (centre - told.point))
            return CircularPath(centre, cfg.radius_m, normal=surface.normal)
        if surface is told:
            return path_in_base(told, path, self._path_frame)
        if self._path_frame == "board":
            return BoardPath(surface, path)
        return board_moved_to(told, surface, path)

    def pieces(self, surface: Board, hover_m: float,
               times_us: list[float] | None = None) -> Iterator[WipePlan | None]:
        """The plan on ``surface`` a piece per ``next``: the pad's orientation, the path, the
        stroke, the descent from ``hover_m`` [m] above the path's start, the lift-off, each
        further pass of a coverage plan with its link, the move home; each yields None, and
        the plan comes last. The time of each piece [µs] goes to ``times_us``."""
        cfg, sink, clock = self.config, self.sink, time.perf_counter
        times = times_us if times_us is not None else []
        start = clock()
        n = surface.normal
        R = wipe_orientation(self.home_rotation, n)
        times.append((clock() - start) * 1e6)
        yield None
        start = clock()
        path = self.told_path if surface is self.told else self.path_on(surface)
        times.append((clock() - start) * 1e6)
        yield None
        start = clock()
        stroke = Stroke(sink, path, self.time_law, self.force_profile, R, cfg.force_ramp_s,
                        self.watch)
        times.append((clock() - start) * 1e6)
        yield None
        start = clock()
        descent = Descent(sink.reference, stroke.start_point + hover_m * n, n, R,
                          hover_m + cfg.descend_depth_m, cfg.descend_speed_m_s,
                          cfg.contact_threshold_n)
        times.append((clock() - start) * 1e6)
        yield None
        start = clock()
        lift_off = LiftOff(sink, stroke.end_point, n, R, cfg.retract_distance_m,
                           cfg.retract_speed_m_s, cfg.force_ramp_s, cfg.release_threshold_n,
                           self.events)
        times.append((clock() - start) * 1e6)
        yield None
        passes = [ContactPass(descent, stroke, lift_off)]
        links: list[PassLink] = []
        coverage = self.coverage
        if coverage is not None:
            for item, transition in zip(coverage.passes[1:], coverage.transitions, strict=True):
                start = clock()
                following = self._pass_on(surface, R, item.lifted(surface.point, surface.R),
                                          VelocityLimitedProfile(item.path, coverage.limits),
                                          settle=transition.kind == "lift")
                links.append(self._link(surface, R, coverage, transition, passes[-1], following))
                passes.append(following)
                times.append((clock() - start) * 1e6)
                yield None
        start = clock()
        back = PoseSegment(passes[-1].lift_off.end_point, self.home_position, R,
                           self.home_rotation, cfg.approach_velocity_m_s,
                           cfg.approach_acceleration_m_s2, 0.0)
        plan = WipePlan(surface, path, R, tuple(passes), tuple(links), back)
        times.append((clock() - start) * 1e6)
        yield plan

    def _pass_on(self, surface: Board, R: FloatArray, path: ArcLengthPath, time_law: TimeLaw,
                 settle: bool) -> ContactPass:
        """A further pass of a coverage plan on ``surface``: the descent from
        ``hover_height_m`` to the path's start, the stroke (after the force settles for
        ``force_ramp_s`` when ``settle``: a stroke reached by a descent), the lift-off."""
        cfg, n, sink = self.config, surface.normal, self.sink
        settle_s = cfg.force_ramp_s if settle else 0.0
        stroke = Stroke(sink, path, time_law, self.force_profile, R, settle_s, self.watch)
        hover = stroke.start_point + cfg.hover_height_m * n
        descent = Descent(sink.reference, hover, n, R, cfg.hover_height_m + cfg.descend_depth_m,
                          cfg.descend_speed_m_s, cfg.contact_threshold_n)
        lift_off = LiftOff(sink, stroke.end_point, n, R, cfg.retract_distance_m,
                           cfg.retract_speed_m_s, cfg.force_ramp_s, cfg.release_threshold_n,
                           self.events)
        return ContactPass(descent, stroke, lift_off)

    def _link(self, surface: Board, R: FloatArray, coverage: CoveragePlan, transition: Transition,
              before: ContactPass, after: ContactPass) -> PassLink:
        """The link of ``transition`` (a slide in contact, or a lift's move in the air) from
        pass ``before`` to pass ``after`` on ``surface``."""
        cfg = self.config
        if transition.kind == "slide":
            slide_path = transition.path
            if slide_path is None:  # the next pass starts where this one ends
                return PassLink(None, None)
            return PassLink(Stroke(self.sink, slide_path.lift(surface.point, surface.R),
                                   VelocityLimitedProfile(slide_path, coverage.limits),
                                   self.force_profile, R, 0.0, self.watch), None)
        return PassLink(None, PoseSegment(before.lift_off.end_point, after.descent.hover_point,
                                          R, R, cfg.approach_velocity_m_s,
                                          cfg.approach_acceleration_m_s2, 0.0))

    def plan(self, surface: Board, hover_m: float) -> WipePlan:
        """The whole plan on ``surface`` at once (:meth:`pieces`)."""
        *_, plan = self.pieces(surface, hover_m)
        if plan is None:  # pragma: no cover - pieces ends with the plan
            raise RuntimeError("WipePlanner.pieces ended without a plan (internal error)")
        return plan


def checked_plan(plan: CoveragePlan | None, path: ArcLengthPath | None,
                  time_law: TimeLaw | None, pattern: str) -> CoveragePlan | None:
    """``plan`` when it is one and comes alone (no path, no time law); None for none, when a
    path is given or the config's pattern is the circle."""
    if plan is None:
        if path is None and pattern != "circle":
            raise QpwipeValueError(
                f"config.pattern = {pattern!r} needs a coverage plan over the ink: "
                "plan=qpwipe.behaviours.coverage.plan_wipe(mask, config)"
            )
        return None
    if not isinstance(plan, CoveragePlan) or not plan.passes:
        raise QpwipeValueError(f"plan must be a CoveragePlan with passes, got {plan!r}")
    if path is not None or time_law is not None:
        raise QpwipeValueError("give either a plan or a path (and time law), not both")
    return plan


def duration_bound_s(cfg: WipingConfig, approach_m: float, return_s: float,
                     passes: tuple[ContactPass, ...], links: tuple[PassLink, ...],
                     probing: BoardProbing | None) -> float:
    """A generous upper bound [s] on a wiping task's duration (for log preallocation): the
    approach of ``approach_m`` [m] and the return of ``return_s`` [s], each pass's descent,
    force ramps, stroke and lift, each link's slide or travel, the probes."""
    travel = (approach_m / cfg.approach_velocity_m_s
              + cfg.approach_velocity_m_s / cfg.approach_acceleration_m_s2 + return_s)
    descend = (cfg.hover_height_m + cfg.descend_depth_m) / cfg.descend_speed_m_s + 1.0
    retract = cfg.retract_distance_m / cfg.retract_speed_m_s + 1.0
    touch = descend + 2 * cfg.force_ramp_s + retract
    total = travel + touch + sum(float(p.stroke.time_law.t_f) for p in passes)
    for link in links:
        if link.slide is not None:
            total += float(link.slide.time_law.t_f)
        if link.travel is not None:
            total += link.travel.profile.t_f + touch
    if probing is not None:  # the probes, the move to the stroke (a turn of at most 0.5 rad:
        # 1.5 s), its short descent
        total += (probing.expected_duration_s + 1.5
                  + (cfg.probe_clearance_m + cfg.descend_depth_m) / cfg.descend_speed_m_s + 1.0)
    return total + cfg.done_hold_s + 2.0
