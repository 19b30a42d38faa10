"""Finding the board by touch: a few probes before the stroke, and the plane they give.

The board a behaviour is told about (:class:`~qpwipe.behaviours.board.Board`) is what a user
can measure: roughly. The real board may be some 15 mm higher or lower and tilted a few
degrees. :class:`BoardProbing` touches it at a few points of the path before the stroke, and
:func:`fit_plane` makes a :class:`BoardEstimate` of the touches; the behaviour then plans the
stroke on the estimated plane (the force task's normal and selection frame, the pad's
orientation, the path) while the last probe lifts off.

Why touches before the stroke rather than an estimate updated while wiping:

* a touch gives a position, from the joint encoders through the kinematics: sub-millimetre
  whatever the friction and the force signal (the measured force's direction carries the
  friction, half to all of the normal force at mu = 0.5-1, 27-45 deg off the normal, and a
  Franka's estimated wrench a configuration-dependent bias besides);
* the whole stroke runs on one plane from its first cycle: one contact switch, prepared before
  the stroke; no normal or pad orientation turned while pressing, no stretch of path wiped on a
  wrong plane before the estimate settles;
* the impedance baseline runs the same probes.

The price is time: the PROBE phase of the default circle lasts 8.7 s (three touches, each a
descent at ``probe_speed_m_s``, a lift and a move); docs/board-estimate.md has the figures.

Where the probes go (:func:`choose_probe_points`): on the path, where the pad will wipe: its
start point, the path's point farthest from it, the one farthest from the line of those two, then
each farthest from those chosen; visited in an order that ends at the path's start, so that the
stroke starts where the last probe touched.

How they move: the first descends from ``hover_height_m`` above the told board, where the
approach ends. After each touch the tool lifts ``probe_clearance_m`` along the told normal and
moves straight to the next probe's hover point, ``probe_clearance_m`` above the highest the
board can be there: the plane known so far (the told normal through one touch; the line of two
touches) tilted by up to ``probe_max_tilt_rad``. That bound grows linearly along the move from
the last touch, so the whole move keeps the clearance. Every move is planned when the behaviour
is built, on the told board, and started with its ends moved by what the touches found
(:meth:`~qpwipe.behaviours.phases.PoseSegment.start_at`): a touch's cycle plans nothing.

The plane (:func:`fit_plane`): least squares through the pad centre at each touch, in the told
board's frame. The pad's face is parallel to the told board during the probes, so on a board
tilted by theta the pad touches with its rim, its centre ``r tan(theta)`` (along the told
normal) above the surface at every touch: the tilt comes out unbiased and that offset is taken
off the height. What remains is the pad's compression at the contact threshold (about 0.3 mm at
5 N with the default felt), the same at every touch. A probe reads the tool's position at the
state of the cycle before the force crossed the threshold (one cycle, 0.015 mm at 15 mm/s, the
same at every touch), because reading it costs nothing there.

Base frame, m, s, N, rad.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qpwipe.behaviours.board import (
    PATH_PLANE_TOLERANCE_M,
    Board,
    PlaneOffset,
    plane_offset,
    tilted_board,
)
from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.phases import NORMAL_ACCELERATION_M_S2, Descent, PoseSegment
from qpwipe.behaviours.sinks import ReferenceSink
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import ArcLengthPath, TimeLaw

__all__ = [
    "MIN_PROBE_SPREAD_M", "BoardEstimate", "BoardProbing", "choose_probe_points", "fit_plane",
    "plane_coefficients", "probe_descents",
]

FloatArray = NDArray[np.float64]

MIN_PROBE_SPREAD_M = 0.02
"""How far [m] the third probe must be from the line of the first two: a path narrower than
that cannot show the board's tilt about its line."""

_PATH_SAMPLES = 257
"""Points of the path :func:`choose_probe_points` chooses from."""


