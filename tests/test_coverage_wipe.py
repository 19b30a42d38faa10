"""Coverage plans run by the wiping behaviour in MuJoCo: a raster over a rectangle through the
wipe job, and two separate blobs joined by a lift (the pad leaves the board) or a slide."""

from __future__ import annotations

import json

import numpy as np
import pytest

from qpwipe.apps.ink_section import ink_mask
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.apps.wipe.metrics import check_targets, targets_for
from qpwipe.apps.wipe.plan import scenario_plan
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.behaviours import Board, WipingBehaviour, WipingConfig, plan_wipe
from qpwipe.behaviours.coverage import coverage_limits, coverage_settings, transition_costs
from qpwipe.behaviours.phases import NORMAL_ACCELERATION_M_S2
from qpwipe.behaviours.wiping import Phase
from qpwipe.control.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.coverage import TransitionCosts, plan_coverage
from qpwipe.motion.coverage_metrics import overwipe
from qpwipe.motion.ink import BoardGrid, InkPolygons, InkRectangle, label_regions
from qpwipe.motion.paths import CircularPath

FAST_MOVES = {"force_ramp_s": 0.3, "done_hold_s": 0.1, "descend_speed_m_s": 0.03,
              "hover_height_m": 0.01, "approach_velocity_m_s": 0.5,
              "approach_acceleration_m_s2": 2.0}
"""Quicker moves in the air than the defaults (the wiping itself keeps the default limits)."""

RECTANGLE = {
    "task": {"pattern": "raster", **FAST_MOVES},
    "ink": {"shape": "rectangle", "center_m": [0.02, -0.01], "size_m": [0.12, 0.08]},
}


@pytest.fixture(scope="module")
def raster_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("raster")
    scenario = scenario_from_dict(RECTANGLE)
    result = run_wipe(scenario, out_dir=out)
    return scenario, result, out


@pytest.mark.slow
def test_a_raster_over_a_rectangle_meets_the_targets(raster_run) -> None:
    """Coverage >= 0.99 with the default scenario's tracking and force targets over the whole
    wipe (its U-turns included), no contact lost, within the limits, and the rectangle clean
    within 1.3 times the plan's lower bound on its time."""
    _, result, _ = raster_run
    m = result.metrics
    assert m["completed"], m["fault_reason"]
    missed = {k: m[k] for k, ok in check_targets(m, targets_for(10.0)).items() if not ok}
    assert not missed, missed
    assert m["coverage"] >= 0.99
    assert m["tracking_rms_mm"] <= 1.0 and m["tracking_max_mm"] <= 3.0
    assert m["force_rms_error_n"] <= 1.0 and m["contact_lost_ms"] == 0.0
    plan = result.behaviour.plan
    assert plan is not None and plan.pattern == "raster"
    assert m["plan_time_lower_bound_s"] == pytest.approx(plan.time_lower_bound_s())
    assert 0.0 < m["time_to_clean_s"] <= 1.3 * m["plan_time_lower_bound_s"]
    assert m["path_length_m"] == pytest.approx(plan.contact_length_m, rel=1e-12)
    # the phases of one pass: a raster cell of a rectangle is a single boustrophedon, the
    # board probed first (at points of the raster's lines)
    phases = [p for p, _ in sorted(result.behaviour.phase_starts.items(), key=lambda i: i[1])]
    assert phases == ["APPROACH", "PROBE", "DESCEND", "WIPE", "RETRACT", "RETURN", "DONE"]
    assert m["board_estimate"]["error"]["tilt_deg"] < 0.1


@pytest.mark.slow
def test_the_simulator_and_the_planner_count_the_same_cells(raster_run) -> None:
    scenario, result, out = raster_run
    log = np.load(out / "log.npz")
    mask = ink_mask(scenario.ink, scenario.scene.pad.radius_m)
    np.testing.assert_array_equal(log["ink_cells_xy"], mask.cell_centers())
    # 0.12 x 0.08 m from its corner in 5 mm cells: 24 x 16 cell centres inside
    assert result.metrics["ink_cells"] == mask.n_cells == 24 * 16
    # the run's swept area is the plan's (the pad follows the path to a fraction of a mm)
    assert result.metrics["overwipe"] == pytest.approx(overwipe(result.behaviour.plan, mask),
                                                       abs=0.02)


