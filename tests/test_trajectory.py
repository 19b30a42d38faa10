"""Tests of qpwipe.motion (profiles, paths, trajectory, ruckig_profiles): the seed's time law and
paths, the chain rule, and Ruckig."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpwipe.errors import QpwipeValueError
from qpwipe.motion import (
    ArcLengthPath,
    CircularPath,
    PathTrajectory,
    RectilinearPath,
    RuckigCrossCheck,
    RuckigProfile,
    TimeLaw,
    TrapezoidalProfile,
    cross_check_with_ruckig,
)
from qpwipe.robot.limits import FR3_LIMITS, PANDA_LIMITS

PROPERTY_SETTINGS = settings(max_examples=60, deadline=None)


# --------------------------------------------------------------------------------------------
# Strategies and helpers
# --------------------------------------------------------------------------------------------


@st.composite
def valid_profiles(draw: Any, min_ratio: float = 1.01) -> TrapezoidalProfile:
    """A valid trapezoid: |v_c| = ratio |Δ|/t_f with ratio in [min_ratio, 2] (2 = triangular)."""
    q_i = draw(st.floats(-10.0, 10.0))
    distance = draw(st.floats(1e-3, 10.0))
    sign = draw(st.sampled_from([-1.0, 1.0]))
    q_f = q_i + sign * distance
    t_f = draw(st.floats(0.01, 50.0))
    delta = q_f - q_i  # the rounded difference the constructor sees
    triangular = draw(st.booleans())
    ratio = 2.0 if triangular else draw(st.floats(min_ratio, 2.0))
    v_c = math.copysign(ratio * abs(delta) / t_f, delta)
    if abs(v_c) > 2.0 * abs(delta) / t_f:  # rounding of ratio * |Δ| / t_f at the upper end
        v_c = math.copysign(2.0 * abs(delta) / t_f, delta)
    return TrapezoidalProfile(q_i, q_f, t_f, v_c)


def random_profile(rng: np.random.Generator) -> TrapezoidalProfile:
    """Seeded-random counterpart of :func:`valid_profiles`, including the default v_c."""
    q_i = rng.uniform(-5.0, 5.0)
    q_f = q_i + rng.choice([-1.0, 1.0]) * rng.uniform(1e-3, 5.0)
    t_f = rng.uniform(0.05, 10.0)
    delta = q_f - q_i
    kind = rng.integers(3)
    if kind == 0:
        return TrapezoidalProfile(q_i, q_f, t_f)
    if kind == 1:
        return TrapezoidalProfile(q_i, q_f, t_f, 2.0 * delta / t_f)
    ratio = rng.uniform(1.001, 2.0)
    v_c = min(ratio * abs(delta) / t_f, 2.0 * abs(delta) / t_f)
    return TrapezoidalProfile(q_i, q_f, t_f, math.copysign(v_c, delta))


def central_difference(f: Any, x: float, h: float) -> np.ndarray:
    return (np.asarray(f(x + h)) - np.asarray(f(x - h))) / (2.0 * h)


SEED_CENTER = (0.5, 0.0, 0.02)
SEED_RADIUS = 0.1


# --------------------------------------------------------------------------------------------
# TrapezoidalProfile: the seed's formulas against hand arithmetic
# --------------------------------------------------------------------------------------------

# (q_i, q_f, t_f, v_c or None, expected v_c, t_c, a_c, [(t, q, dq, ddq), ...])
HAND_CASES = [
    # 0 -> 1 in 2 s, default v_c = 1.5 * 1/2 = 0.75; t_c = (0 - 1 + 1.5)/0.75 = 2/3; a_c = 9/8.
    (
        0.0,
        1.0,
        2.0,
        None,
        0.75,
        2.0 / 3.0,
        1.125,
        [
            (0.5, 0.140625, 0.5625, 1.125),  # 0.5 * 9/8 * 1/4
            (1.0, 0.5, 0.75, 0.0),  # 9/8 * 2/3 * (1 - 1/3)
            (1.5, 0.859375, 0.5625, -1.125),  # 1 - 0.5 * 9/8 * 1/4
        ],
    ),
    # Decreasing: 1 -> -2 in 3 s, default v_c = -1.5; t_c = (1 + 2 - 4.5)/(-1.5) = 1; a_c = -1.5.
    (
        1.0,
        -2.0,
        3.0,
        None,
        -1.5,
        1.0,
        -1.5,
        [
            (0.5, 0.8125, -0.75, -1.5),
            (2.0, -1.25, -1.5, 0.0),  # 1 - 1.5 * 1 * (2 - 0.5)
            (2.5, -1.8125, -0.75, 1.5),  # -2 + 0.5 * 1.5 * 0.25
        ],
    ),
    # Triangular (upper end): 0 -> 1 in 1 s with v_c = 2; t_c = 1/2; a_c = 4.
    (
        0.0,
        1.0,
        1.0,
        2.0,
        2.0,
        0.5,
        4.0,
        [(0.25, 0.125, 1.0, 4.0), (0.5, 0.5, 2.0, 4.0), (0.75, 0.875, 1.0, -4.0)],
    ),
    # Explicit v_c inside the interval: 2 -> 5 in 2 s, v_c = 2 (interval 1.5 < |v_c| <= 3);
    # t_c = (2 - 5 + 4)/2 = 0.5; a_c = 4.
    (
        2.0,
        5.0,
        2.0,
        2.0,
        2.0,
        0.5,
        4.0,
        [(0.25, 2.125, 1.0, 4.0), (1.0, 3.5, 2.0, 0.0), (1.75, 4.875, 1.0, -4.0)],
    ),
    # The seed's circle: q_i = 0, q_f = 2 pi rho (rho = 0.1) in 4 s: v_c = 0.075 pi,
    # t_c = 4 - 4/1.5 = 4/3, a_c = 0.075 pi * 3/4 = 0.05625 pi.
    (
        0.0,
        2.0 * math.pi * 0.1,
        4.0,
        None,
        0.075 * math.pi,
        4.0 / 3.0,
        0.05625 * math.pi,
        [
            (1.0, 0.028125 * math.pi, 0.05625 * math.pi, 0.05625 * math.pi),
            (2.0, 0.1 * math.pi, 0.075 * math.pi, 0.0),
            (
                3.5,
                0.2 * math.pi - 0.028125 * 0.25 * math.pi,
                0.05625 * 0.5 * math.pi,
                -0.05625 * math.pi,
            ),
        ],
    ),
]


@pytest.mark.parametrize(
    ("q_i", "q_f", "t_f", "v_c", "v_exp", "tc_exp", "ac_exp", "points"), HAND_CASES
)
def test_seed_formulas_against_hand_arithmetic(
    q_i: float,
    q_f: float,
    t_f: float,
    v_c: float | None,
    v_exp: float,
    tc_exp: float,
    ac_exp: float,
    points: list[tuple[float, float, float, float]],
) -> None:
    profile = TrapezoidalProfile(q_i, q_f, t_f, v_c)
    assert profile.q_i == q_i and profile.q_f == q_f and profile.t_f == t_f
    assert profile.cruise_velocity == pytest.approx(v_exp, rel=1e-14)
    assert profile.t_c == pytest.approx(tc_exp, rel=1e-14)
    assert profile.cruise_acceleration == pytest.approx(ac_exp, rel=1e-14)
    for t, q, dq, ddq in points:
        assert profile.position(t) == pytest.approx(q, rel=1e-13, abs=1e-15)
        assert profile.velocity(t) == pytest.approx(dq, rel=1e-13, abs=1e-15)
        assert profile.acceleration(t) == pytest.approx(ddq, rel=1e-13, abs=1e-15)
        assert profile.sample(t) == pytest.approx((q, dq, ddq), rel=1e-13, abs=1e-15)


def test_seed_circle_quarter_points_follow_the_symmetry() -> None:
    rho = SEED_RADIUS
    profile = TrapezoidalProfile(0.0, 2.0 * math.pi * rho, 8.0)
    # A trapezoid is point-symmetric about its midpoint: q(t) + q(t_f - t) = q_i + q_f.
    t = np.linspace(0.0, 8.0, 101)
    np.testing.assert_allclose(
        profile.position(t) + profile.position(8.0 - t), 2 * math.pi * rho, rtol=0, atol=1e-15
    )
    assert profile.position(4.0) == pytest.approx(math.pi * rho, rel=1e-15)


def test_holds_before_start_and_after_end() -> None:
    profile = TrapezoidalProfile(0.3, -0.7, 1.5)
    for t in (-10.0, -1e-12):
        assert profile.sample(t) == (0.3, 0.0, 0.0)
    for t in (1.5 + 1e-12, 100.0):
        assert profile.sample(t) == (-0.7, 0.0, 0.0)
    assert profile.position(1.5) == -0.7
    assert profile.position(0.0) == 0.3
    q, dq, ddq = profile.sample(np.array([-1.0, 2.0]))
    np.testing.assert_array_equal(q, [0.3, -0.7])
    np.testing.assert_array_equal(dq, [0.0, 0.0])
    np.testing.assert_array_equal(ddq, [0.0, 0.0])


def test_float_in_float_out_array_in_array_out() -> None:
    profile = TrapezoidalProfile(0.0, 1.0, 2.0)
    for value in (
        profile.position(0.7),
        profile.velocity(1),
        profile.acceleration(np.float64(0.2)),
        profile.position(np.array(0.7)),
    ):
        assert type(value) is float
    times = np.linspace(-0.5, 2.5, 12).reshape(3, 4)
    q, dq, ddq = profile.sample(times)
    for array in (q, dq, ddq, profile.position(times)):
        assert isinstance(array, np.ndarray) and array.shape == (3, 4) and array.dtype == np.float64
    flat = times.ravel().tolist()
    np.testing.assert_array_equal(q.ravel(), [profile.position(t) for t in flat])
    np.testing.assert_array_equal(dq.ravel(), [profile.velocity(t) for t in flat])
    np.testing.assert_array_equal(ddq.ravel(), [profile.acceleration(t) for t in flat])


def test_constant_profile() -> None:
    for profile in (TrapezoidalProfile(0.4, 0.4, 2.0), TrapezoidalProfile(0.4, 0.4, 2.0, 0.0)):
        assert profile.cruise_velocity == 0.0
        assert profile.cruise_acceleration == 0.0
        assert profile.t_c == 0.0
        q, dq, ddq = profile.sample(np.linspace(-1.0, 3.0, 41))
        np.testing.assert_array_equal(q, 0.4)
        np.testing.assert_array_equal(dq, 0.0)
        np.testing.assert_array_equal(ddq, 0.0)
        assert profile.sample(1.0) == (0.4, 0.0, 0.0)


# --------------------------------------------------------------------------------------------
# TrapezoidalProfile: properties over random valid inputs
# --------------------------------------------------------------------------------------------


@PROPERTY_SETTINGS
@given(valid_profiles())
def test_endpoints_and_continuity(profile: TrapezoidalProfile) -> None:
    assert profile.position(0.0) == profile.q_i
    assert profile.position(profile.t_f) == profile.q_f
    assert profile.velocity(0.0) == 0.0
    assert profile.velocity(profile.t_f) == 0.0
    scale_q = max(1.0, abs(profile.q_i), abs(profile.q_f))
    scale_v = abs(profile.cruise_velocity)
    eps = 1e-9 * profile.t_f
    for knot in (profile.t_c, profile.t_f - profile.t_c):
        left, right = profile.sample(knot - eps), profile.sample(knot + eps)
        at = profile.sample(knot)
        # |Δq| over 2 eps is at most |v_c| 2 eps; |Δdq| at most |a_c| 2 eps.
        jump_q = abs(profile.cruise_velocity) * 2 * eps + 1e-13 * scale_q
        jump_v = abs(profile.cruise_acceleration) * 2 * eps + 1e-12 * scale_v
        assert abs(left[0] - right[0]) <= jump_q
        assert abs(at[0] - right[0]) <= jump_q
        assert abs(left[1] - right[1]) <= jump_v
        assert abs(at[1] - right[1]) <= jump_v


@PROPERTY_SETTINGS
@given(valid_profiles())
def test_peak_velocity_is_the_cruise_velocity(profile: TrapezoidalProfile) -> None:
    times = np.concatenate(
        [np.linspace(-0.1, profile.t_f + 0.1, 2001), [profile.t_c, profile.t_f - profile.t_c]]
    )
    dq = profile.velocity(times)
    peak = float(np.max(np.abs(dq)))
    assert peak == pytest.approx(abs(profile.cruise_velocity), rel=1e-12)
    # The velocity never changes sign and the position is monotone.
    assert np.all(dq * math.copysign(1.0, profile.q_f - profile.q_i) >= 0.0)
    q = profile.position(np.sort(times))
    steps = np.diff(q) * math.copysign(1.0, profile.q_f - profile.q_i)
    assert np.all(steps >= -1e-12 * max(1.0, abs(profile.q_f)))


@pytest.mark.slow
@PROPERTY_SETTINGS
@given(valid_profiles())
def test_integral_of_velocity_is_the_displacement(profile: TrapezoidalProfile) -> None:
    # Velocity is piecewise linear: the trapezoidal rule is exact except on the two grid cells
    # holding a kink, each off by at most |a_c| h^2 / 8.
    times = np.linspace(0.0, profile.t_f, 200_001)
    h = times[1] - times[0]
    integral = float(np.trapezoid(profile.velocity(times), times))
    delta = profile.q_f - profile.q_i
    bound = 4 * abs(profile.cruise_acceleration) * h * h / 8 + 1e-11 * abs(delta)
    assert abs(integral - delta) <= bound


@PROPERTY_SETTINGS
@given(valid_profiles(), st.floats(0.0, 1.0))
def test_derivatives_by_finite_differences(profile: TrapezoidalProfile, fraction: float) -> None:
    t = fraction * profile.t_f
    h = 1e-6 * profile.t_f
    knots = (0.0, profile.t_c, profile.t_f - profile.t_c, profile.t_f)
    if min(abs(t - knot) for knot in knots) < 3 * h:
        t = 0.5 * profile.t_f if profile.t_c < 0.5 * profile.t_f else 0.25 * profile.t_f
    v_fd = float(central_difference(profile.position, t, h))
    a_fd = float(central_difference(profile.velocity, t, h))
    v_scale = abs(profile.cruise_velocity)
    a_scale = abs(profile.cruise_acceleration)
    q_scale = max(1.0, abs(profile.q_i), abs(profile.q_f))
    assert v_fd == pytest.approx(profile.velocity(t), abs=1e-6 * v_scale + 1e-14 * q_scale / h)
    assert a_fd == pytest.approx(profile.acceleration(t), abs=1e-6 * a_scale + 1e-13 * v_scale / h)


# --------------------------------------------------------------------------------------------
# TrapezoidalProfile.from_limits
# --------------------------------------------------------------------------------------------


def test_from_limits_trapezoidal_case() -> None:
    # D = 1 >= v^2/a = 0.5: cruise at 1, t_f = 1/1 + 1/2.
    profile = TrapezoidalProfile.from_limits(0.0, 1.0, 1.0, 2.0)
    assert profile.t_f == pytest.approx(1.5, rel=1e-15)
    assert profile.cruise_velocity == pytest.approx(1.0, rel=1e-15)
    assert profile.cruise_acceleration == pytest.approx(2.0, rel=1e-14)
    assert profile.t_c == pytest.approx(0.5, rel=1e-14)


def test_from_limits_triangular_case() -> None:
    # D = 1 < v^2/a = 50: t_f = 2 sqrt(1/2), v_c = sqrt(D a) = sqrt(2) = 2D/t_f (upper end).
    profile = TrapezoidalProfile.from_limits(1.0, -0.0, 10.0, 2.0)
    assert profile.t_f == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert profile.cruise_velocity == pytest.approx(-math.sqrt(2.0), rel=1e-15)
    assert abs(profile.cruise_velocity) == 2.0 * abs(profile.q_f - profile.q_i) / profile.t_f
    assert profile.cruise_acceleration == pytest.approx(-2.0, rel=1e-14)
    assert profile.t_c == pytest.approx(0.5 * profile.t_f, rel=1e-15)
    assert abs(profile.velocity(np.linspace(0, profile.t_f, 1001))).max() < 10.0


def test_from_limits_constant() -> None:
    profile = TrapezoidalProfile.from_limits(0.2, 0.2, 1.0, 1.0)
    assert profile.t_f == 0.0
    assert profile.sample(0.0) == (0.2, 0.0, 0.0)
    assert profile.sample(1.0) == (0.2, 0.0, 0.0)


@PROPERTY_SETTINGS
@given(
    st.floats(-5.0, 5.0),
    st.floats(1e-3, 5.0),
    st.sampled_from([-1.0, 1.0]),
    st.floats(0.01, 5.0),
    st.floats(0.01, 50.0),
)
def test_from_limits_is_minimum_time_like_ruckig(
    q_i: float, distance: float, sign: float, v_max: float, a_max: float
) -> None:
    q_f = q_i + sign * distance
    profile = TrapezoidalProfile.from_limits(q_i, q_f, v_max, a_max)
    assert abs(profile.cruise_velocity) <= v_max
    assert abs(profile.cruise_acceleration) == pytest.approx(a_max, rel=1e-9)
    assert profile.position(profile.t_f) == q_f
    # Ruckig's time-optimal second-order profile under the same limits is computed independently.
    reference = RuckigProfile(q_i, q_f, v_max, a_max, math.inf)
    assert profile.t_f == pytest.approx(reference.t_f, rel=1e-9)


# --------------------------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------------------------


def test_seed_circle_frame_and_start_point() -> None:
    circle = CircularPath(SEED_CENTER, SEED_RADIUS)
    # z' = z; y' = z x unit(-c) = (0, -1, 0) after normalising; x' = y' x z' = (-1, 0, 0).
    np.testing.assert_allclose(circle.rotation, [[-1, 0, 0], [0, -1, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(circle.position(0.0), [0.4, 0.0, 0.02], atol=1e-15)
    assert circle.length == pytest.approx(2 * math.pi * 0.1, rel=1e-15)
    np.testing.assert_allclose(circle.position(circle.length / 4), [0.5, -0.1, 0.02], atol=1e-15)


@pytest.mark.parametrize(
    ("center", "normal"),
    [
        (SEED_CENTER, (0, 0, 1)),
        ((0.4, -0.3, 0.5), (0, 0, 1)),  # c far out of the board plane: y' must be normalised
        ((0.6, 0.2, 0.3), (0.0, 2.0, 3.0)),  # tilted board, unnormalised normal
        ((-0.2, 0.5, -0.1), (1.0, -1.0, 0.5)),
    ],
)
def test_circle_rotation_is_the_seeds_orthonormal_frame(center: Any, normal: Any) -> None:
    circle = CircularPath(center, 0.07, normal)
    R = circle.rotation
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
    c = np.asarray(center, dtype=float)
    n = np.asarray(normal, dtype=float)
    x_axis, y_axis, z_axis = R[:, 0], R[:, 1], R[:, 2]
    np.testing.assert_allclose(z_axis, n / np.linalg.norm(n), atol=1e-15)
    np.testing.assert_allclose(circle.normal, z_axis, atol=0)
    assert abs(float(y_axis @ c)) <= 1e-14 * np.linalg.norm(c)  # y' is perpendicular to c
    seed_y = np.cross(z_axis, -c / np.linalg.norm(c))
    np.testing.assert_allclose(y_axis, seed_y / np.linalg.norm(seed_y), atol=1e-14)
    np.testing.assert_allclose(x_axis, np.cross(y_axis, z_axis), atol=1e-15)
    # Every point lies on the circle, in the board plane through c.
    s = np.linspace(-1.0, 1.0, 50)
    offsets = circle.position(s) - c
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 0.07, rtol=1e-13)
    np.testing.assert_allclose(offsets @ z_axis, 0.0, atol=1e-15)
    # Periodic with period 2 pi rho.
    np.testing.assert_allclose(circle.position(s + circle.length), circle.position(s), atol=1e-14)


@pytest.mark.parametrize(
    "path",
    [
        CircularPath(SEED_CENTER, SEED_RADIUS),
        CircularPath((0.6, 0.2, 0.3), 0.25, (0.0, 2.0, 3.0)),
        RectilinearPath((0.307, 0.0, 0.467), (0.4, 0.0, 0.07)),
    ],
    ids=["seed-circle", "tilted-circle", "line"],
)
def test_path_derivatives_by_finite_differences(path: ArcLengthPath) -> None:
    rng = np.random.default_rng(3)
    h = 1e-5
    for s in [*rng.uniform(h, path.length - h, 20).tolist(), path.length / 2]:
        np.testing.assert_allclose(
            central_difference(path.position, s, h), path.derivative(s), rtol=0, atol=1e-8
        )
        np.testing.assert_allclose(
            central_difference(path.derivative, s, h),
            path.second_derivative(s),
            rtol=0,
            atol=1e-7,
        )
        assert np.linalg.norm(path.derivative(s)) == pytest.approx(1.0, rel=1e-14)  # arc length


@pytest.mark.parametrize(
    "path",
    [CircularPath(SEED_CENTER, SEED_RADIUS), RectilinearPath((0, 0, 0), (1.0, 2.0, 2.0))],
    ids=["circle", "line"],
)
def test_path_shapes(path: ArcLengthPath) -> None:
    for method in (path.position, path.derivative, path.second_derivative):
        assert method(0.1).shape == (3,)
        assert method(np.float64(0.1)).shape == (3,)
        values = method(np.array([0.0, 0.1, 0.2]))
        assert values.shape == (3, 3)
        np.testing.assert_array_equal(values[1], method(0.1))
        assert method(np.empty(0)).shape == (0, 3)
        with pytest.raises(QpwipeValueError, match=r"s must be a float or have shape \(N,\)"):
            method(np.zeros((2, 2)))


def test_line_is_the_seed_formula() -> None:
    start, end = np.array([0.307, 0.0, 0.467]), np.array([0.4, 0.0, 0.07])
    line = RectilinearPath(start, end)
    length = math.sqrt(0.093**2 + 0.397**2)
    assert line.length == pytest.approx(length, rel=1e-15)
    np.testing.assert_allclose(line.position(0.0), start, atol=0)
    np.testing.assert_allclose(line.position(line.length), end, atol=1e-15)
    s = 0.123
    np.testing.assert_allclose(line.position(s), start + s / length * (end - start), atol=1e-15)
    np.testing.assert_allclose(line.derivative(s), (end - start) / length, atol=1e-15)
    np.testing.assert_array_equal(line.second_derivative(s), np.zeros(3))


def test_path_arrays_are_read_only() -> None:
    circle = CircularPath(SEED_CENTER, SEED_RADIUS)
    with pytest.raises(ValueError, match="read-only"):
        circle.rotation[0, 0] = 2.0
    line = RectilinearPath((0, 0, 0), (1, 0, 0))
    with pytest.raises(ValueError, match="read-only"):
        line.direction[0] = 2.0


# --------------------------------------------------------------------------------------------
# PathTrajectory
# --------------------------------------------------------------------------------------------


TRAJECTORY_CASES = ["circle-trapezoid", "circle-ruckig", "line-trapezoid", "line-backwards"]


def build_trajectory(case: str) -> PathTrajectory:
    """Built per test, not at import: a module-level ruckig.Trajectory outlives nanobind's
    shutdown check when hypothesis keeps the module alive, which prints a leak warning."""
    circle = CircularPath(SEED_CENTER, SEED_RADIUS)
    two_laps = 2 * circle.length
    line = RectilinearPath((0.307, 0.0, 0.467), (0.4, 0.0, 0.07))
    if case == "circle-trapezoid":
        return PathTrajectory(circle, TrapezoidalProfile(0.0, two_laps, 8.0), 1.0)
    if case == "circle-ruckig":
        return PathTrajectory(circle, RuckigProfile(0.0, two_laps, 0.3, 0.5, 2.0, 8.0), -0.5)
    if case == "line-trapezoid":
        return PathTrajectory(line, TrapezoidalProfile.from_limits(0.0, line.length, 0.15, 0.5))
    return PathTrajectory(line, TrapezoidalProfile(line.length, 0.0, 2.0, -0.3), 0.25)


@pytest.mark.parametrize("case", TRAJECTORY_CASES)
def test_path_trajectory_velocity_and_acceleration_by_finite_differences(case: str) -> None:
    trajectory = build_trajectory(case)
    rng = np.random.default_rng(11)
    h = 1e-6
    for t in rng.uniform(trajectory.t_start, trajectory.t_end, 25).tolist():
        _p, v, a = trajectory.sample(t)
        np.testing.assert_allclose(
            central_difference(lambda x: trajectory.sample(x)[0], t, h), v, rtol=0, atol=1e-7
        )
        # Acceleration jumps where the time law switches phase: skip those instants.
        a_minus = trajectory.sample(t - h)[2]
        a_plus = trajectory.sample(t + h)[2]
        if np.allclose(a_minus, a_plus, atol=1e-4):
            np.testing.assert_allclose(
                central_difference(lambda x: trajectory.sample(x)[1], t, h), a, rtol=0, atol=2e-6
            )


@pytest.mark.parametrize("case", TRAJECTORY_CASES)
def test_sample_into_equals_sample(case: str) -> None:
    trajectory = build_trajectory(case)
    p_out, v_out, a_out = np.empty(3), np.empty(3), np.empty(3)
    times = np.linspace(trajectory.t_start - 1.0, trajectory.t_end + 1.0, 301)
    p_all, v_all, a_all = trajectory.sample(times)
    assert p_all.shape == v_all.shape == a_all.shape == (301, 3)
    for k, t in enumerate(times.tolist()):
        trajectory.sample_into(t, p_out, v_out, a_out)
        p, v, a = trajectory.sample(t)
        assert p.shape == v.shape == a.shape == (3,)
        np.testing.assert_array_equal(p_out, p)
        np.testing.assert_array_equal(v_out, v)
        np.testing.assert_array_equal(a_out, a)
        np.testing.assert_allclose(p_all[k], p, rtol=0, atol=1e-14)
        np.testing.assert_allclose(v_all[k], v, rtol=0, atol=1e-14)
        np.testing.assert_allclose(a_all[k], a, rtol=0, atol=1e-13)


@pytest.mark.parametrize("case", TRAJECTORY_CASES)
def test_start_at_moves_a_trajectory_in_time(case: str) -> None:
    """A trajectory planned once and started later with start_at samples exactly as one built
    with that start time, before, during and after its motion (compiled and Python paths)."""
    moved = build_trajectory(case)
    shift = 7.25
    moved.start_at(moved.t_start + shift)
    fresh = PathTrajectory(moved.path, moved.profile, moved.t_start)
    assert moved.t_end == fresh.t_end == pytest.approx(moved.t_start + moved.duration)
    outputs = [np.empty(3) for _ in range(6)]
    for t in np.linspace(moved.t_start - 0.5, moved.t_end + 0.5, 201).tolist():
        moved.sample_into(t, *outputs[:3])
        fresh.sample_into(t, *outputs[3:])
        for mine, theirs in zip(outputs[:3], outputs[3:], strict=True):
            np.testing.assert_array_equal(mine, theirs)
    times = np.linspace(moved.t_start, moved.t_end, 51)
    for mine, theirs in zip(moved.sample(times), fresh.sample(times), strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_start_at_refuses_a_bad_time_and_changes_nothing() -> None:
    trajectory = build_trajectory("line-trapezoid")
    before = trajectory.sample(0.3)
    for bad in (math.nan, math.inf, "soon", None):
        with pytest.raises(QpwipeValueError, match="t_start must be"):
            trajectory.start_at(bad)  # type: ignore[arg-type]
    assert trajectory.t_start == 0.0 and trajectory.t_end == trajectory.duration
    for mine, theirs in zip(trajectory.sample(0.3), before, strict=True):
        np.testing.assert_array_equal(mine, theirs)


def test_path_trajectory_times_and_holds() -> None:
    circle = CircularPath(SEED_CENTER, SEED_RADIUS)
    profile = TrapezoidalProfile(0.0, 2 * circle.length, 8.0)
    trajectory = PathTrajectory(circle, profile, t_start=2.0)
    assert trajectory.duration == 8.0
    assert trajectory.t_start == 2.0
    assert trajectory.t_end == 10.0
    p0 = circle.position(0.0)
    for t in (0.0, 2.0):
        p, v, a = trajectory.sample(t)
        np.testing.assert_allclose(p, p0, atol=1e-15)
        np.testing.assert_array_equal(v, 0.0)
    p, v, a = trajectory.sample(11.0)
    np.testing.assert_allclose(p, p0, atol=1e-14)  # two full laps end where they started
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(a, 0.0)
    # Mid-way: speed along the path is the profile's velocity, acceleration has the centripetal
    # part (ds/dt)^2 / rho towards the centre.
    p, v, a = trajectory.sample(6.0)
    assert np.linalg.norm(v) == pytest.approx(abs(profile.cruise_velocity), rel=1e-12)
    radial = (circle.center - p) / SEED_RADIUS
    assert float(a @ radial) == pytest.approx(profile.cruise_velocity**2 / SEED_RADIUS, rel=1e-12)


def test_path_trajectory_accepts_any_time_law() -> None:
    class Linear:
        """A duck-typed time law: constant speed 0.1 m/s for 2 s (not at rest, but valid)."""

        q_i = 0.0
        q_f = 0.2
        t_f = 2.0

        def sample(self, t: float) -> tuple[float, float, float]:
            tau = min(max(t, 0.0), 2.0)
            return 0.1 * tau, 0.1 if 0.0 <= t <= 2.0 else 0.0, 0.0

    law = Linear()
    assert isinstance(law, TimeLaw)
    line = RectilinearPath((0, 0, 0), (0, 0.2, 0))
    trajectory = PathTrajectory(line, law)
    p, v, _ = trajectory.sample(np.array([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(p, [[0.0, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.2, 0.0]], atol=1e-15)
    np.testing.assert_allclose(v, np.tile([0.0, 0.1, 0.0], (3, 1)), atol=1e-15)


def test_path_trajectory_range_checks() -> None:
    line = RectilinearPath((0, 0, 0), (0.3, 0.4, 0.0))  # length 0.5
    PathTrajectory(line, TrapezoidalProfile(0.0, 0.5, 1.0))
    PathTrajectory(line, TrapezoidalProfile(0.5, 0.1, 1.0))
    with pytest.raises(QpwipeValueError, match=r"must lie within the path's arc length \[0, 0.5"):
        PathTrajectory(line, TrapezoidalProfile(0.0, 0.6, 1.0))
    with pytest.raises(QpwipeValueError, match=r"\[q_i, q_f\] = \[-0.1, 0.4\]"):
        PathTrajectory(line, TrapezoidalProfile(-0.1, 0.4, 1.0))
    circle = CircularPath(SEED_CENTER, SEED_RADIUS)
    PathTrajectory(circle, TrapezoidalProfile(0.0, 3 * circle.length, 9.0))  # 3 laps: fine
    with pytest.raises(QpwipeValueError, match="path must be"):
        PathTrajectory("circle", TrapezoidalProfile(0.0, 1.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="profile must be a time law"):
        PathTrajectory(circle, 1.0)  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="t_start must be finite"):
        PathTrajectory(circle, TrapezoidalProfile(0.0, 1.0, 1.0), t_start=math.nan)


# --------------------------------------------------------------------------------------------
# RuckigProfile
# --------------------------------------------------------------------------------------------


def test_ruckig_profile_interface_and_holds() -> None:
    profile = RuckigProfile(0.2, -0.6, 1.0, 3.0, 20.0)
    assert profile.t_f > 0.0
    assert profile.sample(-0.5) == (0.2, 0.0, 0.0)
    assert profile.sample(profile.t_f) == (-0.6, 0.0, 0.0)
    assert profile.sample(profile.t_f + 3.0) == (-0.6, 0.0, 0.0)
    assert profile.position(0.0) == pytest.approx(0.2, abs=1e-15)
    assert type(profile.velocity(0.3)) is float
    times = np.linspace(-0.2, profile.t_f + 0.2, 2001)
    q, dq, ddq = profile.sample(times)
    assert q.shape == dq.shape == ddq.shape == times.shape
    # The vectorised phase-table evaluation equals Ruckig's at_time, sample by sample.
    for k, t in enumerate(times.tolist()):
        expected = profile.sample(t)
        assert q[k] == pytest.approx(expected[0], abs=1e-14)
        assert dq[k] == pytest.approx(expected[1], abs=1e-13)
        assert ddq[k] == pytest.approx(expected[2], abs=1e-12)
    # Limits respected, the profile is monotone.
    assert np.max(np.abs(dq)) <= 1.0 + 1e-12
    assert np.max(np.abs(ddq)) <= 3.0 + 1e-12
    jerk = np.diff(ddq) / np.diff(times)
    assert np.max(np.abs(jerk)) <= 20.0 * (1 + 1e-9)
    assert np.all(np.diff(q) <= 1e-15)


def test_ruckig_profile_finite_differences() -> None:
    profile = RuckigProfile(0.0, 1.0, 0.8, 2.0, 10.0)
    h = 1e-6
    for t in np.linspace(0.01, profile.t_f - 0.01, 37).tolist():
        assert float(central_difference(profile.position, t, h)) == pytest.approx(
            profile.velocity(t), abs=1e-8
        )
        assert float(central_difference(profile.velocity, t, h)) == pytest.approx(
            profile.acceleration(t), abs=1e-6
        )


def test_ruckig_profile_infinite_jerk_is_the_trapezoid() -> None:
    trapezoid = TrapezoidalProfile.from_limits(-0.3, 1.2, 0.9, 2.5)
    second_order = RuckigProfile(-0.3, 1.2, 0.9, 2.5, math.inf)
    assert second_order.t_f == pytest.approx(trapezoid.t_f, rel=1e-12)
    times = np.linspace(0.0, trapezoid.t_f, 1001)
    np.testing.assert_allclose(second_order.position(times), trapezoid.position(times), atol=1e-12)
    # A finite jerk limit makes the same move slower.
    assert RuckigProfile(-0.3, 1.2, 0.9, 2.5, 10.0).t_f > trapezoid.t_f


def test_ruckig_profile_minimum_duration_and_constant() -> None:
    slow = RuckigProfile(0.0, 4 * math.pi * 0.1, 0.3, 0.5, 2.0, minimum_duration=8.0)
    assert slow.t_f == pytest.approx(8.0, abs=1e-9)
    assert slow.position(8.0) == 4 * math.pi * 0.1
    constant = RuckigProfile(0.5, 0.5, 1.0, 1.0, 1.0)
    assert constant.t_f == 0.0
    q, dq, _ = constant.sample(np.array([-1.0, 0.0, 1.0]))
    np.testing.assert_array_equal(q, 0.5)
    np.testing.assert_array_equal(dq, 0.0)


def test_ruckig_franka_joint_uses_the_published_limits() -> None:
    profile = RuckigProfile.franka_joint(0.0, 1.0, joint=1, limits=PANDA_LIMITS)  # J2
    assert profile.v_max == PANDA_LIMITS.dq_max[1] == 2.175
    assert profile.a_max == PANDA_LIMITS.ddq_max[1] == 7.5
    assert profile.j_max == PANDA_LIMITS.jerk_max[1] == 3750.0
    half = RuckigProfile.franka_joint(0.0, 1.0, joint=6, limits=FR3_LIMITS, scale=0.5)
    assert half.j_max == 2500.0 and half.a_max == 5.0 and half.v_max == 2.63
    _q, dq, ddq = profile.sample(np.linspace(0.0, profile.t_f, 4001))
    assert np.max(np.abs(dq)) <= 2.175 + 1e-12
    assert np.max(np.abs(ddq)) <= 7.5 + 1e-12


# --------------------------------------------------------------------------------------------
# Ruckig cross-check
# --------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_cross_check_agrees_over_many_random_profiles() -> None:
    rng = np.random.default_rng(2024)
    for _ in range(150):
        profile = random_profile(rng)
        check = cross_check_with_ruckig(profile)
        assert isinstance(check, RuckigCrossCheck)
        assert check.profile_duration_s == profile.t_f
        assert abs(check.duration_difference_s) <= 1e-9 * profile.t_f
        assert check.ruckig_duration_s == pytest.approx(profile.t_f, rel=1e-9)
        assert check.max_position_difference <= 1e-9
        assert check.samples >= math.floor(profile.t_f / 1e-3) + 1


@PROPERTY_SETTINGS
@given(valid_profiles(min_ratio=1.0001))
def test_cross_check_agrees_property(profile: TrapezoidalProfile) -> None:
    check = cross_check_with_ruckig(profile, sample_period=5e-3)
    assert abs(check.duration_difference_s) <= 1e-9 * profile.t_f
    assert check.max_position_difference <= 1e-9


def test_cross_check_of_the_seed_circle_and_sample_count() -> None:
    profile = TrapezoidalProfile(0.0, 2 * 2 * math.pi * SEED_RADIUS, 8.0)
    check = cross_check_with_ruckig(profile)
    assert check.samples == 8001
    assert check.sample_period_s == 1e-3
    assert abs(check.duration_difference_s) <= 1e-12
    assert check.max_position_difference <= 1e-12
    off_grid = cross_check_with_ruckig(TrapezoidalProfile(0.0, 1.0, 0.0105))
    assert off_grid.samples == 12  # 0, 1, ..., 10 ms and the end at 10.5 ms


def test_cross_check_detects_a_different_profile() -> None:
    # The check compares against Ruckig's *time-optimal* profile: a trapezoid whose cruise
    # velocity is at the upper end agrees, but comparing positions of two different trapezoids
    # would not, so make sure the figures are not trivially zero.
    slow = TrapezoidalProfile(0.0, 1.0, 2.0)
    fast = TrapezoidalProfile.from_limits(0.0, 1.0, 1.0, 1.0)
    times = np.arange(0.0, 2.0, 1e-3)
    assert np.max(np.abs(slow.position(times) - fast.position(times))) > 1e-2
    assert cross_check_with_ruckig(slow).max_position_difference < 1e-12


def test_cross_check_constant_profile() -> None:
    check = cross_check_with_ruckig(TrapezoidalProfile(1.0, 1.0, 0.5))
    assert check.ruckig_duration_s == 0.0
    assert check.duration_difference_s == -0.5
    assert check.max_position_difference == 0.0
    assert check.samples == 501
    zero = cross_check_with_ruckig(TrapezoidalProfile.from_limits(1.0, 1.0, 1.0, 1.0))
    assert zero.ruckig_duration_s == 0.0 and zero.duration_difference_s == 0.0
    assert zero.samples == 1


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------

BAD_INPUTS: list[tuple[str, Any, str]] = [
    ("t_f zero", lambda: TrapezoidalProfile(0, 1, 0.0), r"t_f must be > 0, got 0\.0"),
    ("t_f negative", lambda: TrapezoidalProfile(0, 1, -2), r"t_f must be > 0, got -2"),
    ("t_f nan", lambda: TrapezoidalProfile(0, 1, math.nan), r"t_f must be finite, got nan"),
    ("q_i inf", lambda: TrapezoidalProfile(math.inf, 1, 1), r"q_i must be finite, got inf"),
    (
        "q_f text",
        lambda: TrapezoidalProfile(0, "one", 1),  # type: ignore[arg-type]
        r"q_f must be a real number, got 'one'",
    ),
    (
        "v_c at the lower end",
        lambda: TrapezoidalProfile(0, 1, 2, 0.5),
        r"cruise_velocity must satisfy .*i\.e\. 0\.5 < \|v_c\| <= 1 .*got 0\.5",
    ),
    (
        "v_c above the upper end",
        lambda: TrapezoidalProfile(0, 1, 2, 1.01),
        r"0\.5 < \|v_c\| <= 1 \(q_i=0\.0, q_f=1\.0, t_f=2\.0\), got 1\.01",
    ),
    (
        "v_c wrong sign",
        lambda: TrapezoidalProfile(1, 0, 2, 0.75),
        r"cruise_velocity must have the sign of q_f - q_i = -1\.0 .*got 0\.75",
    ),
    (
        "v_c zero for a move",
        lambda: TrapezoidalProfile(0, 1, 2, 0.0),
        r"cruise_velocity must have the sign .*0\.5 < \|v_c\| <= 1",
    ),
    (
        "v_c nonzero for a constant profile",
        lambda: TrapezoidalProfile(0.3, 0.3, 2, 0.1),
        r"cruise_velocity must be 0 \(or None\) when q_i == q_f == 0\.3 .*got 0\.1",
    ),
    ("v_c nan", lambda: TrapezoidalProfile(0, 1, 2, math.nan), r"cruise_velocity must be finite"),
    ("from_limits v_max", lambda: TrapezoidalProfile.from_limits(0, 1, 0, 1), r"v_max must be > 0"),
    (
        "from_limits a_max",
        lambda: TrapezoidalProfile.from_limits(0, 1, 1, -3),
        r"a_max must be > 0, got -3",
    ),
    (
        "from_limits a_max inf",
        lambda: TrapezoidalProfile.from_limits(0, 1, 1, math.inf),
        r"a_max must be finite",
    ),
    ("radius zero", lambda: CircularPath(SEED_CENTER, 0.0), r"radius must be > 0, got 0\.0"),
    ("radius negative", lambda: CircularPath(SEED_CENTER, -0.1), r"radius must be > 0, got -0\.1"),
    ("center shape", lambda: CircularPath((0.5, 0.0), 0.1), r"center must have shape \(3,\)"),
    (
        "center nan",
        lambda: CircularPath((0.5, math.nan, 0.0), 0.1),
        r"center must be finite, got \[0\.5, nan, 0\.0\]",
    ),
    (
        "normal shape",
        lambda: CircularPath(SEED_CENTER, 0.1, (0, 0, 1, 0)),
        r"normal must have shape \(3,\), got shape \(4,\)",
    ),
    (
        "normal zero",
        lambda: CircularPath(SEED_CENTER, 0.1, (0, 0, 0)),
        r"normal must be a nonzero vector",
    ),
    (
        "center parallel to normal",
        lambda: CircularPath((0.0, 0.0, 0.3), 0.1),
        r"center \[0\.0, 0\.0, 0\.3\] is parallel to normal \[0\.0, 0\.0, 1\.0\].*undefined",
    ),
    (
        "center anti-parallel to a tilted normal",
        lambda: CircularPath((0.0, -0.2, -0.2), 0.1, (0, 1, 1)),
        r"is parallel to normal.*y' = z' x unit\(-c\) is undefined",
    ),
    (
        "center zero",
        lambda: CircularPath((0, 0, 0), 0.1),
        r"center must not be the base origin.*undefined for c = 0",
    ),
    (
        "line zero length",
        lambda: RectilinearPath((0.1, 0.2, 0.3), (0.1, 0.2, 0.3)),
        r"end must differ from start \(zero-length path\), got start = end = \[0\.1, 0\.2, 0\.3\]",
    ),
    ("line start shape", lambda: RectilinearPath((0, 0), (1, 0, 0)), r"start must have shape"),
    (
        "line end inf",
        lambda: RectilinearPath((0, 0, 0), (1, math.inf, 0)),
        r"end must be finite",
    ),
    ("ruckig v_max", lambda: RuckigProfile(0, 1, 0, 1, 1), r"v_max must be > 0, got 0"),
    ("ruckig a_max", lambda: RuckigProfile(0, 1, 1, -1, 1), r"a_max must be > 0, got -1"),
    ("ruckig j_max zero", lambda: RuckigProfile(0, 1, 1, 1, 0), r"j_max must be > 0, got 0"),
    (
        "ruckig j_max nan",
        lambda: RuckigProfile(0, 1, 1, 1, math.nan),
        r"j_max must be > 0 \(finite, or \+inf\), got nan",
    ),
    ("ruckig v_max inf", lambda: RuckigProfile(0, 1, math.inf, 1, 1), r"v_max must be finite"),
    ("ruckig q_f nan", lambda: RuckigProfile(0, math.nan, 1, 1, 1), r"q_f must be finite"),
    (
        "ruckig minimum_duration",
        lambda: RuckigProfile(0, 1, 1, 1, 1, minimum_duration=-1.0),
        r"minimum_duration must be >= 0 \[s\], got -1\.0",
    ),
    (
        "franka joint index",
        lambda: RuckigProfile.franka_joint(0, 1, joint=7, limits=PANDA_LIMITS),
        r"joint must be in 0\.\.6 \(0 is J1\), got 7",
    ),
    (
        "franka joint type",
        lambda: RuckigProfile.franka_joint(0, 1, joint=1.0, limits=PANDA_LIMITS),  # type: ignore[arg-type]
        r"joint must be an integer index 0\.\.6, got 1\.0",
    ),
    (
        "franka joint range",
        lambda: RuckigProfile.franka_joint(0.0, 0.1, joint=3, limits=PANDA_LIMITS),
        r"q_i must lie within joint J4's range \[-3\.0718, -0\.0698\] rad \(panda\), got 0\.0",
    ),
    (
        "franka scale",
        lambda: RuckigProfile.franka_joint(0.0, 0.1, joint=0, limits=PANDA_LIMITS, scale=1.5),
        r"scale must satisfy 0 < scale <= 1, got 1\.5",
    ),
    (
        "cross-check type",
        lambda: cross_check_with_ruckig(RuckigProfile(0, 1, 1, 1, 1)),  # type: ignore[arg-type]
        r"profile must be a TrapezoidalProfile",
    ),
    (
        "cross-check period",
        lambda: cross_check_with_ruckig(TrapezoidalProfile(0, 1, 1), sample_period=0.0),
        r"sample_period must be > 0, got 0\.0",
    ),
]


@pytest.mark.parametrize(
    ("case", "build", "message"), BAD_INPUTS, ids=[c for c, _, _ in BAD_INPUTS]
)
def test_bad_input_raises_with_a_useful_message(case: str, build: Any, message: str) -> None:
    with pytest.raises(QpwipeValueError, match=message) as info:
        build()
    assert isinstance(info.value, ValueError)