def choose_probe_points(path: ArcLengthPath, time_law: TimeLaw, count: int,
                        others: Sequence[tuple[ArcLengthPath, TimeLaw]] = ()) -> FloatArray:
    """Where to touch the board: ``count`` points of ``path`` (base frame) between its time
    law's start and goal, or of the ``others`` (a coverage plan's further passes, each with
    its time law), in the order to visit them, the path's start point last (the module
    docstring says how they are chosen).

    Raises:
        QpwipeValueError: ``count`` below 3, or paths whose points lie within
            :data:`MIN_PROBE_SPREAD_M` of a line.
    """
    if count < 3:
        raise QpwipeValueError(f"a plane takes at least 3 probes, got {count}")
    sampled = []
    for each, law in ((path, time_law), *others):
        s = np.linspace(float(law.q_i), float(law.q_f), _PATH_SAMPLES)
        sampled.append(np.asarray(each.position(s), dtype=float).reshape(-1, 3))
    points = np.concatenate(sampled)
    chosen = [0]
    for k in range(1, count):
        if k == 2:
            p0, p1 = points[chosen[0]], points[chosen[1]]
            u = (p1 - p0) / np.linalg.norm(p1 - p0)
            rel = points - p0
            distance = np.linalg.norm(rel - np.outer(rel @ u, u), axis=1)
            if float(distance.max()) < MIN_PROBE_SPREAD_M:
                raise QpwipeValueError(
                    f"path: its points lie within {distance.max() * 1e3:.1f} mm of a line (at "
                    f"least {MIN_PROBE_SPREAD_M * 1e3:g} mm needed): probes along it cannot "
                    "find the board's tilt about it; probe_points = 0 trusts the told board"
                )
        else:
            distance = np.min(np.linalg.norm(points[:, None, :] - points[chosen][None], axis=2),
                              axis=1)
        chosen.append(int(np.argmax(distance)))
    tour = [chosen[0]]
    rest = chosen[1:]
    while rest:  # backwards from the start: the nearest remaining point comes before it
        j = min(rest, key=lambda i: float(np.linalg.norm(points[i] - points[tour[0]])))
        rest.remove(j)
        tour.insert(0, j)
    return points[tour].copy()


@dataclass(frozen=True)
class BoardEstimate:
    """The board's plane as the probes found it.

    Attributes:
        told: The board the behaviour was told about.
        board: The estimated board: the told one turned by the smallest rotation taking its
            normal onto the estimated one, its surface point where the estimated plane crosses
            the told normal through the told surface point
            (:func:`~qpwipe.behaviours.board.tilted_board`).
        contacts: The pad centre's position at each touch [m], base frame, (k, 3), in the
            order of the touches.
        residual_m: RMS distance [m] of the contacts from the fitted plane (zero with 3).
        rim_offset_m: How far [m] the pad's centre was above the surface at the touches, along
            the estimated normal (its radius times the sine of the tilt), taken off the height.
    """

    told: Board
    board: Board
    contacts: FloatArray
    residual_m: float
    rim_offset_m: float

    @property
    def offset(self) -> PlaneOffset:
        """The estimated plane's height and tilt against the told board."""
        return plane_offset(self.told, self.board)

    def refusal(self, max_tilt_rad: float) -> str | None:
        """Why this estimate is not to be wiped on (None: it is): tilted more than
        ``max_tilt_rad`` [rad] from the told board (the probes' moves were planned for less,
        and so much more than told says a probe touched something else), or touches off
        their plane by more than :data:`~qpwipe.behaviours.board.PATH_PLANE_TOLERANCE_M`
        (RMS: a board that is not flat, or a probe that missed it)."""
        tilt = self.offset.tilt_rad
        if tilt > max_tilt_rad:
            return (f"board estimate: tilted {math.degrees(tilt):.2f} deg from the told board, "
                    f"more than probe_max_tilt_rad = {math.degrees(max_tilt_rad):.2f} deg")
        if self.residual_m > PATH_PLANE_TOLERANCE_M:
            return (f"board estimate: the probes are {self.residual_m * 1e3:.2f} mm (RMS) off "
                    f"their plane (at most {PATH_PLANE_TOLERANCE_M * 1e3:g} mm): the board is "
                    "not flat, or a probe missed it")
        return None

    def describe(self) -> str:
        """The estimate against the told board, in one line (mm, deg)."""
        o = self.offset
        return (f"board estimate: {o.height_m * 1e3:+.2f} mm, tilted "
                f"{math.degrees(o.tilt_rad):.2f} deg (about x {math.degrees(o.tilt_x_rad):+.2f}, "
                f"y {math.degrees(o.tilt_y_rad):+.2f}) from the told board")


