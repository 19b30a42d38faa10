"""The controller's configuration: every gain, weight and margin, and the one place their
defaults are set.

The tasks, limits and the friction feedforward take their constructors' defaults from
:data:`DEFAULTS`, and each gain has the same name here, on its task and in a scenario file's
``[controller]`` section.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from qpwipe._validation import nonnegative_float, positive_float
from qpwipe.control.solver import SolverSettings
from qpwipe.errors import QpwipeValueError


@dataclass(slots=True)
class ControllerConfig:
    """Gains, weights and limits of the QP controller (every field has a unit).

    Attributes:
        dt: Control period [s].
        tracking_weight, force_weight, posture_weight, regularization_weight: task weights.
        kp_pos [1/s^2], kd_pos [1/s], kp_rot [1/s^2], kd_rot [1/s], ki_pos [1/s^3]:
            tracking gains (desired-acceleration PD(I) on the tool).
        position_integral_limit_m_s2 [m/s^2]: bound on each component of the tracking
            integral term (anti-windup).
        kp_force [-], ki_force [1/s], force_integral_limit_n [N], max_force_n [N]:
            force PI; ``max_force_n`` bounds the commanded normal force.
        kd_normal [1/s], normal_weight: damping of the normal motion while in contact, and
            the weight of that row (its own: a force weight of 0 leaves it in place).
        admittance_m_s_per_n [m/(s N)]: normal velocity asked per newton of force error (0 =
            pure explicit force control).
        kp_posture [1/s^2], kd_posture [1/s]: posture task gains.
        friction_compensation [-]: fraction of the measured sliding friction fed forward while
            in contact (1 = full compensation, 0 = none); see
            :mod:`qpwipe.control.friction`.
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
    position_integral_limit_m_s2: float = 2.0
    kp_force: float = 0.2
    ki_force: float = 30.0
    force_integral_limit_n: float = 20.0
    max_force_n: float = 60.0
    kd_normal: float = 20.0
    admittance_m_s_per_n: float = 0.0
    normal_weight: float = 1.0
    kp_posture: float = 25.0
    kd_posture: float = 10.0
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
            "kp_pos", "kd_pos", "kp_rot", "kd_rot", "ki_pos", "position_integral_limit_m_s2",
            "kp_force", "ki_force", "force_integral_limit_n", "kd_normal", "normal_weight",
            "kp_posture", "kd_posture", "wrench_filter_hz", "safe_damping",
            "state_limit_tolerance_rad", "friction_max_coefficient", "sliding_speed_m_s",
            "admittance_m_s_per_n",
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


DEFAULTS = ControllerConfig()
"""The default configuration: the defaults of every task, limit and feedforward."""
