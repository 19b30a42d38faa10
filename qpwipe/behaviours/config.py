"""The wiping task's settings: every threshold, speed, path size, lap count and force
(the ``[task]`` table of a scenario)."""

from __future__ import annotations

from dataclasses import dataclass

from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.errors import QpwipeValueError

__all__ = ["WipingConfig"]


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

    def __post_init__(self) -> None:
        finite_vector("circle_center", self.circle_center, 3)
        for name in (
            "radius_m", "lap_duration_s", "hover_height_m", "approach_velocity_m_s",
            "approach_acceleration_m_s2", "descend_speed_m_s", "descend_depth_m",
            "contact_threshold_n", "wipe_force_n", "force_ramp_s", "retract_distance_m",
            "retract_speed_m_s",
        ):
            positive_float(name, getattr(self, name))
        for name in ("contact_lost_threshold_n", "release_threshold_n", "done_hold_s"):
            nonnegative_float(name, getattr(self, name))
        if not isinstance(self.laps, int) or isinstance(self.laps, bool) or self.laps < 1:
            raise QpwipeValueError(f"laps must be an integer >= 1, got {self.laps!r}")
        if self.contact_lost_threshold_n >= self.wipe_force_n:
            raise QpwipeValueError(
                f"contact_lost_threshold_n ({self.contact_lost_threshold_n} N) must be below "
                f"wipe_force_n ({self.wipe_force_n} N)"
            )

    @property
    def wipe_duration_s(self) -> float:
        """Duration of the default time law over the path [s]."""
        return self.laps * self.lap_duration_s