def probe_descents(board: Board, points: FloatArray, config: WipingConfig
                   ) -> tuple[FloatArray, tuple[float, ...]]:
    """Where each probe's descent starts on the told ``board`` and how far it may go [m],
    for ``points`` in visit order (base frame, (k, 3)): the first from ``hover_height_m``
    above its point, to ``descend_depth_m`` below it; each next from ``probe_clearance_m``
    above the highest the board can be there (the tilt allowance: ``tan(probe_max_tilt_rad)``
    times the distance from the first point, then from the line of the first two, then none),
    to ``descend_depth_m`` below the lowest. The behaviour moves these hovers by what the
    touches found (:class:`BoardProbing`); :mod:`qpwipe.apps.feasibility` checks them as
    planned.

    Returns:
        The hover points (k, 3) [m] and the descents' lengths [m].
    """
    cfg, n, k = config, board.normal, len(points)
    local = (np.asarray(points, dtype=float) - board.point) @ board.R
    tan_max = math.tan(cfg.probe_max_tilt_rad)
    allowance = [0.0] * k  # how much higher than predicted the board can be at probe i
    if k > 1:
        allowance[1] = tan_max * float(np.linalg.norm(local[1, :2] - local[0, :2]))
    if k > 2:
        u = (local[1, :2] - local[0, :2]) / np.linalg.norm(local[1, :2] - local[0, :2])
        rel = local[2, :2] - local[0, :2]
        allowance[2] = tan_max * abs(float(rel[0] * u[1] - rel[1] * u[0]))
    heights = [cfg.hover_height_m] + [a + cfg.probe_clearance_m for a in allowance[1:]]
    hovers = np.asarray(points, dtype=float) + np.outer(heights, n)
    distances = tuple([cfg.hover_height_m + cfg.descend_depth_m]
                      + [h + a + cfg.descend_depth_m
                         for h, a in zip(heights[1:], allowance[1:], strict=True)])
    return hovers, distances


def fit_plane(told: Board, contacts: FloatArray, pad_radius_m: float) -> BoardEstimate:
    """The plane through ``contacts`` (pad centres at the touches [m], base frame, (k, 3),
    k >= 3) by least squares, as heights over the told board's plane, corrected for the pad
    touching with its rim (the module docstring says why). Plain float math
    (:func:`plane_coefficients`) but for a few small array operations: it runs on a cycle of
    the 1 kHz loop.

    Raises:
        QpwipeValueError: fewer than 3 contacts, or contacts within
            :data:`MIN_PROBE_SPREAD_M` of a line.
    """
    c = np.asarray(contacts, dtype=float)
    if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 3:
        raise QpwipeValueError(f"fit_plane needs (k >= 3, 3) contacts, got shape {c.shape}")
    k = len(c)
    local = ((c - told.point) @ told.R).tolist()
    xs, ys, hs = [p[0] for p in local], [p[1] for p in local], [p[2] for p in local]
    if _thinnest_spread(xs, ys, k) < 0.5 * MIN_PROBE_SPREAD_M:
        raise QpwipeValueError(
            "fit_plane: the contacts lie within "
            f"{_thinnest_spread(xs, ys, k) * 1e3:.1f} mm (RMS) of a line"
        )
    a, b, slope_y = plane_coefficients(xs, ys, hs, k)
    cos_tilt = 1.0 / math.sqrt(1.0 + b * b + slope_y * slope_y)
    squares = sum((hs[j] - a - b * xs[j] - slope_y * ys[j]) ** 2 for j in range(k))
    residual = math.sqrt(squares / k) * cos_tilt  # along the plane's normal
    rim = pad_radius_m * math.hypot(b, slope_y)  # r tan(theta), along the told normal
    normal = told.R @ np.array([-b * cos_tilt, -slope_y * cos_tilt, cos_tilt])
    board = tilted_board(told, normal, a - rim)
    return BoardEstimate(told, board, c.copy(), residual, rim * cos_tilt)


def _thinnest_spread(xs: list[float], ys: list[float], k: int) -> float:
    """The RMS distance [m] of the first ``k`` points ``(x, y)`` from their best line (the
    smaller principal spread)."""
    mx, my = sum(xs[:k]) / k, sum(ys[:k]) / k
    sxx = sum((x - mx) ** 2 for x in xs[:k]) / k
    syy = sum((y - my) ** 2 for y in ys[:k]) / k
    sxy = sum((xs[j] - mx) * (ys[j] - my) for j in range(k)) / k
    half_trace = 0.5 * (sxx + syy)
    smallest = half_trace - math.sqrt(max(half_trace * half_trace - (sxx * syy - sxy * sxy), 0.0))
    return math.sqrt(max(smallest, 0.0))


