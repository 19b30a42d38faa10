"""Coverage planning (qpwipe.motion.coverage and friends): geometry, order, time law, bound."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from qpwipe.errors import QpwipeValueError
from qpwipe.motion.board_path import ArcSegment, BoardPath, LineSegment, PathBuilder
from qpwipe.motion.coverage import (
    CoveragePlan,
    CoverageSettings,
    TransitionCosts,
    order_passes,
    plan_circle,
    plan_coverage,
    transition_between,
)
from qpwipe.motion.coverage_metrics import ideal_coverage, overwipe, path_length_m, swept_mask
from qpwipe.motion.coverage_paths import bulb_angle_rad
from qpwipe.motion.ink import InkAnnulus, InkMask, InkPolygons, InkRectangle
from qpwipe.motion.path_timing import (
    MotionLimits,
    VelocityLimitedProfile,
    path_time_lower_bound_s,
    trapezoid_time_s,
)
from qpwipe.motion.paths import ArcLengthPath
from qpwipe.motion.trajectory import PathTrajectory
from qpwipe.robot.model import PadGeometry

CELL = 0.005
LIMITS = MotionLimits(0.15, 0.5)
PAD_03 = CoverageSettings(pad_radius_m=0.03, overlap=0.2)
BOARD_ROTATION = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
BOARD_ORIGIN = np.array([0.5, 0.0, 0.02])


def _ell() -> InkMask:
    return InkPolygons([[(-0.1, -0.1), (0.1, -0.1), (0.1, -0.04), (-0.04, -0.04),
                         (-0.04, 0.12), (-0.1, 0.12)]]).rasterize(CELL)


def _two_blobs() -> InkMask:
    grid_shape = InkRectangle((0.0, 0.0), (0.6, 0.8)).rasterize(CELL).grid
    return InkPolygons([[(-0.2, -0.2), (-0.1, -0.2), (-0.1, -0.1), (-0.2, -0.1)],
                        [(0.1, 0.1), (0.22, 0.1), (0.16, 0.25)]]).rasterize(CELL, grid_shape)


SHAPES = {
    "rectangle": lambda: InkRectangle((0.02, -0.03), (0.30, 0.20)).rasterize(CELL),
    "ell": _ell,
    "two blobs": _two_blobs,
    "disc": lambda: InkAnnulus((0.05, 0.0), 0.0, 0.1).rasterize(CELL),
}


def _brute_force_coverage(paths: list[BoardPath], mask: InkMask, radius: float) -> float:
    """Fraction of inked cell centres within ``radius`` of densely sampled path points."""
    samples = np.vstack([p.sample_points(5e-4) for p in paths])
    centres = mask.cell_centers()
    covered = np.zeros(centres.shape[0], dtype=bool)
    for first in range(0, samples.shape[0], 500):
        chunk = samples[first:first + 500]
        d2 = ((centres[:, None, :] - chunk[None, :, :]) ** 2).sum(axis=2)
        covered |= (d2 <= radius * radius).any(axis=1)
    return float(covered.mean())


# -- coverage of simple shapes ----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHAPES))
def test_raster_covers_simple_shapes(name: str) -> None:
    mask = SHAPES[name]()
    plan = plan_coverage(mask, "raster", LIMITS, PAD_03)
    paths = plan.contact_paths
    assert _brute_force_coverage(paths, mask, 0.03) >= 0.99
    # The grid figure agrees with the brute force (same rule, cell centres within r).
    assert ideal_coverage(plan, mask) == pytest.approx(_brute_force_coverage(paths, mask, 0.03),
                                                       abs=2.0 / mask.n_cells)
    # With the margin, the pad reaches every cell with 3 mm to spare.
    assert _brute_force_coverage(paths, mask, 0.03 - 0.003 + 1e-6) >= 0.99


def test_separate_regions_get_their_own_passes() -> None:
    mask = _two_blobs()
    plan = plan_coverage(mask, "raster", LIMITS, PAD_03)
    assert {p.region for p in plan.passes} == {0, 1}
    assert len(plan.transitions) == len(plan.passes) - 1


@pytest.mark.slow
@pytest.mark.parametrize("name", ["disc", "rectangle"])
def test_spiral_covers(name: str) -> None:
    mask = SHAPES[name]()
    plan = plan_coverage(mask, "spiral", LIMITS, PAD_03)
    assert len(plan.passes) == 1
    assert _brute_force_coverage(plan.contact_paths, mask, 0.03) >= 0.99
    path = plan.passes[0].path
    # Inward: it ends nearer the ink's centre than it starts.
    centre = mask.cell_centers().mean(axis=0)
    assert (np.linalg.norm(np.array(path.end_point) - centre)
            < np.linalg.norm(np.array(path.start_point) - centre))
    assert np.all(path.curvatures() <= 1.0 / 0.024 + 1e-9)  # never tighter than d/2


def test_circle_plan_is_the_seeds_circle() -> None:
    plan = plan_circle((0.0, 0.0), 0.1, LIMITS, laps=2)
    path = plan.passes[0].path
    assert path.length == pytest.approx(2 * 2 * math.pi * 0.1)
    np.testing.assert_allclose(path.start_point, (-0.1, 0.0), atol=1e-12)
    np.testing.assert_allclose(path.derivative(0.0), (0.0, -1.0), atol=1e-12)  # counter-clockwise
    s = np.linspace(0.0, path.length, 400)
    np.testing.assert_allclose(np.linalg.norm(path.position(s), axis=1), 0.1, atol=1e-12)
    with pytest.raises(QpwipeValueError, match="off the board"):
        plan_circle((0.25, 0.0), 0.1, LIMITS)


# -- the board's edges ------------------------------------------------------------------------


EDGE_CASES = {
    "corner, rotated": (InkRectangle((0.24, 0.33), (0.12, 0.12), 0.3), CoverageSettings()),
    "edge, bulbs": (InkRectangle((-0.22, 0.0), (0.16, 0.3), 0.0),
                    CoverageSettings(min_turn_radius_m=0.03)),
    "long diagonal": (InkRectangle((0.0, 0.0), (0.7, 0.2), 0.9), PAD_03),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EDGE_CASES))
def test_path_stays_on_the_board(name: str) -> None:
    shape, settings = EDGE_CASES[name]
    grid = InkRectangle((0.0, 0.0), (0.6, 0.8)).rasterize(CELL).grid  # the whole board
    mask = shape.rasterize(CELL, grid)
    plan = plan_coverage(mask, "raster", LIMITS, settings)
    r = settings.pad_radius_m
    for path in plan.contact_paths:
        points = path.sample_points(5e-4)
        assert np.all(np.abs(points[:, 0]) <= 0.3 - r + 1e-9)
        assert np.all(np.abs(points[:, 1]) <= 0.4 - r + 1e-9)


@pytest.mark.slow
def test_bulb_turns_respect_the_minimum_radius() -> None:
    settings = CoverageSettings(min_turn_radius_m=0.03)  # > half the 4 cm line spacing
    mask = InkRectangle((0.0, 0.0), (0.2, 0.15)).rasterize(CELL)
    plan = plan_coverage(mask, "raster", LIMITS, settings)
    path = plan.passes[0].path
    assert np.all(path.curvatures() <= 1.0 / 0.03 + 1e-12)
    arcs = [seg for seg in path.segments if isinstance(seg, ArcSegment)]
    assert len(arcs) % 3 == 0 and arcs  # three arcs per bulb
    spacing = abs(plan.passes[0].path.segments[0].start[1] - path.segments[4].start[1])
    alpha = bulb_angle_rad(spacing, 0.03)
    assert abs(arcs[0].sweep) == pytest.approx(alpha)
    assert abs(arcs[1].sweep) == pytest.approx(math.pi + 2 * alpha)
    assert _brute_force_coverage(plan.contact_paths, mask, 0.025) >= 0.99


# -- continuity -------------------------------------------------------------------------------


def _all_plans() -> list[CoveragePlan]:
    plans = [plan_coverage(make(), "raster", LIMITS, PAD_03) for make in SHAPES.values()]
    plans.append(plan_coverage(SHAPES["disc"](), "spiral", LIMITS, PAD_03))
    plans.append(plan_coverage(SHAPES["rectangle"](), "raster", LIMITS,
                               CoverageSettings(min_turn_radius_m=0.03)))
    plans.append(plan_circle((0.0, 0.0), 0.1, LIMITS))
    return plans


@pytest.mark.slow
def test_position_and_tangent_are_continuous_at_every_joint() -> None:
    eps = 1e-7
    joints = 0
    for plan in _all_plans():
        for item in plan.passes:
            path = item.path
            for s in path.segment_starts[1:].tolist():
                before, after = path.position(s - eps), path.position(s + eps)
                assert np.linalg.norm(after - before) <= 2 * eps * (1 + 1e-6)
                t0, t1 = path.derivative(s - eps), path.derivative(s + eps)
                kappa = float(path.curvatures().max())
                assert np.linalg.norm(t1 - t0) <= 2 * eps * kappa + 1e-9
                joints += 1
    assert joints > 30


def test_tangent_is_the_derivative_of_position() -> None:
    path = plan_coverage(SHAPES["rectangle"](), "raster", LIMITS).passes[0].path
    s = np.linspace(1e-3, path.length - 1e-3, 997)
    h = 1e-6
    numeric = (path.position(s + h) - path.position(s - h)) / (2 * h)
    np.testing.assert_allclose(numeric, path.derivative(s), atol=1e-6)
    curvature = (path.derivative(s + h) - path.derivative(s - h)) / (2 * h)
    inside = np.all(np.abs(s[:, None] - path.segment_starts[None, :]) > 2 * h, axis=1)
    np.testing.assert_allclose(curvature[inside], path.second_derivative(s)[inside], atol=1e-3)


def test_builder_rejects_a_corner() -> None:
    a = LineSegment((0.0, 0.0), (1.0, 0.0), 0.1)
    b = LineSegment((0.1, 0.0), (0.0, 1.0), 0.1)
    with pytest.raises(QpwipeValueError, match="does not continue"):
        BoardPath([a, b])
    builder = PathBuilder((0.0, 0.0), 0.0).line(0.1)
    with pytest.raises(QpwipeValueError, match="not ahead"):
        builder.line_to((0.1, 0.05))


# -- the lifted path and the time law ---------------------------------------------------------


def test_lifted_path_is_an_arc_length_path_in_the_base_frame() -> None:
    path = plan_coverage(SHAPES["ell"](), "raster", LIMITS, PAD_03).passes[0].path
    lifted = path.lift(BOARD_ORIGIN, BOARD_ROTATION)
    assert isinstance(lifted, ArcLengthPath)
    s = np.linspace(0.0, path.length, 311)
    board = path.position(s)
    expected = BOARD_ORIGIN + board @ BOARD_ROTATION[:, :2].T
    np.testing.assert_allclose(lifted.position(s), expected, atol=1e-12)
    p, v, a = np.empty(3), np.empty(3), np.empty(3)
    for sk in s[::10].tolist():
        lifted.evaluate_into(sk, 0.1, -0.3, p, v, a)
        np.testing.assert_allclose(p, lifted.position(sk), atol=1e-12)
        np.testing.assert_allclose(v, 0.1 * lifted.derivative(sk), atol=1e-12)
        np.testing.assert_allclose(
            a, 0.01 * lifted.second_derivative(sk) - 0.3 * lifted.derivative(sk), atol=1e-12)
    with pytest.raises(QpwipeValueError, match="proper rotation"):
        path.lift(BOARD_ORIGIN, np.diag([1.0, 1.0, -1.0]))


@pytest.mark.parametrize("limits", [MotionLimits(0.15, 0.5), MotionLimits(0.25, 1.5)])
def test_time_law_respects_speed_and_acceleration_at_1khz(limits: MotionLimits) -> None:
    plan = plan_coverage(SHAPES["ell"](), "raster", limits,
                         CoverageSettings(pad_radius_m=0.03, min_turn_radius_m=0.015))
    item = plan.passes[0]
    trajectory = item.trajectory(limits, BOARD_ORIGIN, BOARD_ROTATION, t_start=0.5)
    assert isinstance(trajectory, PathTrajectory)
    dt = 1e-3
    times = np.arange(0.0, trajectory.t_end + 0.5, dt)
    p = np.empty((times.shape[0], 3))
    v = np.empty_like(p)
    a = np.empty_like(p)
    for k, t in enumerate(times.tolist()):
        trajectory.sample_into(t, p[k], v[k], a[k])
    assert np.linalg.norm(v, axis=1).max() <= limits.v_max_m_s * (1 + 1e-9)
    assert np.linalg.norm(a, axis=1).max() <= limits.a_max_m_s2 * (1 + 1e-9)
    # Independent of the reference's own v and a: finite differences of the positions.
    fd_v = np.linalg.norm(np.diff(p, axis=0), axis=1) / dt
    fd_a = np.linalg.norm(np.diff(p, 2, axis=0), axis=1) / dt**2
    assert fd_v.max() <= limits.v_max_m_s * (1 + 1e-6)
    assert fd_a.max() <= limits.a_max_m_s2 * (1 + 1e-3)
    np.testing.assert_allclose(np.diff(p, axis=0) / dt, 0.5 * (v[1:] + v[:-1]), atol=2e-4)
    # At rest at both ends, on the path's ends.
    lifted = item.lifted(BOARD_ORIGIN, BOARD_ROTATION)
    np.testing.assert_allclose(p[0], lifted.position(0.0), atol=1e-12)
    np.testing.assert_allclose(p[-1], lifted.position(item.path.length), atol=1e-12)
    assert np.linalg.norm(v[0]) == 0.0 and np.linalg.norm(v[-1]) == 0.0
    # The array form of PathTrajectory (numpy path evaluation) agrees with the compiled one.
    p_array, v_array, a_array = trajectory.sample(times[::37])
    np.testing.assert_allclose(p_array, p[::37], atol=1e-12)
    np.testing.assert_allclose(v_array, v[::37], atol=1e-12)
    np.testing.assert_allclose(a_array, a[::37], atol=1e-9)
    # It cruises at v_max on the long lines.
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(limits.v_max_m_s)


def test_profile_arrays_match_the_compiled_samples() -> None:
    path = plan_coverage(SHAPES["disc"](), "spiral", LIMITS, PAD_03).passes[0].path
    profile = VelocityLimitedProfile(path, LIMITS)
    t = np.linspace(-0.1, profile.t_f + 0.1, 2001)
    s, ds, dds = profile.sample(t)
    table = np.array([profile.sample_scalar(tk) for tk in t.tolist()])
    np.testing.assert_allclose(table[:, 0], s, atol=1e-12)
    np.testing.assert_allclose(table[:, 1], ds, atol=1e-12)
    np.testing.assert_allclose(table[:, 2], dds, atol=1e-12)
    assert s[-1] == path.length and s[0] == 0.0
    assert np.all(np.diff(s) >= -1e-15)
    # On the spiral's arcs the speed never exceeds sqrt(a_max rho).
    kappa = np.linalg.norm(path.second_derivative(s), axis=1)
    assert np.all(ds * ds * kappa <= LIMITS.a_max_m_s2 * (1 + 1e-9))


def test_a_straight_line_takes_the_trapezoid_time() -> None:
    path = PathBuilder((0.0, 0.0), 0.3).line(0.4).build()
    profile = VelocityLimitedProfile(path, LIMITS)
    # The grid's 2 mm pieces cost a fraction of a millisecond where the speed saturates.
    exact = 0.4 / 0.15 + 0.15 / 0.5
    assert exact * (1 - 1e-12) <= profile.t_f <= exact * (1 + 1e-4)
    assert path_time_lower_bound_s(path, LIMITS, 0.3) == pytest.approx(exact, rel=1e-9)
    short = PathBuilder((0.0, 0.0), 0.0).line(0.01).build()
    triangle = 2 * math.sqrt(0.01 / 0.5)
    assert triangle * (1 - 1e-12) <= VelocityLimitedProfile(short, LIMITS).t_f
    assert VelocityLimitedProfile(short, LIMITS).t_f <= triangle * (1 + 1e-3)


# -- direction, order, transitions ------------------------------------------------------------


def test_thin_rectangle_at_30_degrees_gets_lines_along_30_degrees() -> None:
    mask = InkRectangle((0.0, 0.0), (0.4, 0.05), math.radians(30)).rasterize(CELL)
    plan = plan_coverage(mask, "raster", LIMITS, PAD_03)
    (item,) = plan.passes
    assert item.sweep_direction_rad is not None
    assert math.degrees(item.sweep_direction_rad) == pytest.approx(30.0, abs=1.5)
    long_lines = [seg for seg in item.path.segments
                  if isinstance(seg, LineSegment) and seg.length > 0.2]
    for seg in long_lines:
        heading = math.degrees(math.atan2(seg.direction[1], seg.direction[0])) % 180.0
        assert heading == pytest.approx(30.0, abs=1.5)


def test_wide_rectangle_gets_lines_along_its_long_side() -> None:
    mask = InkRectangle((0.0, 0.0), (0.30, 0.20)).rasterize(CELL)
    (item,) = plan_coverage(mask, "raster", LIMITS).passes
    assert item.sweep_direction_rad == pytest.approx(0.0)


def _zigzag_blobs() -> list[list[BoardPath]]:
    """Six short strokes, listed left, right, left, right...: the order of a scan."""
    variants = []
    for k in range(6):
        x = -0.2 if k % 2 == 0 else 0.2
        y = -0.25 + 0.1 * k
        path = PathBuilder((x - 0.02, y), 0.0).line(0.04).build()
        variants.append([path, path.reversed()])
    return variants


def test_ordering_is_shorter_than_the_input_order() -> None:
    variants = _zigzag_blobs()
    _, kept = order_passes(variants, LIMITS, TransitionCosts(), keep_order=True)
    order, best = order_passes(variants, LIMITS, TransitionCosts())
    assert best < 0.75 * kept
    assert sorted(item for item, _ in order) == list(range(6))
    # The score is the sum of the chosen transitions.
    paths = [variants[i][v] for i, v in order]
    total = sum(transition_between(a.end_point, b.start_point, LIMITS, TransitionCosts()).time_s
                for a, b in itertools.pairwise(paths))
    assert total == pytest.approx(best)


def test_transition_slides_or_lifts_whichever_is_faster() -> None:
    cheap_lift = TransitionCosts(lift_time_s=0.5, travel_speed_m_s=0.5,
                                 travel_acceleration_m_s2=2.0)
    far = transition_between((0.0, 0.0), (0.4, 0.0), LIMITS, cheap_lift)
    near = transition_between((0.0, 0.0), (0.02, 0.0), LIMITS, cheap_lift)
    assert far.kind == "lift" and far.path is None
    assert far.time_s == pytest.approx(0.5 + trapezoid_time_s(0.4, 0.5, 2.0))
    assert near.kind == "slide" and near.path is not None
    assert near.time_s == pytest.approx(trapezoid_time_s(0.02, 0.15, 0.5))
    assert near.path.length == pytest.approx(0.02)


# -- time against the bound, metrics ------------------------------------------------------------


@pytest.mark.parametrize("limits", [MotionLimits(0.1, 0.5), MotionLimits(0.15, 0.5),
                                    MotionLimits(0.25, 0.5), MotionLimits(0.3, 2.0)])
@pytest.mark.slow
def test_rectangle_time_within_1_3_of_the_lower_bound(limits: MotionLimits) -> None:
    mask = InkRectangle((0.0, 0.0), (0.30, 0.20)).rasterize(CELL)
    settings = CoverageSettings(pad_radius_m=PadGeometry().radius_m)
    plan = plan_coverage(mask, "raster", limits, settings)
    planned, bound = plan.planned_time_s(), plan.time_lower_bound_s()
    assert bound <= planned
    assert planned <= 1.3 * bound
    assert ideal_coverage(plan, mask) >= 0.99


def test_lower_bound_counts_one_reversal_per_stroke() -> None:
    # Two 0.3 m lines joined by a 4 cm semicircle: strokes along x of 0.32 m each.
    path = PathBuilder((0.0, 0.0), 0.0).line(0.3).arc(0.02, math.pi).line(0.3).build()
    v, a = LIMITS.v_max_m_s, LIMITS.a_max_m_s2
    expected = 2 * (0.32 / v + v / a)
    assert path_time_lower_bound_s(path, LIMITS, 0.0) == pytest.approx(expected, rel=1e-4)
    assert path_time_lower_bound_s(path, LIMITS) == pytest.approx(path.length / v + v / a)
    assert VelocityLimitedProfile(path, LIMITS).t_f >= expected


@pytest.mark.slow
def test_metrics_of_a_single_stroke() -> None:
    # A 0.2 m stroke with a 2.5 cm pad sweeps a stadium of 0.2 x 0.05 m plus a disc.
    path = PathBuilder((-0.1, 0.0), 0.0).line(0.2).build()
    ink = InkRectangle((0.0, 0.0), (0.1, 0.04)).rasterize(0.001)
    swept = swept_mask([path], ink.grid, 0.025)
    assert swept.area_m2 == pytest.approx(0.2 * 0.05 + math.pi * 0.025**2, rel=0.01)
    assert ideal_coverage([path], ink, 0.025) == 1.0
    assert overwipe([path], ink, 0.025) == pytest.approx(1 - ink.area_m2 / swept.area_m2,
                                                         abs=1e-9)
    assert path_length_m([path]) == pytest.approx(0.2)


def test_settings_errors_name_the_field() -> None:
    with pytest.raises(QpwipeValueError, match="overlap must be in"):
        CoverageSettings(overlap=1.0)
    with pytest.raises(QpwipeValueError, match=r"margin_m .* below the pad radius"):
        CoverageSettings(margin_m=0.03)
    with pytest.raises(QpwipeValueError, match="pattern must be"):
        plan_coverage(SHAPES["disc"](), "circle", LIMITS)
    with pytest.raises(QpwipeValueError, match="leaves the pad's area"):
        plan_coverage(InkRectangle((0.0, 0.0), (0.55, 0.7)).rasterize(0.01), "spiral", LIMITS)
    with pytest.raises(QpwipeValueError, match=r"MotionLimits\.a_max_m_s2 must be > 0"):
        MotionLimits(0.1, 0.0)


@pytest.mark.slow
def test_many_specks_are_all_planned_and_covered() -> None:
    rng = np.random.default_rng(3)
    grid = InkRectangle((0.0, 0.0), (0.6, 0.8)).rasterize(CELL).grid
    centres = rng.uniform([-0.22, -0.32], [0.22, 0.32], size=(40, 2))
    squares = [c + np.array([(-0.004, -0.004), (0.004, -0.004), (0.004, 0.004), (-0.004, 0.004)])
               for c in centres]
    mask = InkPolygons(squares).rasterize(CELL, grid)
    regions = len(mask.regions())
    plan = plan_coverage(mask, "raster", LIMITS)
    assert {p.region for p in plan.passes} == set(range(regions))
    assert ideal_coverage(plan, mask) == 1.0
    # Ordered: far shorter than visiting the specks in scan order.
    variants = [[p.path, p.path.reversed()] for p in plan.passes]
    _, planned = order_passes(variants, LIMITS, TransitionCosts(), keep_order=True)
    by_region = sorted(range(len(variants)), key=lambda k: plan.passes[k].region)
    _, scan = order_passes([variants[k] for k in by_region], LIMITS, TransitionCosts(),
                           keep_order=True)
    assert planned < 0.7 * scan
