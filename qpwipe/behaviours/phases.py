"""The pieces a contact behaviour is made of, each planned when built and started on a cycle.

* :class:`PoseSegment`: a free-space move (rectilinear, orientation slerp, one trapezoid):
  the approach, the return, the moves along the board normal.
* :class:`Descent`: down the board normal from a hover point until the pressing force
  declares contact, or a miss past the surface.
* :class:`Stroke`: a path on the board under its time law, pressed with a
  :class:`ForceProfile` (by default :class:`ContactRamp`, the seed's ramp from the contact
  force); :class:`ContactWatch` counts the cycles the contact is lost.
* :class:`LiftOff`: the force unloaded at the stroke's end, the contact released, the tool
  lifted along the normal until free.
* :class:`ContactPass`: one descent, stroke and lift-off: one pass over the board.

Everything is planned in the constructors: a transition of the state machine only calls
``start_at``, because planning on the transition's cycle cost 0.35-4.9 ms in the paced loop,
the planning code cold after seconds unused (docs/benchmarks.md, "The transitions"). The
``step`` methods write the reference of one cycle into the sink's preallocated arrays.

Base frame, m, s, N, rad.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, F, compiled, void
from qpwipe._validation import finite_float, positive_float
from qpwipe.behaviours.sinks import ReferenceArrays, ReferenceSink
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import (
    ArcLengthPath,
    PathTrajectory,
    RectilinearPath,
    TimeLaw,
    TrapezoidalProfile,
)
from qpwipe.robot.rotations import rotation_slerp_into

__all__ = [
    "NORMAL_ACCELERATION_M_S2", "TURN_ACCELERATION_RAD_S2", "TURN_VELOCITY_RAD_S", "ContactPass",
    "ContactRamp", "ContactWatch", "Descent", "ForceProfile", "LiftOff", "PoseSegment", "Stroke",
    "lap_time_law", "wipe_orientation",
]

FloatArray = NDArray[np.float64]

NORMAL_ACCELERATION_M_S2 = 0.2
"""Acceleration limit of the moves along the board normal, the descent and the lift-off
[m/s^2]."""

TURN_VELOCITY_RAD_S = 0.5
"""Angular velocity limit [rad/s] of a :class:`PoseSegment` that turns the pad."""

TURN_ACCELERATION_RAD_S2 = 1.0
"""Angular acceleration limit [rad/s^2] of a :class:`PoseSegment` that turns the pad (5 deg
in 0.6 s)."""

MAX_LOSS_EVENTS = 10
"""Contact losses recorded as events; later ones are only counted."""


def wipe_orientation(home_rotation: FloatArray, normal: FloatArray) -> FloatArray:
    """The rotation closest to ``home_rotation`` whose z axis is ``-normal`` (pad face down on
    a board whose outward normal is ``normal``, base frame)."""
    z = home_rotation[:, 2]
    target = -normal / np.linalg.norm(normal)
    axis = np.cross(z, target)
    s, c = float(np.linalg.norm(axis)), float(z @ target)
    if s < 1e-12:
        if c > 0.0:
            return home_rotation.copy()
        # Opposite: turn half a turn about the home x axis.
        return pin.exp3(math.pi * home_rotation[:, 0]) @ home_rotation
    return pin.exp3(axis / s * math.atan2(s, c)) @ home_rotation


class PoseSegment:
    """A rectilinear move from ``start`` to ``end`` [m] with the orientation slerped from
    ``R_start`` to ``R_end``, both under one minimum-time trapezoid (``v_max`` [m/s],
    ``a_max`` [m/s^2], and the turn within :data:`TURN_VELOCITY_RAD_S` and
    :data:`TURN_ACCELERATION_RAD_S2`) starting at ``t_start`` [s]. A move of (almost) no
    length still turns, over 2 s.

    :meth:`start_at` may move the planned ends (a surface found by touch, not where it was
    told): the move then runs straight between the moved ends under the planned profile.

    Attributes:
        point: The end point [m] (a copy of ``end``).
        t_start, t_end: When the move starts and ends [s].
        profile: Its trapezoid over the length [m] (over 1 for a move of no length).
        trajectory: The position's trajectory (None for a move of no length).
    """

    def __init__(self, start: FloatArray, end: FloatArray, R_start: FloatArray,
                 R_end: FloatArray, v_max: float, a_max: float, t_start: float) -> None:
        length = float(np.linalg.norm(end - start))
        self.R_start = np.array(R_start, dtype=np.float64, order="C")  # the compiled slerp reads C
        self.rotvec = np.array(pin.log3(R_start.T @ R_end), dtype=np.float64)
        self.axis_base = self.R_start @ self.rotvec  # the rotation axis*angle, base frame
        self.t_start = t_start
        self.point = end.copy()
        self.trajectory: PathTrajectory | None
        if length < 1e-9:
            self.trajectory = None
            self.profile = TrapezoidalProfile.from_limits(0.0, 1.0, 1.0, 1.0)
            self.length = 0.0
        else:
            angle = float(np.linalg.norm(self.rotvec))
            if angle > 0.0:  # the turn's rates are the move's times angle / length
                v_max = min(v_max, TURN_VELOCITY_RAD_S * length / angle)
                a_max = min(a_max, TURN_ACCELERATION_RAD_S2 * length / angle)
            self.profile = TrapezoidalProfile.from_limits(0.0, length, v_max, a_max)
            self.trajectory = PathTrajectory(RectilinearPath(start, end), self.profile, t_start)
            self.length = length
        self.t_end = t_start + self.profile.t_f
        self._shift_start = np.zeros(3)
        self._shift_delta = np.zeros(3)  # end shift minus start shift
        self._shifted = False

    def start_at(self, t_start: float, start_shift: FloatArray | None = None,
                 end_shift: FloatArray | None = None) -> None:
        """Start the (planned) move at ``t_start`` [s]: a transition of the state machine
        on the 1 kHz path, with nothing planned or allocated.

        ``start_shift`` and ``end_shift`` [m] (base frame; None: zero) move the planned start
        and end points: the move then goes straight from ``start + start_shift`` to
        ``end + end_shift`` under the planned profile, its speed and acceleration scaled by the
        ratio of the lengths (a few per cent for ends moved by millimetres on a move of
        centimetres); the orientation is the planned one.

        Raises:
            QpwipeValueError: ``t_start`` is not finite (the move is left as it was).
        """
        t_start = finite_float("t_start", t_start)  # checked before anything moves
        self.t_start = t_start
        self.t_end = t_start + self.profile.t_f
        if self.trajectory is not None:
            self.trajectory.start_at(t_start)
        self._shifted = start_shift is not None or end_shift is not None
        if self._shifted:
            _shift_ends(start_shift, end_shift, self._shift_start, self._shift_delta)

    @property
    def end_point(self) -> FloatArray:
        """Where the move ends as last started [m] (the planned :attr:`point`, moved by its
        end shift; a new array)."""
        return self.point + self._shift_start + self._shift_delta if self._shifted \
            else self.point.copy()

    def sample(self, t: float, p: FloatArray, v: FloatArray, a: FloatArray, R: FloatArray,
               w: FloatArray, dw: FloatArray) -> None:
        """The pose reference at time ``t`` [s] into ``p, v, a, R, w, dw`` (base frame)."""
        if self.trajectory is None:
            np.copyto(p, self.point)
            v[:] = 0.0
            a[:] = 0.0
        else:
            self.trajectory.sample_into(t, p, v, a)
        s, ds, dds = self.profile.sample_scalar(t - self.t_start)
        total = self.length if self.length > 0.0 else self.profile.q_f
        frac, dfrac, ddfrac = s / total, ds / total, dds / total
        # compiled: pinocchio's exp3 took 190 µs here when it had not run for seconds
        rotation_slerp_into(self.R_start, self.rotvec, frac, R)
        np.multiply(self.axis_base, dfrac, out=w)
        np.multiply(self.axis_base, ddfrac, out=dw)
        if self._shifted:
            _moved_ends_into(self._shift_start, self._shift_delta, frac, dfrac, ddfrac, p, v, a)


def _shift_ends(start_shift: FloatArray | None, end_shift: FloatArray | None,
                shift_start: FloatArray, shift_delta: FloatArray) -> None:
    """``shift_start = start_shift`` and ``shift_delta = end_shift - start_shift`` (None is
    zero), in place."""
    if start_shift is None:
        shift_start[:] = 0.0
    else:
        np.copyto(shift_start, start_shift)
    if end_shift is None:
        np.negative(shift_start, out=shift_delta)
    else:
        np.subtract(end_shift, shift_start, out=shift_delta)


@compiled(void(R1, R1, F, F, F, F1, F1, F1))
def _moved_ends_into(
    shift_start: np.ndarray, shift_delta: np.ndarray, frac: float, dfrac: float,
    ddfrac: float, p: np.ndarray, v: np.ndarray, a: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """A straight move between moved ends: ``p += shift_start + frac shift_delta``,
    ``v += dfrac shift_delta``, ``a += ddfrac shift_delta`` (``frac`` the fraction of the
    move done, ``dfrac``, ``ddfrac`` its rates [1/s, 1/s^2])."""
    if (shift_start.shape[0] != 3 or shift_delta.shape[0] != 3 or p.shape[0] != 3
            or v.shape[0] != 3 or a.shape[0] != 3):
        raise ValueError("_moved_ends_into needs arrays of shape (3,)")
    for i in range(3):
        d = shift_delta[i]
        p[i] += shift_start[i] + frac * d
        v[i] += dfrac * d
        a[i] += ddfrac * d


class Descent:
    """Down the board normal from ``hover_point`` [m], at most ``distance_m``, at
    ``speed_m_s``, holding ``rotation``, until the pressing force exceeds ``threshold_n`` [N].

    :meth:`step` returns :attr:`MOVING`, :attr:`CONTACT` (the force exceeded the threshold:
    the reference is left where the last cycle put it) or :attr:`MISSED` (the move ended
    without contact).
    """

    MOVING, CONTACT, MISSED = 0, 1, 2

    def __init__(self, reference: ReferenceArrays, hover_point: FloatArray,
                 normal: FloatArray, rotation: FloatArray, distance_m: float,
                 speed_m_s: float, threshold_n: float) -> None:
        self.reference = reference
        self.hover_point = hover_point
        self.threshold_n = positive_float("threshold_n", threshold_n)
        self.segment = PoseSegment(hover_point, hover_point - distance_m * normal, rotation,
                                   rotation, speed_m_s, NORMAL_ACCELERATION_M_S2, 0.0)

    def start_at(self, t: float, shift: FloatArray | None = None) -> None:
        """Start descending at ``t`` [s], from the planned hover point moved by ``shift`` [m]
        (base frame; None: as planned)."""
        self.segment.start_at(t, shift, shift)

    def step(self, t: float, measured_n: float) -> int:
        """One cycle at ``t`` [s] with the measured pressing force ``measured_n`` [N]."""
        if measured_n > self.threshold_n:
            return self.CONTACT
        segment = self.segment
        segment.sample(t, *self.reference)
        if t >= segment.t_end:
            return self.MISSED
        return self.MOVING


@runtime_checkable
class ForceProfile(Protocol):
    """The pressing force of a stroke, from contact to the end of the path: any function of
    ``(t_s, s_m, contact_force_n)``."""

    def __call__(self, t_s: float, s_m: float, contact_force_n: float) -> float:
        """The desired pressing force [N] ``t_s`` seconds after contact, with the reference at
        arc length ``s_m`` [m] along the path (its time law's start value until the path
        starts), ``contact_force_n`` [N] being the force measured when contact was declared.
        Called once per cycle: plain float math."""
        ...


class ContactRamp:
    """The seed's force profile: a smooth (cubic) ramp from the contact force to ``force_n``
    [N] over ``ramp_s`` [s], then constant, whatever the path's progress. Add to it, or wrap
    it, for a force that varies along the path after the ramp.
    """

    def __init__(self, force_n: float, ramp_s: float) -> None:
        self.force_n = positive_float("force_n", force_n)
        self.ramp_s = positive_float("ramp_s", ramp_s)

    def __call__(self, t_s: float, s_m: float, contact_force_n: float) -> float:
        ramp = min(max(t_s / self.ramp_s, 0.0), 1.0)
        smooth = ramp * ramp * (3.0 - 2.0 * ramp)
        return contact_force_n + smooth * (self.force_n - contact_force_n)

    def __repr__(self) -> str:
        return f"ContactRamp(force_n={self.force_n!r}, ramp_s={self.ramp_s!r})"


def lap_time_law(path: ArcLengthPath, laps: int, lap_duration_s: float) -> TrapezoidalProfile:
    """The seed's time law along ``path``: one trapezoid over ``laps`` times its length [m] in
    ``laps * lap_duration_s`` [s].

    Raises:
        QpwipeValueError: ``laps`` other than 1 on a path that is not periodic.
    """
    if not path.periodic and laps != 1:
        raise QpwipeValueError(
            f"laps = {laps}: a path that is not periodic is followed once (laps = 1), or give "
            "a time law"
        )
    return TrapezoidalProfile(0.0, path.length * laps, laps * lap_duration_s)


class ContactWatch:
    """Counts the cycles with the pressing force below ``threshold_n`` [N] while the contact
    should hold, and the separate losses; the first :data:`MAX_LOSS_EVENTS` losses (and their
    ends) go to ``events``.

    Attributes:
        lost_cycles: Cycles with the contact lost.
        losses: Separate losses.
    """

    def __init__(self, threshold_n: float, events: list[tuple[float, str]]) -> None:
        self.threshold_n = threshold_n
        self.events = events
        self.lost_cycles = 0
        self.losses = 0
        self._lost = False

    def update(self, t: float, measured_n: float, expected: bool) -> None:
        """One cycle at ``t`` [s] with the measured force ``measured_n`` [N]; ``expected``:
        the contact should hold on this cycle."""
        if expected and measured_n < self.threshold_n:
            self.lost_cycles += 1
            if not self._lost:
                self.losses += 1
                if self.losses <= MAX_LOSS_EVENTS:
                    self.events.append((t, f"contact lost ({measured_n:.2f} N)"))
                self._lost = True
        elif self._lost:
            if self.losses <= MAX_LOSS_EVENTS:
                self.events.append((t, "contact regained"))
            self._lost = False


class Stroke:
    """``path`` (base frame) under ``time_law`` while pressing with ``force_profile``.

    Started at contact (:meth:`start_at`), the tool rests at the path's start point for
    ``settle_s`` [s] while the force settles, then follows the path; the contact counts as lost
    (``watch``) on the cycles after that with the force below its threshold. The orientation
    is ``rotation`` throughout.

    Attributes:
        trajectory: The path under its time law (started ``settle_s`` after contact).
        start_point, end_point: Where the path starts and ends [m].
        force_n: The desired force of the last cycle [N].
    """

    def __init__(self, sink: ReferenceSink, path: ArcLengthPath, time_law: TimeLaw,
                 force_profile: ForceProfile, rotation: FloatArray, settle_s: float,
                 watch: ContactWatch) -> None:
        if not isinstance(time_law, TimeLaw):
            raise QpwipeValueError(
                f"time_law must be a time law with q_i, q_f, t_f and sample(t), got {time_law!r}"
            )
        if not callable(force_profile):
            raise QpwipeValueError(
                "force_profile must be a function of (t_s, s_m, contact_force_n) giving the "
                f"force [N], got {force_profile!r}"
            )
        self.sink = sink
        self.reference = sink.reference
        self.path = path
        self.time_law = time_law
        self.force_profile = force_profile
        self.rotation = rotation
        self.settle_s = settle_s
        self.watch = watch
        self.trajectory = PathTrajectory(path, time_law, 0.0)
        self.start_point = path.position(time_law.q_i)
        self.end_point = self.trajectory.sample(self.trajectory.t_end)[0]
        self.force_n = 0.0
        # bound once: the 1 kHz path
        self._law_sample = getattr(time_law, "sample_scalar", time_law.sample)
        self._s_start = float(time_law.q_i)
        self._press = sink.press
        self._watch_update = watch.update
        self._p, self._v, self._a = self.reference.p, self.reference.v, self.reference.a
        self._contact_time = 0.0
        self._contact_force = 0.0

    def start_at(self, t: float, contact_force_n: float, contact_t: float | None = None
                 ) -> None:
        """Contact declared at ``t`` [s] with ``contact_force_n`` [N]: hold the path's start
        point and orientation at rest (the angular rates stay zero for the whole stroke).

        A stroke that continues another's contact (the next pass of a plan, reached sliding)
        passes ``contact_t`` [s], when that contact was declared: its force profile's clock
        runs on from there, so the force goes on where the previous stroke left it."""
        self._contact_time = t if contact_t is None else contact_t
        self._contact_force = contact_force_n
        self.trajectory.start_at(t + self.settle_s)
        self.reference.hold(self.start_point, self.rotation)

    def step(self, t: float, measured_n: float) -> bool:
        """One cycle at ``t`` [s] with the measured force ``measured_n`` [N]; True once the path
        has ended (on that cycle the reference is the end point)."""
        trajectory = self.trajectory
        t_start = trajectory.t_start
        moving = t >= t_start
        s = self._law_sample(t - t_start)[0] if moving else self._s_start
        force = self.force_profile(t - self._contact_time, s, self._contact_force)
        self.force_n = force
        self._press(force)
        if moving:
            trajectory.sample_into(t, self._p, self._v, self._a)
        self._watch_update(t, measured_n, moving)
        return t >= trajectory.t_end


class LiftOff:
    """The end of a stroke: the force from its last value down to ``release_threshold_n`` [N]
    linearly over ``unload_s`` [s], the tool held at ``hold_point`` [m]; then the contact
    released and the tool lifted ``distance_m`` along ``normal`` at ``speed_m_s``; free once
    lifted with the force below ``release_threshold_n``.

    :meth:`step` returns :attr:`UNLOADING`, :attr:`LIFTING` or :attr:`FREE`; the start of the
    lift goes to ``events``. :meth:`start_at` may hold elsewhere than planned (a contact found
    where the board is): the lift is then the planned one moved by the same displacement.

    Attributes:
        segment: The lift planned from ``hold_point``; ``segment.point`` is where it ends.
        force_n: The desired force of the last cycle [N] (0 once released).
    """

    UNLOADING, LIFTING, FREE = 0, 1, 2

    def __init__(self, sink: ReferenceSink, hold_point: FloatArray, normal: FloatArray,
                 rotation: FloatArray, distance_m: float, speed_m_s: float, unload_s: float,
                 release_threshold_n: float, events: list[tuple[float, str]]) -> None:
        self.sink = sink
        self.reference = sink.reference
        self.hold_point = hold_point
        self.rotation = rotation
        self.unload_s = unload_s
        self.release_threshold_n = release_threshold_n
        self.events = events
        self.segment = PoseSegment(hold_point, hold_point + distance_m * normal, rotation,
                                   rotation, speed_m_s, NORMAL_ACCELERATION_M_S2, 0.0)
        self.force_n = 0.0
        self._held = np.array(hold_point, dtype=np.float64)
        self._shift = np.zeros(3)
        self._shifted = False
        self._start = 0.0
        self._start_force = 0.0
        self._lifting = False

    @property
    def end_point(self) -> FloatArray:
        """Where the lift ends [m] (moved with the hold point given to :meth:`start_at`)."""
        return self.segment.point + self._shift

    def start_at(self, t: float, force_n: float, at: FloatArray | None = None) -> None:
        """Start unloading at ``t`` [s] from the force ``force_n`` [N], holding the tool at
        ``at`` [m] (None: the planned ``hold_point``). Nothing allocated."""
        self._start = t
        self._start_force = force_n
        self._lifting = False
        self._shifted = at is not None
        if at is None:
            self._shift[:] = 0.0
            np.copyto(self._held, self.hold_point)
        else:
            np.copyto(self._held, at)
            np.subtract(self._held, self.hold_point, out=self._shift)

    def step(self, t: float, measured_n: float) -> int:
        """One cycle at ``t`` [s] with the measured force ``measured_n`` [N]."""
        if t < self._start + self.unload_s:
            frac = (t - self._start) / self.unload_s
            start = self._start_force
            force = start + frac * (self.release_threshold_n - start)
            self.force_n = force
            self.sink.press(force)
            self.reference.hold(self._held, self.rotation)
            return self.UNLOADING
        segment = self.segment
        if not self._lifting:
            self.sink.release()
            self.force_n = 0.0
            self.events.append((t, "unloaded: lifting off"))
            segment.start_at(t)
            self._lifting = True
        ref = self.reference
        segment.sample(t, *ref)
        if self._shifted:
            np.add(ref.p, self._shift, out=ref.p)
        if t >= segment.t_end and measured_n < self.release_threshold_n:
            return self.FREE
        return self.LIFTING


class ContactPass(NamedTuple):
    """One pass over the board, planned: descend to contact at the stroke's start, the stroke,
    the lift-off at its end."""

    descent: Descent
    stroke: Stroke
    lift_off: LiftOff
