"""The time laws Ruckig computes: :class:`RuckigProfile`, a jerk-limited alternative to the seed's
trapezoid, and :func:`cross_check_with_ruckig`, which compares a
:class:`~qpwipe.motion.profiles.TrapezoidalProfile` with Ruckig's time-optimal second-order
profile under the same limits (an independent check of the trapezoid's formulas).

Both call Ruckig once, offline (one degree of freedom, no cycle time); nothing here runs on the
1 kHz path. The formulas are written out in ``docs/trajectories.md``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import ruckig
from numpy.typing import NDArray

from qpwipe._validation import finite_float, positive_float
from qpwipe.errors import QpwipeError, QpwipeValueError
from qpwipe.motion.profiles import SampledProfile, TrapezoidalProfile
from qpwipe.robot.limits import JointLimits

__all__ = ["RuckigCrossCheck", "RuckigProfile", "cross_check_with_ruckig"]

FloatArray = NDArray[np.float64]


def _positive_limit(name: str, value: Any, allow_inf: bool = False) -> float:
    """A limit that must be > 0 and finite (or +inf when ``allow_inf``)."""
    if allow_inf:
        try:
            as_float = float(value)
        except (TypeError, ValueError):
            raise QpwipeValueError(f"{name} must be a real number, got {value!r}") from None
        if as_float == math.inf:
            return as_float
        if math.isnan(as_float) or as_float == -math.inf:
            raise QpwipeValueError(f"{name} must be > 0 (finite, or +inf), got {value!r}")
    return positive_float(name, value)


def _compute_ruckig(
    q_i: float,
    q_f: float,
    v_max: float,
    a_max: float,
    j_max: float,
    minimum_duration: float | None = None,
) -> ruckig.Trajectory:
    """Compute a 1-DoF rest-to-rest Ruckig trajectory offline (no cycle time).

    ``j_max = inf`` selects Ruckig's second-order (jerk-unlimited, trapezoidal) profile.
    """
    inp = ruckig.InputParameter(1)
    inp.current_position = [q_i]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [q_f]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [v_max]
    inp.max_acceleration = [a_max]
    inp.max_jerk = [j_max]
    if minimum_duration is not None:
        inp.minimum_duration = minimum_duration
    trajectory = ruckig.Trajectory(1)
    try:
        result = ruckig.Ruckig(1).calculate(inp, trajectory)
    except Exception as exc:  # ruckig raises its own RuntimeError subclass on invalid input
        raise QpwipeError(f"Ruckig failed to compute the profile: {exc}") from exc
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise QpwipeError(f"Ruckig failed to compute the profile: {result}")
    return trajectory


# --------------------------------------------------------------------------------------------
# Jerk-limited alternative
# --------------------------------------------------------------------------------------------


class RuckigProfile(SampledProfile):
    """A rest-to-rest time-optimal jerk-limited profile from ``q_i`` to ``q_f``, by Ruckig.

    Computed once, offline (``Ruckig(1)`` without a cycle time). ``|dq| <= v_max``,
    ``|ddq| <= a_max`` and ``|dddq| <= j_max``; ``j_max = math.inf`` selects Ruckig's
    second-order profile (a trapezoid). With ``minimum_duration`` the profile takes at least
    that long (Ruckig slows it down to end exactly then when it could be faster).

    Same interface as :class:`TrapezoidalProfile`: ``sample/position/velocity/acceleration``
    for floats and arrays, holding ``q_i`` before 0 and ``q_f`` (at rest) from ``t_f`` on.
    Scalar times use Ruckig's ``Trajectory.at_time``; arrays evaluate the same piecewise
    polynomials (Ruckig's phase table) with numpy.

    Args:
        q_i, q_f: Start and goal [rad or m].
        v_max: Velocity limit [rad/s or m/s], > 0.
        a_max: Acceleration limit [rad/s² or m/s²], > 0.
        j_max: Jerk limit [rad/s³ or m/s³], > 0 (``math.inf`` allowed, see above).
        minimum_duration: Optional lower bound on ``t_f`` [s], >= 0.

    Attributes:
        q_i, q_f, v_max, a_max, j_max, minimum_duration: As given.
        t_f: Ruckig's duration [s] (0 when ``q_i == q_f`` and no minimum duration).
        trajectory: The underlying ``ruckig.Trajectory``.
    """

    __slots__ = (
        "_a",
        "_j",
        "_p",
        "_t_sum",
        "_v",
        "a_max",
        "j_max",
        "minimum_duration",
        "q_f",
        "q_i",
        "t_f",
        "trajectory",
        "v_max",
    )

    q_i: float
    q_f: float
    t_f: float
    v_max: float
    a_max: float
    j_max: float
    minimum_duration: float | None
    trajectory: ruckig.Trajectory

    def __init__(
        self,
        q_i: float,
        q_f: float,
        v_max: float,
        a_max: float,
        j_max: float,
        minimum_duration: float | None = None,
    ) -> None:
        self.q_i = finite_float("q_i", q_i)
        self.q_f = finite_float("q_f", q_f)
        self.v_max = _positive_limit("v_max", v_max)
        self.a_max = _positive_limit("a_max", a_max)
        self.j_max = _positive_limit("j_max", j_max, allow_inf=True)
        if minimum_duration is None:
            self.minimum_duration = None
        else:
            self.minimum_duration = finite_float("minimum_duration", minimum_duration)
            if self.minimum_duration < 0.0:
                raise QpwipeValueError(
                    f"minimum_duration must be >= 0 [s], got {minimum_duration!r}"
                )
        self.trajectory = _compute_ruckig(
            self.q_i, self.q_f, self.v_max, self.a_max, self.j_max, self.minimum_duration
        )
        self.t_f = float(self.trajectory.duration)
        profile = self.trajectory.profiles[0][0]
        if profile.brake.duration != 0.0:  # cannot happen from rest; keep the table honest
            raise QpwipeError("RuckigProfile: unexpected brake phase in a rest-to-rest profile")
        # Ruckig's phase table: 7 phases of constant jerk, states at the 8 phase boundaries.
        self._t_sum = np.array(list(itertools.accumulate(profile.t)), dtype=np.float64)
        self._j = np.array([*profile.j, 0.0], dtype=np.float64)
        self._a = np.array(profile.a, dtype=np.float64)
        self._v = np.array(profile.v, dtype=np.float64)
        self._p = np.array(profile.p, dtype=np.float64)

    @classmethod
    def franka_joint(
        cls,
        q_i: float,
        q_f: float,
        joint: int,
        limits: JointLimits,
        scale: float = 1.0,
        minimum_duration: float | None = None,
    ) -> RuckigProfile:
        """A jerk-limited profile for one Franka joint under its robot's published limits.

        Uses ``scale * dq_max``, ``scale * ddq_max`` and ``scale * jerk_max`` of ``limits`` for
        the joint (Panda: for example J1 2.175 rad/s, 15 rad/s², 7500 rad/s³).

        Args:
            q_i, q_f: Start and goal joint angle [rad], inside ``[q_min, q_max]`` of the joint.
            joint: 0-based joint index (0 is J1, 6 is J7).
            limits: The robot's joint limits (``RobotModel.limits``: ``FR3_LIMITS`` or
                ``PANDA_LIMITS``); no default, so a trajectory cannot silently take another
                robot's.
            scale: Fraction of the limits to use, ``0 < scale <= 1``.
            minimum_duration: Optional lower bound on the duration [s].
        """
        if isinstance(joint, bool) or not isinstance(joint, int | np.integer):
            raise QpwipeValueError(f"joint must be an integer index 0..6, got {joint!r}")
        if not 0 <= int(joint) < 7:
            raise QpwipeValueError(f"joint must be in 0..6 (0 is J1), got {joint!r}")
        if not isinstance(limits, JointLimits):
            raise QpwipeValueError(f"limits must be a JointLimits, got {limits!r}")
        scale = positive_float("scale", scale)
        if scale > 1.0:
            raise QpwipeValueError(f"scale must satisfy 0 < scale <= 1, got {scale!r}")
        j = int(joint)
        q_min, q_max = float(limits.q_min[j]), float(limits.q_max[j])
        for name, value in (("q_i", q_i), ("q_f", q_f)):
            angle = finite_float(name, value)
            if not q_min <= angle <= q_max:
                raise QpwipeValueError(
                    f"{name} must lie within joint J{j + 1}'s range [{q_min}, {q_max}] rad "
                    f"({limits.name}), got {value!r}"
                )
        return cls(
            q_i,
            q_f,
            v_max=scale * float(limits.dq_max[j]),
            a_max=scale * float(limits.ddq_max[j]),
            j_max=scale * float(limits.jerk_max[j]),
            minimum_duration=minimum_duration,
        )

    def sample_scalar(self, t: float) -> tuple[float, float, float]:
        """``(q, dq/dt, d2q/dt2)`` at the scalar time ``t`` [s] via Ruckig's ``at_time``."""
        if t < 0.0:
            return self.q_i, 0.0, 0.0
        if t >= self.t_f:
            return self.q_f, 0.0, 0.0
        p, v, a = self.trajectory.at_time(t)
        return p[0], v[0], a[0]

    def _sample_array(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tau = np.clip(t, 0.0, self.t_f)
        index = np.searchsorted(self._t_sum, tau, side="right")  # like Ruckig's upper_bound
        start = np.where(index > 0, self._t_sum[np.maximum(index - 1, 0)], 0.0)
        dt = tau - start
        j, a, v, p = self._j[index], self._a[index], self._v[index], self._p[index]
        q = p + dt * (v + dt * (0.5 * a + dt * j / 6.0))
        dq = v + dt * (a + 0.5 * dt * j)
        ddq = a + dt * j
        before = t < 0.0
        after = t >= self.t_f
        outside = before | after
        q = np.where(before, self.q_i, np.where(after, self.q_f, q))
        dq = np.where(outside, 0.0, dq)
        ddq = np.where(outside, 0.0, ddq)
        return q, dq, ddq

    def __repr__(self) -> str:
        return (
            f"RuckigProfile(q_i={self.q_i!r}, q_f={self.q_f!r}, v_max={self.v_max!r}, "
            f"a_max={self.a_max!r}, j_max={self.j_max!r}, "
            f"minimum_duration={self.minimum_duration!r}; t_f={self.t_f!r})"
        )


# --------------------------------------------------------------------------------------------
# Ruckig cross-check of the trapezoid
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RuckigCrossCheck:
    """Result of :func:`cross_check_with_ruckig`.

    Attributes:
        ruckig_duration_s: Duration of Ruckig's time-optimal second-order profile [s].
        profile_duration_s: The trapezoid's ``t_f`` [s].
        duration_difference_s: ``ruckig_duration_s - profile_duration_s`` [s].
        max_position_difference: Largest ``|q_trapezoid - q_ruckig|`` over the samples
            [rad or m, the profile's unit].
        samples: Number of sample times (``0, dt, 2 dt, ...`` up to the longer duration, plus
            that end time).
        sample_period_s: ``dt`` [s].
    """

    ruckig_duration_s: float
    profile_duration_s: float
    duration_difference_s: float
    max_position_difference: float
    samples: int
    sample_period_s: float


def cross_check_with_ruckig(
    profile: TrapezoidalProfile, sample_period: float = 1e-3
) -> RuckigCrossCheck:
    """Compare a trapezoid with Ruckig's second-order profile under the trapezoid's own limits.

    Ruckig (1 DoF, offline) gets the same start and goal at rest, ``max_velocity = |v_c|``,
    ``max_acceleration = |a_c|`` and ``max_jerk = inf`` (its second-order, jerk-unlimited
    mode). Its time-optimal profile under these limits accelerates at ``|a_c|`` to ``|v_c|``,
    cruises and brakes symmetrically: the seed's trapezoid. Both are sampled every
    ``sample_period`` [s] with Ruckig's ``at_time``; beyond its end each profile holds its goal.

    For ``q_i == q_f`` Ruckig is not called (zero limits are invalid input for it); its
    duration is reported as 0 and the position difference as 0.

    Args:
        profile: The trapezoid to check.
        sample_period: Sample spacing [s], > 0 (1 ms, the Franka control period, by default).
    """
    if not isinstance(profile, TrapezoidalProfile):
        raise QpwipeValueError(f"profile must be a TrapezoidalProfile, got {profile!r}")
    dt = positive_float("sample_period", sample_period)
    t_f = profile.t_f
    if profile.q_f == profile.q_i:
        times = _sample_times(t_f, dt)
        return RuckigCrossCheck(
            ruckig_duration_s=0.0,
            profile_duration_s=t_f,
            duration_difference_s=-t_f,
            max_position_difference=0.0,
            samples=len(times),
            sample_period_s=dt,
        )
    trajectory = _compute_ruckig(
        profile.q_i,
        profile.q_f,
        abs(profile.cruise_velocity),
        abs(profile.cruise_acceleration),
        math.inf,
    )
    duration = float(trajectory.duration)
    times = _sample_times(max(t_f, duration), dt)
    q_trapezoid = profile.position(times)
    q_ruckig = np.empty_like(times)
    for k, t in enumerate(times.tolist()):
        q_ruckig[k] = profile.q_f if t >= duration else trajectory.at_time(t)[0][0]
    return RuckigCrossCheck(
        ruckig_duration_s=duration,
        profile_duration_s=t_f,
        duration_difference_s=duration - t_f,
        max_position_difference=float(np.max(np.abs(q_trapezoid - q_ruckig))),
        samples=len(times),
        sample_period_s=dt,
    )


def _sample_times(end: float, dt: float) -> FloatArray:
    """``0, dt, 2 dt, ...`` up to ``end``, plus ``end`` itself when it is off the grid."""
    count = math.floor(end / dt + 1e-9) + 1
    times = np.arange(count, dtype=np.float64) * dt
    if end - times[-1] > 1e-12:
        times = np.append(times, end)
    return times
