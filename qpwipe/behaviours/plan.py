"""The wiping task's motions on one board: :class:`WipePlan` (the path on the board, its
contact pass, the move home), made by :class:`WipePlanner`.

A plan is made at once for the board the behaviour is told about, when the behaviour is built,
and again, one piece per call, for the board the probes found
(:mod:`qpwipe.behaviours.probing`): that one is planned on the 1 kHz loop, a piece a cycle,
because each piece costs 0.1-1 ms (more with its code cold after seconds unused), which one
cycle affords beside the controller and all of them together would not.

On a probed board the path is the told one carried with the board
(:func:`~qpwipe.behaviours.board.board_moved_to`): same arc length, so the same time law; the
config's circle is made again on the new plane, around the carried centre.

Base frame, m, s, N, rad.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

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
from qpwipe.behaviours.sinks import ReferenceSink
from qpwipe.motion.paths import ArcLengthPath, CircularPath
from qpwipe.motion.profiles import TimeLaw

__all__ = ["WipePlan", "WipePlanner"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class WipePlan:
    """The task's motions on one board.

    Attributes:
        surface: The board they are planned on.
        path: The path on it, base frame.
        wipe_rotation: The pad's orientation on it (face down along its normal).
        passes: The :class:`~qpwipe.behaviours.phases.ContactPass` of the path.
        back: The move home from where the last lift-off ends.
    """

    surface: Board
    path: ArcLengthPath
    wipe_rotation: FloatArray
    passes: tuple[ContactPass, ...]
    back: PoseSegment


class WipePlanner:
    """Plans the wiping task on a board: ``path`` (None: ``config``'s circle) given in
    ``path_frame`` on the ``told`` board, under ``time_law`` (None: the seed's trapezoid over
    ``laps`` laps, :func:`~qpwipe.behaviours.phases.lap_time_law`), pressed with
    ``force_profile`` (None: :class:`~qpwipe.behaviours.phases.ContactRamp` to
    ``wipe_force_n``), the pad's orientation the one nearest ``home_rotation``, home at
    ``home_position``.

    Attributes:
        told_path: The path on the told board, base frame.
        time_law, force_profile: As given, or the defaults.

    Raises:
        QpwipeValueError: a path that is not an ``ArcLengthPath``, a bad ``path_frame``, or
            ``laps`` other than 1 on a path that is not periodic.
    """

    def __init__(self, sink: ReferenceSink, told: Board, config: WipingConfig,
                 path: ArcLengthPath | None, path_frame: str, time_law: TimeLaw | None,
                 force_profile: ForceProfile | None, watch: ContactWatch,
                 events: list[tuple[float, str]], home_position: FloatArray,
                 home_rotation: FloatArray) -> None:
        self.sink = sink
        self.told = told
        self.config = cfg = config
        self.watch = watch
        self.events = events
        self.home_position = home_position
        self.home_rotation = home_rotation
        self._given_path, self._path_frame = path, path_frame
        self.told_path = self.path_on(told)
        self.time_law = (lap_time_law(self.told_path, cfg.laps, cfg.lap_duration_s)
                         if time_law is None else time_law)
        self.force_profile = (ContactRamp(cfg.wipe_force_n, cfg.force_ramp_s)
                              if force_profile is None else force_profile)

    def path_on(self, surface: Board) -> ArcLengthPath:
        """The path on ``surface``, base frame: on the told board as given; on another, the
        config's circle made again around its carried centre, or the given path carried with
        the board."""
        cfg, told, path = self.config, self.told, self._given_path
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
        stroke, the descent from ``hover_m`` [m] above the path's start, the lift-off, the move
        home; each yields None, and the plan comes last. The time of each piece [µs] goes to
        ``times_us``."""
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
        start = clock()
        back = PoseSegment(lift_off.end_point, self.home_position, R, self.home_rotation,
                           cfg.approach_velocity_m_s, cfg.approach_acceleration_m_s2, 0.0)
        plan = WipePlan(surface, path, R, (ContactPass(descent, stroke, lift_off),), back)
        times.append((clock() - start) * 1e6)
        yield plan

    def plan(self, surface: Board, hover_m: float) -> WipePlan:
        """The whole plan on ``surface`` at once (:meth:`pieces`)."""
        *_, plan = self.pieces(surface, hover_m)
        if plan is None:  # pragma: no cover - pieces ends with the plan
            raise RuntimeError("WipePlanner.pieces ended without a plan (internal error)")
        return plan