class BoardProbing:
    """Touch the board at ``points`` (base frame, in visit order:
    :func:`choose_probe_points`) with the pad held at ``rotation``, planned on the told
    ``board``; the module docstring says how the probes move.

    :meth:`step` returns :attr:`MOVING`, :attr:`MISSED` (a descent went past where the board
    can be without contact) or :attr:`LIFTED` (every probe touched; the tool holds
    :attr:`end_point`, ``probe_clearance_m`` above the last touch). Each touch goes to
    ``events``.

    Attributes:
        hover_point: Where the first probe's descent starts (the approach's goal) [m].
        contacts: The pad centre at each touch [m], (k, 3); the first :attr:`count` rows valid.
        count: Touches so far.
    """

    MOVING, MISSED, LIFTED = 0, 1, 2
    _DESCEND, _LIFT, _TRANSFER, _DONE = 0, 1, 2, 3

    def __init__(self, sink: ReferenceSink, board: Board, points: FloatArray,
                 rotation: FloatArray, config: WipingConfig,
                 events: list[tuple[float, str]]) -> None:
        cfg = config
        pts = np.asarray(points, dtype=float)
        k = len(pts)
        self.board = board
        self.events = events
        self.points = pts.copy()
        self.reference = sink.reference
        self.threshold_n = cfg.contact_threshold_n
        self._tool = sink.tool_position
        n = board.normal
        self._normal = n
        self._R_rows = board.R.tolist()
        self._o = board.point.tolist()
        local = (pts - board.point) @ board.R
        self._x, self._y = local[:, 0].tolist(), local[:, 1].tolist()
        self._h_told = local[:, 2].tolist()
        self._h = [0.0] * k  # the touches' heights over the told plane [m]
        clearance = cfg.probe_clearance_m
        hovers, distances = probe_descents(board, pts, cfg)
        self.descents = [Descent(sink.reference, hover, n, rotation, distance,
                                 cfg.probe_speed_m_s, cfg.contact_threshold_n)
                         for hover, distance in zip(hovers, distances, strict=True)]
        self.lifts = [PoseSegment(p, p + clearance * n, rotation, rotation, cfg.retract_speed_m_s,
                                  NORMAL_ACCELERATION_M_S2, 0.0) for p in pts]
        self.transfers = [
            PoseSegment(pts[i] + clearance * n, self.descents[i + 1].hover_point, rotation,
                        rotation, cfg.approach_velocity_m_s, cfg.approach_acceleration_m_s2, 0.0)
            for i in range(k - 1)
        ]
        self.hover_point = self.descents[0].hover_point
        # the planned points make a plane (or this raises), and the fit's first call is paid
        fit_plane(board, pts, 0.0)
        self.contacts = np.zeros((k, 3))
        self.count = 0
        self._shift = np.zeros(3)  # the last touch's pad centre minus its planned point
        self._next_shift = np.zeros(3)  # where the next hover is moved to
        self._stage = self._DESCEND
        self._index = 0

    @property
    def end_point(self) -> FloatArray:
        """Where the last lift ends [m] (after the last touch; a new array)."""
        return self.lifts[-1].end_point

    @property
    def expected_duration_s(self) -> float:
        """An upper bound [s] on the probing's duration (every descent to its miss)."""
        return float(sum(d.segment.profile.t_f for d in self.descents)
                     + sum(m.profile.t_f for m in (*self.lifts, *self.transfers)))

    def start_at(self, t: float) -> None:
        """Start the first probe's descent at ``t`` [s] (the tool at :attr:`hover_point`)."""
        self._stage, self._index, self.count = self._DESCEND, 0, 0
        self.descents[0].start_at(t)

    def step(self, t: float, measured_n: float) -> int:
        """One cycle at ``t`` [s] with the pressing force ``measured_n`` [N] along the told
        normal: the reference of this cycle into the sink's arrays."""
        i, ref = self._index, self.reference
        stage = self._stage
        if stage == self._DESCEND:
            status = self.descents[i].step(t, measured_n)
            if status == Descent.MISSED:
                return self.MISSED
            if status == Descent.CONTACT:
                self._touched(t, i, measured_n)
                lift = self.lifts[i]
                lift.start_at(t, self._shift, self._shift)
                lift.sample(t, *ref)
                self._stage = self._LIFT
            return self.MOVING
        if stage == self._LIFT:
            lift = self.lifts[i]
            lift.sample(t, *ref)
            if t < lift.t_end:
                return self.MOVING
            if i == len(self.lifts) - 1:
                self._stage = self._DONE
                return self.LIFTED
            rise = self._predict(self._x[i + 1], self._y[i + 1]) - self._h_told[i + 1]
            np.multiply(self._normal, rise, out=self._next_shift)
            transfer = self.transfers[i]
            transfer.start_at(t, self._shift, self._next_shift)
            transfer.sample(t, *ref)
            self._stage = self._TRANSFER
            return self.MOVING
        if stage == self._TRANSFER:
            transfer = self.transfers[i]
            transfer.sample(t, *ref)
            if t >= transfer.t_end:
                self._index = i + 1
                self.descents[i + 1].start_at(t, self._next_shift)
                self._stage = self._DESCEND
            return self.MOVING
        self.lifts[-1].sample(t, *ref)  # done: hold where the last lift ended
        return self.LIFTED

    def _touched(self, t: float, i: int, measured_n: float) -> None:
        """Record touch ``i``: the tool's position at the last step's state, its height over
        the told plane (plain float math: a touch's cycle)."""
        c = self.contacts[i]
        np.copyto(c, self._tool)
        np.subtract(c, self.points[i], out=self._shift)
        o, R = self._o, self._R_rows
        d0, d1, d2 = float(c[0]) - o[0], float(c[1]) - o[1], float(c[2]) - o[2]
        h = R[0][2] * d0 + R[1][2] * d1 + R[2][2] * d2
        self._h[i] = h
        self.count = i + 1
        self.events.append((t, f"probe {i + 1}: contact at {measured_n:.2f} N, "
                               f"{h * 1e3:+.1f} mm from the told board"))

    def _predict(self, x: float, y: float) -> float:
        """The height [m] over the told plane where the pad will touch at the told-frame point
        ``(x, y)``, from the touches so far: the first's height; then along the line of the
        first two; then their least-squares plane (plain float math)."""
        k, xs, ys, hs = self.count, self._x, self._y, self._h
        if k == 1:
            return hs[0]
        if k == 2:
            ex, ey = xs[1] - xs[0], ys[1] - ys[0]
            frac = ((x - xs[0]) * ex + (y - ys[0]) * ey) / (ex * ex + ey * ey)
            return hs[0] + frac * (hs[1] - hs[0])
        a, b, c = plane_coefficients(xs, ys, hs, k)
        return a + b * x + c * y

    def estimate(self, pad_radius_m: float) -> BoardEstimate:
        """The plane of every touch (:func:`fit_plane`), once :meth:`step` returned
        :attr:`LIFTED`.

        Raises:
            QpwipeValueError: fewer touches than probes so far.
        """
        if self.count < len(self.points):
            raise QpwipeValueError(
                f"estimate: {self.count} of {len(self.points)} probes have touched the board"
            )
        return fit_plane(self.board, self.contacts, pad_radius_m)


def plane_coefficients(xs: list[float], ys: list[float], hs: list[float],
                       k: int) -> tuple[float, float, float]:
    """``(a, b, c)`` of the least-squares plane ``h = a + b x + c y`` through the first ``k``
    (>= 3) points, by the normal equations about the points' centroid in plain float math
    (a few µs: it runs on a touch's cycle)."""
    mx = sum(xs[:k]) / k
    my = sum(ys[:k]) / k
    mh = sum(hs[:k]) / k
    sxx = sxy = syy = sxh = syh = 0.0
    for j in range(k):
        dx, dy, dh = xs[j] - mx, ys[j] - my, hs[j] - mh
        sxx += dx * dx
        sxy += dx * dy
        syy += dy * dy
        sxh += dx * dh
        syh += dy * dh
    det = sxx * syy - sxy * sxy
    b = (sxh * syy - syh * sxy) / det
    c = (syh * sxx - sxh * sxy) / det
    return mh - b * mx - c * my, b, c
