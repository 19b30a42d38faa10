"""The wiping task's settings: every threshold, speed, path size, lap count, force and the
coverage pattern (the ``[task]`` table of a scenario)."""

from __future__ import annotations

from dataclasses import dataclass

from qpwipe._validation import finite_float, finite_vector, nonnegative_float, positive_float
from qpwipe.errors import QpwipeValueError

__all__ = ["MAX_PROBE_POINTS", "PATTERNS", "WipingConfig"]

MAX_PROBE_POINTS = 8
"""The most touches :attr:`WipingConfig.probe_points` allows (each costs a descent at
``probe_speed_m_s``, a lift and a move: the three of the default circle take 8.7 s)."""

PATTERNS = ("circle", "raster", "spiral")
"""The wiping patterns: the seed's circle, and the coverage plans over the ink
(:func:`qpwipe.behaviours.coverage.plan_wipe`)."""


@dataclass(frozen=True, slots=True)
class WipingConfig:
    """Every threshold, speed, radius, lap count and force of the task.

    Attributes:
        circle_center: Centre of the wiping circle [m], base frame (projected on the board);
            the circle is the path when the behaviour is given none.
        radius_m: Circle radius rho [m] (the seed's 0.1 m).
        laps: Number of laps of the path under one trapezoidal profile (a path that is not
            periodic takes 1).
        lap_duration_s: Time per lap [s]; the profile lasts ``laps * lap_duration_s`` (both
            unused with a time law given to the behaviour).
        hover_height_m: Height above the touch point where the approach ends [m].
        approach_velocity_m_s, approach_acceleration_m_s2: limits of the approach and return
            trapezoids [m/s, m/s^2].
        descend_speed_m_s: Speed toward the board along the normal [m/s].
        descend_depth_m: How far past the surface the descent may go before it is a fault [m].
        contact_threshold_n: Pressing force that declares contact [N] (the seed's 5 N).
        wipe_force_n: Desired pressing force while wiping [N] (of the default force profile,
            :class:`~qpwipe.behaviours.phases.ContactRamp`).
        force_ramp_s: Duration of the force ramps at contact and before retracting [s]; the
            path starts this long after contact.
        contact_lost_threshold_n: Below this force during WIPE the contact counts as lost [N].
        retract_distance_m, retract_speed_m_s: lift along the normal [m, m/s].
        release_threshold_n: The tool counts as free below this force [N].
        done_hold_s: Time held at home before the task reports completion [s].
        probe_points: Touches of the board before the stroke, to find its plane where the
            board told to the behaviour is only roughly where it is (0: trust the told board,
            no probes; else at least 3). :mod:`qpwipe.behaviours.probing` says how they are
            placed and why.
        probe_speed_m_s: Speed of a probe's descent toward the board [m/s]. 0.015: with a
            force reading stuck at 0 N, the missing-force guard ends a probe with the pad
            pressing 12.0 N in MuJoCo, under 1.5 times the default wipe force (17.2 N at
            0.03 m/s, ``tests/test_guards.py``).
        probe_clearance_m: Height [m] kept above the highest the board can be between two
            probes (and above the estimated plane at the stroke's start), on top of the tilt
            allowance.
        probe_max_tilt_rad: The largest tilt [rad] of the real board from the told one the
            probing is planned for: the moves between probes rise with it, and an estimate
            tilted more is a fault.
        pattern: ``"circle"`` (the seed's: ``circle_center``, ``radius_m``, ``laps``,
            ``lap_duration_s``), or ``"raster"`` / ``"spiral"``: a coverage plan over the ink
            (:func:`qpwipe.behaviours.coverage.plan_wipe`, handed to the behaviour as
            ``plan=``).
        overlap: Fraction of the pad's diameter by which neighbouring raster lines (spiral
            turns) overlap, in [0, 1).
        coverage_speed_m_s, coverage_acceleration_m_s2: Cartesian limits of a coverage plan's
            motion in contact [m/s, m/s^2]: the speed along the path, and the norm of the
            acceleration, tangential and centripetal together (the U-turns slow to
            ``sqrt(a r_turn)``).
        guard_tracking_error_m: The tool farther than this from its position reference is a
            fault [m] (:class:`~qpwipe.behaviours.guards.TrackingGuard`; not with the
            impedance baseline, which lags its equilibrium by design). 20 mm: about 170 times
            the QP's largest error while wiping in the default run (``tracking_max_mm``
            0.12 mm, ``qpwipe wipe``) and 7 times the 3 mm wiping target, so only a blocked
            or pushed arm, or a reference it cannot follow, reaches it; and under the pad's
            25 mm radius, so the pad never wipes a whole pad width off its path.
        guard_missing_force_depth_m: The position reference more than this past the told
            board *and* past the tool, with less than ``contact_threshold_n`` measured, is a
            fault [m] (:class:`~qpwipe.behaviours.guards.MissingForceGuard`: a broken force
            reading; not with the impedance baseline). How far the tool lags its reference
            sets how hard the QP pushes, more than the board's stiffness does: held back by
            0.5 mm in the 1 cm/s descent, the tool presses 13.6 N with the default gains
            (``tests/test_guards.py``, MuJoCo), so the guard faults when the reading misses
            about 9 N of that against the 5 N threshold: a reading stuck at 0 N ends the
            descent below 1.5 times the wipe force. The default run reaches 0.07 mm before
            its contact is declared, the estimated sensor mode 0.09 mm (both in
            ``tests/test_guards.py``).
        guard_velocity_margin: A joint faster than ``1 - guard_velocity_margin`` times its
            velocity limit is a fault [-] (:class:`~qpwipe.behaviours.guards.VelocityGuard`).
            0.03: above the QP's own bound (``velocity_margin`` 0.05 of the controller) and
            at least four cycles at the joint acceleration limits below the limit (Panda, FR3).
    """

    circle_center: tuple[float, float, float] = (0.5, 0.0, 0.02)
    radius_m: float = 0.1
    laps: int = 2
    lap_duration_s: float = 5.0
    hover_height_m: float = 0.03
    approach_velocity_m_s: float = 0.2
    approach_acceleration_m_s2: float = 0.5
    descend_speed_m_s: float = 0.01
    descend_depth_m: float = 0.03
    contact_threshold_n: float = 5.0
    wipe_force_n: float = 10.0
    force_ramp_s: float = 0.5
    contact_lost_threshold_n: float = 1.0
    retract_distance_m: float = 0.05
    retract_speed_m_s: float = 0.05
    release_threshold_n: float = 1.0
    done_hold_s: float = 0.5
    probe_points: int = 3
    probe_speed_m_s: float = 0.015
    probe_clearance_m: float = 0.005
    probe_max_tilt_rad: float = 0.1396  # 8 deg: 5 deg about both x and y is 7.1 deg
    pattern: str = "circle"
    overlap: float = 0.2
    coverage_speed_m_s: float = 0.15
    coverage_acceleration_m_s2: float = 0.5
    guard_tracking_error_m: float = 0.02
    guard_missing_force_depth_m: float = 0.0005
    guard_velocity_margin: float = 0.03

    def __post_init__(self) -> None:
        finite_vector("circle_center", self.circle_center, 3)
        for name in (
            "radius_m", "lap_duration_s", "hover_height_m", "approach_velocity_m_s",
            "approach_acceleration_m_s2", "descend_speed_m_s", "descend_depth_m",
            "contact_threshold_n", "wipe_force_n", "force_ramp_s", "retract_distance_m",
            "retract_speed_m_s", "probe_speed_m_s", "probe_clearance_m",
            "coverage_speed_m_s", "coverage_acceleration_m_s2",
            "guard_tracking_error_m", "guard_missing_force_depth_m",
        ):
            positive_float(name, getattr(self, name))
        for name in ("contact_lost_threshold_n", "release_threshold_n", "done_hold_s"):
            nonnegative_float(name, getattr(self, name))
        if not 0.0 <= finite_float("guard_velocity_margin", self.guard_velocity_margin) < 1.0:
            raise QpwipeValueError(
                f"guard_velocity_margin must be in [0, 1), got {self.guard_velocity_margin!r}"
            )
        if not isinstance(self.laps, int) or isinstance(self.laps, bool) or self.laps < 1:
            raise QpwipeValueError(f"laps must be an integer >= 1, got {self.laps!r}")
        if (not isinstance(self.probe_points, int) or isinstance(self.probe_points, bool)
                or self.probe_points not in (0, *range(3, MAX_PROBE_POINTS + 1))):
            raise QpwipeValueError(
                f"probe_points must be 0 (trust the told board) or an integer in [3, "
                f"{MAX_PROBE_POINTS}], got {self.probe_points!r}"
            )
        tilt = finite_float("probe_max_tilt_rad", self.probe_max_tilt_rad)
        if not 0.0 < tilt < 0.5:
            raise QpwipeValueError(
                f"probe_max_tilt_rad must be in (0, 0.5) rad, got {self.probe_max_tilt_rad!r}"
            )
        if self.pattern not in PATTERNS:
            raise QpwipeValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")
        overlap = finite_float("overlap", self.overlap)
        if not 0.0 <= overlap < 1.0:
            raise QpwipeValueError(f"overlap must be in [0, 1), got {self.overlap!r}")
        if self.contact_lost_threshold_n >= self.wipe_force_n:
            raise QpwipeValueError(
                f"contact_lost_threshold_n ({self.contact_lost_threshold_n} N) must be below "
                f"wipe_force_n ({self.wipe_force_n} N)"
            )

    @property
    def wipe_duration_s(self) -> float:
        """Duration of the default time law over the path [s]."""
        return self.laps * self.lap_duration_s