@pytest.mark.slow
def test_the_run_writes_the_cleaning_figures(raster_run) -> None:
    _, _, out = raster_run
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("ink_cells", "coverage", "time_to_clean_s", "path_length_m", "overwipe",
                "plan_time_lower_bound_s", "planned_time_s", "pattern"):
        assert metrics[key] is not None, key
    assert (out / "top_view.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_scenario_plan_is_the_behaviours() -> None:
    scenario = scenario_from_dict(RECTANGLE)
    plan = scenario_plan(scenario)
    assert plan is not None
    assert plan.limits == coverage_limits(scenario.task)
    assert plan.costs == transition_costs(scenario.task)
    assert scenario_plan(scenario_from_dict({})) is None  # the circle: no plan


# -- two blobs ------------------------------------------------------------------------------


def _two_blobs():
    square = np.array([(-0.02, -0.02), (0.02, -0.02), (0.02, 0.02), (-0.02, 0.02)])
    grid = BoardGrid.board((0.6, 0.8), 0.005)
    left, right = square + np.array([-0.08, 0.0]), square + np.array([0.08, 0.03])
    return InkPolygons([left, right]).rasterize(0.005, grid)


def _run_blobs(kind: str, monkeypatch):
    """The two blobs planned with lifts free (always lift) or dear (always slide), run in
    MuJoCo with every planning constructor counted after the warm-up."""
    import qpwipe.behaviours.phases
    import qpwipe.motion.path_timing
    import qpwipe.motion.profiles
    import qpwipe.motion.trajectory

    mask = _two_blobs()
    # the two blobs' passes lie on one line, which cannot show the board's tilt about it: no
    # probes (the told board is the simulator's)
    config = WipingConfig(pattern="raster", retract_distance_m=0.02, probe_points=0,
                          **FAST_MOVES)
    costs = TransitionCosts(lift_time_s=0.0 if kind == "lift" else 1e3)
    plan = plan_coverage(mask, "raster", coverage_limits(config), coverage_settings(config),
                         costs)
    assert [t.kind for t in plan.transitions] == [kind]
    backend = MujocoBackend(SceneConfig(ink_mask=mask))
    behaviour = WipingBehaviour(Controller(), Board(), config, plan=plan)
    state = backend.read()
    behaviour.warm_up(state)
    built: list[str] = []
    for owner in (qpwipe.motion.trajectory.PathTrajectory,
                  qpwipe.motion.profiles.TrapezoidalProfile,
                  qpwipe.motion.path_timing.VelocityLimitedProfile,
                  qpwipe.behaviours.phases.PoseSegment, qpwipe.behaviours.phases.Stroke):
        original = owner.__init__

        def wrapper(*args, _original=original, _name=owner.__name__, **kwargs):
            built.append(_name)
            return _original(*args, **kwargs)

        monkeypatch.setattr(owner, "__init__", wrapper)
    rows = []
    for _ in range(15_000):
        behaviour.step(state)
        backend.write(behaviour.command)
        rows.append((state.t, int(behaviour.phase), behaviour.measured_force_n,
                     state.pad_normal_force_n, behaviour.controller.terms.position[2]))
        state = backend.read()
        if behaviour.done or behaviour.fault_reason is not None:
            break
    return mask, plan, behaviour, backend, np.array(rows), built


def _spans(phase: np.ndarray, value: int) -> list[tuple[int, int]]:
    """[first, last] row of each run of ``value``."""
    on = np.concatenate(([False], phase == value, [False]))
    edges = np.flatnonzero(np.diff(on.astype(int)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@pytest.mark.slow
def test_a_lift_leaves_the_board_between_two_blobs_and_wipes_the_second(monkeypatch) -> None:
    mask, plan, behaviour, backend, rows, built = _run_blobs("lift", monkeypatch)
    assert behaviour.done, behaviour.fault_reason
    assert built == []  # every move planned when the behaviour was built
    t, phase, measured, true_force, z = rows.T
    starts = [text[6:] for _, text in behaviour.events if text.startswith("enter ")]
    assert starts == ["APPROACH", "DESCEND", "WIPE", "RETRACT", "APPROACH", "DESCEND", "WIPE",
                      "RETRACT", "RETURN", "DONE"]
    (_, first_end), (second_start, _) = _spans(phase, int(Phase.WIPE))
    between = slice(first_end + 1, second_start)
    cfg = behaviour.config
    # the pad leaves the board: the measured force below the release threshold, no contact
    # force at all, the tool up by the retract distance
    assert np.count_nonzero(measured[between] < cfg.release_threshold_n) > 500
    assert np.count_nonzero(true_force[between] == 0.0) > 500
    assert z[between].max() - behaviour.board.point[2] >= 0.95 * cfg.retract_distance_m
    assert behaviour.contact_lost_cycles == 0
    # each blob wiped whole: the first before the lift, the second once the pad, off the
    # board, came down on it (the simulator wipes from 1 N, before contact is declared at 5 N)
    wiped_t = backend.ink.first_wiped_t()  # row-major over the grid, as the mask's cells
    labels = label_regions(mask.mask)[0][mask.mask] - 1  # each cell's region index
    second = plan.passes[1].region
    off_board = t[between][true_force[between] == 0.0]
    assert np.all(np.isfinite(wiped_t))
    assert np.all(wiped_t[labels == second] > off_board.max())
    assert np.all(wiped_t[labels != second] <= t[first_end])


@pytest.mark.slow
def test_a_slide_stays_in_contact_between_two_blobs(monkeypatch) -> None:
    _, _, behaviour, backend, rows, built = _run_blobs("slide", monkeypatch)
    assert behaviour.done, behaviour.fault_reason
    assert built == []
    t, phase, measured, _, _ = rows.T
    ((first, _),) = _spans(phase, int(Phase.WIPE))  # one contact from start to end
    settled = t >= t[first] + behaviour.config.force_ramp_s
    in_wipe = (phase == int(Phase.WIPE)) & settled
    assert measured[in_wipe].min() > behaviour.config.contact_lost_threshold_n
    assert behaviour.contact_lost_cycles == 0
    assert backend.coverage == 1.0
    assert behaviour.pass_index == 1


# -- the API --------------------------------------------------------------------------------


def test_the_plan_argument_is_checked() -> None:
    mask = InkRectangle((0.0, 0.0), (0.1, 0.05)).rasterize(0.005)
    plan = plan_wipe(mask, WipingConfig(pattern="raster"))
    controller = Controller()
    with pytest.raises(QpwipeValueError, match="needs a coverage plan"):
        WipingBehaviour(controller, Board(), WipingConfig(pattern="spiral"))
    with pytest.raises(QpwipeValueError, match="not both"):
        WipingBehaviour(controller, Board(), path=CircularPath(Board().point, 0.1), plan=plan)
    with pytest.raises(QpwipeValueError, match="must be a CoveragePlan"):
        WipingBehaviour(controller, Board(), plan="raster")  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="'raster' and 'spiral'"):
        plan_wipe(mask, WipingConfig())
    # one raster line over a 5 cm wide strip: probes along it cannot find the tilt about it
    with pytest.raises(QpwipeValueError, match=r"within 10\.0 mm of a line .* probe_points = 0"):
        WipingBehaviour(controller, Board(), WipingConfig(pattern="raster"), plan=plan)
    behaviour = WipingBehaviour(controller, Board(), WipingConfig(pattern="raster",
                                                                  probe_points=0), plan=plan)
    assert len(behaviour.passes) == len(plan.passes)
    assert len(behaviour.links) == len(plan.passes) - 1
    # the first stroke starts at the plan's first point, in the base frame
    start = np.array([*plan.passes[0].path.start_point, 0.0]) + Board().point
    np.testing.assert_allclose(behaviour.touch_point, start, atol=1e-12)


def test_a_lift_costs_the_tasks_moves() -> None:
    """The fixed part of a lift: unload, lift, descend and settle, each as the behaviour plans
    it (the normal moves' trapezoids, closed form)."""
    config = WipingConfig(force_ramp_s=0.4, retract_distance_m=0.05, retract_speed_m_s=0.05,
                          hover_height_m=0.0002, descend_speed_m_s=0.01)
    a = NORMAL_ACCELERATION_M_S2
    lift = 0.05 / 0.05 + 0.05 / a  # cruising: 0.05 m > v^2/a
    descend = 2.0 * np.sqrt(0.0002 / a)  # too short to reach 0.01 m/s
    costs = transition_costs(config)
    assert costs.lift_time_s == pytest.approx(0.8 + lift + descend, rel=1e-12)
    assert (costs.travel_speed_m_s, costs.travel_acceleration_m_s2) == (0.2, 0.5)
