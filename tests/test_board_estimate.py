"""A board that is not where the robot was told: the plane from touches against closed forms,
the probes in real MuJoCo runs against the simulator's board, a whole shortened wipe on a board
15 mm higher and tilted 5 deg, a board out of reach faulting, the estimate's refusals, nothing
planned on a transition's cycle, and the scenario's [board] section."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.apps.scenario import (
    BoardConfig,
    Scenario,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.behaviours.board import Board, board_moved_to, plane_offset, tilted_board
from qpwipe.behaviours.phases import PoseSegment
from qpwipe.behaviours.probing import choose_probe_points, fit_plane, plane_coefficients
from qpwipe.behaviours.sinks import make_sink
from qpwipe.behaviours.wiping import Phase, WipingBehaviour, WipingConfig
from qpwipe.cli import main as cli_main
from qpwipe.control.controller import Controller
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.motion import CircularPath, RectilinearPath, TrapezoidalProfile

TOLD = Board((0.5, 0.0, 0.02))
PAD_RADIUS_M = 0.025


def _rotation(tx_deg: float, ty_deg: float) -> np.ndarray:
    """``Rx(tx) Ry(ty)``: a board turned about its y axis, then about the base x axis."""
    return pin.exp3(np.array([math.radians(tx_deg), 0.0, 0.0])) @ pin.exp3(
        np.array([0.0, math.radians(ty_deg), 0.0]))


def _board(dz_mm: float, tx_deg: float, ty_deg: float) -> Board:
    R = _rotation(tx_deg, ty_deg)
    return Board((0.5, 0.0, 0.02 + dz_mm * 1e-3), tuple(tuple(r) for r in R.tolist()))


# ------------------------------------------------------------------ the plane, closed forms
@pytest.mark.parametrize(("dz_mm", "tx_deg", "ty_deg"),
                         [(0.0, 0.0, 0.0), (15.0, 5.0, 0.0), (-12.0, -3.0, 4.0)])
def test_the_plane_of_pad_centres_on_a_rim_is_the_board(dz_mm, tx_deg, ty_deg) -> None:
    """Pad centres held parallel to the told board touch a tilted board with the rim, r
    tan(theta) above it along the told normal: the fit gives the board's normal and height
    (plane_offset) to rounding."""
    real = _board(dz_mm, tx_deg, ty_deg)
    n = real.normal
    xy = np.array([[0.1, 0.0], [-0.1, 0.02], [0.0, 0.1], [0.03, -0.08]])
    contacts = []
    tan = math.tan(math.acos(float(n @ TOLD.normal)))
    for x, y in xy:
        # the real surface under the told point (x, y) along the told normal, then r tan up
        p = np.array([0.5 + x, y, 0.0])
        p[2] = real.point[2] - (n[:2] @ (p[:2] - real.point[:2])) / n[2]
        contacts.append(p + PAD_RADIUS_M * tan * TOLD.normal)
    estimate = fit_plane(TOLD, np.array(contacts), PAD_RADIUS_M)
    true = plane_offset(TOLD, real)
    found = estimate.offset
    assert found.height_m == pytest.approx(true.height_m, abs=1e-12)
    assert found.height_m == pytest.approx(dz_mm * 1e-3, abs=1e-12)  # tilted about its centre
    assert float(estimate.board.normal @ n) == pytest.approx(1.0, abs=1e-14)
    assert found.tilt_x_rad == pytest.approx(math.radians(tx_deg), abs=1e-12)
    assert found.tilt_y_rad == pytest.approx(math.radians(ty_deg), abs=1e-12)
    assert estimate.residual_m < 1e-12
    assert estimate.rim_offset_m == pytest.approx(PAD_RADIUS_M * math.sin(found.tilt_rad),
                                                  abs=1e-15)
    # the estimated board is the told one carried onto the plane: its origin on the told normal
    np.testing.assert_allclose(estimate.board.point[:2], TOLD.point[:2], atol=1e-15)


def test_the_float_least_squares_is_numpys(rng) -> None:
    xs, ys = rng.uniform(-0.1, 0.1, 6).tolist(), rng.uniform(-0.1, 0.1, 6).tolist()
    hs = (0.003 + 0.05 * np.array(xs) - 0.02 * np.array(ys) + rng.normal(0, 1e-4, 6)).tolist()
    A = np.column_stack([np.ones(6), xs, ys])
    expected = np.linalg.lstsq(A, hs, rcond=None)[0]
    np.testing.assert_allclose(plane_coefficients(xs, ys, hs, 6), expected, rtol=0, atol=1e-14)
    residual = fit_plane(TOLD, np.column_stack([np.array(xs) + 0.5, ys, np.array(hs) + 0.02]),
                         0.0).residual_m
    rms = math.sqrt(np.mean((A @ expected - hs) ** 2)) / math.hypot(1.0, *expected[1:])
    assert residual == pytest.approx(rms, rel=1e-9)


def test_plane_offset_and_tilted_board_against_closed_forms() -> None:
    real = _board(7.0, 2.0, -3.0)
    off = plane_offset(TOLD, real)
    assert (off.height_m, off.tilt_x_rad, off.tilt_y_rad) == pytest.approx(
        (7e-3, math.radians(2.0), math.radians(-3.0)), abs=1e-14)
    n = real.normal
    assert off.tilt_rad == pytest.approx(math.acos(n[2]), abs=1e-14)
    carried = tilted_board(TOLD, 2.0 * n, 7e-3)  # any length of normal
    np.testing.assert_allclose(carried.normal, n, atol=1e-15)
    np.testing.assert_allclose(carried.point, [0.5, 0.0, 0.027], atol=1e-15)
    # the smallest turn: the told x axis stays in the plane of the told x and the normals
    R = carried.R
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    axis = np.cross(TOLD.normal, n)
    np.testing.assert_allclose(R @ TOLD.R.T @ axis, axis, atol=1e-15)
    with pytest.raises(QpwipeValueError, match="quarter turn"):
        tilted_board(TOLD, (1.0, 0.0, -0.1), 0.0)


def test_a_path_carried_with_the_board_keeps_its_shape_and_arc_length() -> None:
    real = _board(10.0, 4.0, 1.0)
    line = RectilinearPath((0.45, -0.03, 0.02), (0.56, 0.05, 0.02))
    moved = board_moved_to(TOLD, real, line)
    assert moved.length == pytest.approx(line.length, rel=1e-15)
    s = np.linspace(0.0, line.length, 7)
    assert np.max(np.abs(real.height(moved.position(s)))) < 1e-15
    d = np.linalg.norm(np.diff(moved.position(s), axis=0), axis=1)
    np.testing.assert_allclose(d, np.diff(s), rtol=1e-12)
    np.testing.assert_allclose(moved.position(0.0), real.point + real.R @ TOLD.R.T @ (
        line.start - TOLD.point), atol=1e-15)


# ------------------------------------------------------------------ probes and moves
def test_probes_on_the_circle_span_it_and_end_at_its_start() -> None:
    circle = CircularPath((0.5, 0.0, 0.02), 0.1)
    law = TrapezoidalProfile(0.0, 2 * circle.length, 10.0)
    points = choose_probe_points(circle, law, 3)
    start = circle.position(0.0)
    np.testing.assert_allclose(points[-1], start, atol=1e-15)
    np.testing.assert_allclose(points[0], 2 * np.array([0.5, 0.0, 0.02]) - start, atol=1e-12)
    # the third: the farthest from the diameter through the first two, a quarter lap away
    assert abs(points[1][1]) == pytest.approx(0.1, abs=1e-3)
    four = choose_probe_points(circle, law, 4)
    assert len({tuple(p.round(6)) for p in four}) == 4
    line = RectilinearPath((0.4, 0.0, 0.02), (0.6, 0.01, 0.02))
    with pytest.raises(QpwipeValueError, match="probe_points = 0 trusts the told board"):
        choose_probe_points(line, TrapezoidalProfile(0.0, line.length, 2.0), 3)
    with pytest.raises(QpwipeValueError, match="at least 3 probes"):
        choose_probe_points(circle, law, 2)


def test_a_segment_started_with_moved_ends_runs_straight_between_them(robot) -> None:
    R = robot.tool_pose(robot.q_home).rotation
    start, end = np.array([0.4, 0.0, 0.05]), np.array([0.5, 0.1, 0.07])
    move = PoseSegment(start, end, R, R, 0.2, 0.5, 0.0)
    shift_start, shift_end = np.array([0.0, 0.0, -0.004]), np.array([0.001, 0.0, 0.012])
    move.start_at(1.0, shift_start, shift_end)
    a0, b0 = start + shift_start, end + shift_end
    out = [np.zeros(3) for _ in range(3)] + [np.zeros((3, 3)), np.zeros(3), np.zeros(3)]
    times = np.linspace(1.0, move.t_end, 41)
    positions, velocities = [], []
    for t in times:
        move.sample(t, *out)
        positions.append(out[0].copy())
        velocities.append(out[1].copy())
        u = (out[0] - a0) @ (b0 - a0) / ((b0 - a0) @ (b0 - a0))
        np.testing.assert_allclose(out[0], a0 + u * (b0 - a0), atol=1e-15)  # on the line
    np.testing.assert_allclose(positions[0], a0, atol=1e-15)
    np.testing.assert_allclose(positions[-1], b0, atol=1e-15)
    np.testing.assert_allclose(move.end_point, b0, atol=1e-15)
    # the velocity is the derivative of the position (central differences)
    h = 1e-6
    for t in times[1:-1:5]:
        move.sample(t + h, *out)
        p_plus = out[0].copy()
        move.sample(t - h, *out)
        p_minus = out[0].copy()
        move.sample(t, *out)
        np.testing.assert_allclose(out[1], (p_plus - p_minus) / (2 * h), atol=1e-7)
    move.start_at(2.0)  # as planned again
    move.sample(2.0, *out)
    np.testing.assert_allclose(out[0], start, atol=1e-15)


def test_a_sink_takes_a_new_board_only_when_not_pressing(robot) -> None:
    from qpwipe.baselines.impedance import ImpedanceController

    tilted = _board(0.0, 3.0, 0.0)
    for controller in (Controller(robot), ImpedanceController(robot)):
        sink = make_sink(controller, TOLD.R)
        assert sink.tool_position is controller.terms.position
        sink.use_board(tilted.R)
        sink.press(5.0)
        with pytest.raises(QpwipeValueError, match="the sink is pressing"):
            sink.use_board(TOLD.R)
        if isinstance(controller, Controller):  # the new board's normal is pressed along
            np.testing.assert_allclose(controller.force.normal, tilted.normal, atol=1e-15)
            np.testing.assert_allclose(controller.tracking.selection_rotation, tilted.R,
                                       atol=1e-15)
        sink.release()


# ------------------------------------------------------------------ on a spring board
def _plane_env(board: Board, bump: tuple[float, float, float] | None = None):
    """A spring board (20 kN/m, mu = 0.3) through ``board``, touched at the tool point; with
    ``bump`` ``(x, y, height)`` [m] a 3 cm square raised ``height`` around ``(x, y)``."""
    n, o = board.normal, board.point

    def wrench(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        w = np.zeros(6)
        p = tool.translation
        depth = float(n @ (o - p))
        if bump is not None and abs(p[0] - bump[0]) < 0.015 and abs(p[1] - bump[1]) < 0.015:
            depth += bump[2]
        if depth > 0.0:
            normal = max(20_000.0 * depth - 80.0 * float(n @ twist[:3]), 0.0)
            sliding = twist[:3] - float(n @ twist[:3]) * n
            w[:3] = normal * n - 0.3 * normal * sliding / np.sqrt(sliding @ sliding + 1e-6)
        return w

    return wrench


SHORT = WipingConfig(laps=1, lap_duration_s=2.0, force_ramp_s=0.3, done_hold_s=0.2,
                     approach_velocity_m_s=0.3, approach_acceleration_m_s2=1.0,
                     radius_m=0.06)


def _run_until(behaviour: WipingBehaviour, plant, stop, max_cycles: int = 30_000):
    state = plant.read()
    for _ in range(max_cycles):
        behaviour.step(state)
        plant.write(behaviour.command)
        state = plant.read()
        if stop(behaviour) or behaviour.done or behaviour.phase is Phase.FAULT:
            return state
    return state


@pytest.mark.slow
def test_probes_off_their_plane_or_a_tilt_beyond_the_plan_fault(robot) -> None:
    """Four probes in a square, the last on a 6 mm bump: the touches are about 6/4 = 1.5 mm
    (RMS) off their plane (numpy's least squares on the touches), a fault. (A bump under an
    earlier probe tilts the plane the later moves are planned over, and a move in the air runs
    into the board: the missing-force guard ends that one.) Then a board tilted 4 deg with
    moves planned for 2.9 deg: a fault naming the tilt. Both before any stroke, the controller
    left out of contact."""
    four = dataclasses.replace(SHORT, probe_points=4)
    behaviour = WipingBehaviour(Controller(robot), TOLD, four)
    bump_at = behaviour.probing.points[3]
    plant = PinocchioBackend(robot, environment=_plane_env(TOLD, (bump_at[0], bump_at[1],
                                                                  0.006)), substeps=4)
    _run_until(behaviour, plant, lambda b: False)
    assert behaviour.phase is Phase.FAULT
    c = behaviour.probing.contacts
    A = np.column_stack([np.ones(4), c[:, :2]])
    fit = np.linalg.lstsq(A, c[:, 2], rcond=None)[0]
    rms = math.sqrt(np.mean((A @ fit - c[:, 2]) ** 2)) / math.hypot(1.0, *fit[1:])
    assert rms == pytest.approx(1.5e-3, abs=0.1e-3)
    assert f"the probes are {rms * 1e3:.2f} mm (RMS) off their plane" in (
        behaviour.fault_reason or "")
    assert behaviour.probing.count == 4 and behaviour.board_estimate is None
    assert not behaviour.controller.in_contact

    low_tilt = dataclasses.replace(SHORT, probe_max_tilt_rad=0.05)
    behaviour = WipingBehaviour(Controller(robot), TOLD, low_tilt)
    plant = PinocchioBackend(robot, environment=_plane_env(_board(0.0, 4.0, 0.0)), substeps=4)
    _run_until(behaviour, plant, lambda b: False)
    assert behaviour.phase is Phase.FAULT
    reason = behaviour.fault_reason or ""
    assert reason.startswith("board estimate: tilted ") and "from the told board" in reason
    assert float(reason.split()[3]) == pytest.approx(4.0, abs=0.05)
    assert reason.endswith("more than probe_max_tilt_rad = 2.86 deg")
    assert not behaviour.controller.in_contact


@pytest.mark.slow
def test_the_probed_stroke_is_planned_off_the_transitions_a_piece_a_cycle(robot,
                                                                          monkeypatch) -> None:
    """Warmed up, a probing run builds trajectories and a contact switch only on cycles of
    PROBE after the last touch, never on a cycle that changes phase or records an event, and
    at most one trajectory per cycle; from DESCEND on, nothing. The reference is continuous
    where the planned pieces take over (the move to the stroke, the descent)."""
    import qpwipe.control.controller
    import qpwipe.motion.trajectory

    real = _board(6.0, 0.0, 0.0)  # horizontal: the spring touches at the tool point
    behaviour = WipingBehaviour(Controller(robot), TOLD, SHORT)
    plant = PinocchioBackend(robot, environment=_plane_env(real), substeps=4)
    behaviour.warm_up(plant.read())
    built: list[str] = []

    def counting(owner: object, name: str) -> None:
        original = getattr(owner, name)

        def wrapper(*args: object, **kwargs: object) -> object:
            built.append(name)
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, wrapper)

    counting(qpwipe.motion.trajectory.PathTrajectory, "__init__")
    counting(qpwipe.control.controller.Controller, "contact_switch")
    per_cycle, phases, events, references = [], [], [], []
    state = plant.read()
    for _ in range(40_000):
        before = len(built)
        behaviour.step(state)
        per_cycle.append(built[before:])
        phases.append(behaviour.phase)
        events.append(len(behaviour.events))
        references.append(behaviour.reference_position.copy())
        plant.write(behaviour.command)
        state = plant.read()
        if behaviour.done or behaviour.phase is Phase.FAULT:
            break
    assert behaviour.done, behaviour.fault_reason
    texts = [text for _, text in behaviour.events]
    last_touch = events.index(texts.index(next(t for t in texts if t.startswith("probe 3"))) + 1)
    planning = [k for k, names in enumerate(per_cycle) if names]
    assert planning, "the probed stroke was planned somewhere"
    assert sorted(n for k in planning for n in per_cycle[k]) == sorted(
        ["contact_switch"] + ["__init__"] * 5)  # stroke, descent, lift-off, home, to the stroke
    for k in planning:
        assert phases[k] is Phase.PROBE and k > last_touch
        assert phases[k - 1] is Phase.PROBE and events[k] in (events[k - 1], events[k - 1] + 1)
        assert len(per_cycle[k]) == 1
    steps = np.linalg.norm(np.diff(np.array(references), axis=0), axis=1)
    assert steps.max() < 1e-3  # m per cycle: no jump anywhere, the touches included
    estimate = behaviour.board_estimate
    assert estimate is not None
    assert estimate.offset.height_m == pytest.approx(0.006 - 5.0 / 20_000.0, abs=2e-4)
    assert estimate.offset.tilt_rad < math.radians(0.1)


# ------------------------------------------------------------------ in MuJoCo
@pytest.mark.parametrize(("dz_mm", "tx_deg", "ty_deg"),
                         [(15.0, 0.0, 0.0), (-15.0, 5.0, 0.0), (0.0, 0.0, -5.0),
                          (10.0, -3.5355, 3.5355)])
@pytest.mark.slow
def test_the_probes_find_the_simulated_board(robot, dz_mm, tx_deg, ty_deg) -> None:
    """The default task's probes on a MuJoCo board off the told one: the estimate is within
    1 mm (the felt's compression at 5 N, 0.3 mm, and the rim) and 0.15 deg of the simulator's
    board, and the stroke's descent then touches it within 0.5 mm of the estimated plane."""
    real = _board(dz_mm, tx_deg, ty_deg)
    backend = MujocoBackend(SceneConfig(board_center=tuple(real.point),
                                        board_rotation=real.rotation, robot_meshes=False))
    behaviour = WipingBehaviour(Controller(robot), TOLD, WipingConfig())
    touched: list[np.ndarray] = []

    def stop(b: WipingBehaviour) -> bool:
        if b.phase is Phase.WIPE and not touched:
            touched.append(b.controller.terms.position.copy())
        return bool(touched)

    try:
        _run_until(behaviour, backend, stop, max_cycles=15_000)
    finally:
        backend.close()
    assert touched, behaviour.fault_reason
    estimate = behaviour.board_estimate
    assert estimate is not None
    found, true = estimate.offset, plane_offset(TOLD, real)
    assert abs(found.height_m - true.height_m) < 1e-3
    assert math.degrees(math.acos(min(1.0, float(estimate.board.normal @ real.normal)))) < 0.15
    assert abs(math.degrees(found.tilt_x_rad - true.tilt_x_rad)) < 0.15
    assert abs(math.degrees(found.tilt_y_rad - true.tilt_y_rad)) < 0.15
    assert abs(float(estimate.board.height(touched[0]))) < 0.5e-3
    np.testing.assert_allclose(behaviour.normal, estimate.board.normal)


def _scene(dz_mm: float, tx_deg: float, ty_deg: float) -> dict:
    real = _board(dz_mm, tx_deg, ty_deg)
    return {"board_center": list(real.point), "board_rotation": real.R.tolist(),
            "robot_meshes": False}


@pytest.mark.slow
def test_a_short_wipe_on_a_board_15_mm_higher_and_tilted_5_deg_meets_the_targets(tmp_path
                                                                                 ) -> None:
    scenario = scenario_from_dict({
        "task": {"laps": 1, "lap_duration_s": 4.0, "force_ramp_s": 0.3, "done_hold_s": 0.2},
        "scene": _scene(15.0, 5.0, 0.0),
    })
    assert scenario.board == BoardConfig()  # the robot is told the default board
    result = run_wipe(scenario, out_dir=tmp_path, figures=False)
    m = result.metrics
    assert m["completed"], m["fault_reason"]
    assert all(m["targets_met"].values()), {k: m[k] for k, ok in m["targets_met"].items()
                                             if not ok}
    estimate = m["board_estimate"]
    assert estimate["true"]["height_mm"] == pytest.approx(15.0, abs=1e-9)
    assert estimate["true"]["tilt_x_deg"] == pytest.approx(5.0, abs=1e-9)
    assert abs(estimate["error"]["height_mm"]) < 1.0
    assert estimate["error"]["tilt_deg"] < 0.15
    assert estimate["estimated"]["tilt_deg"] == pytest.approx(5.0, abs=0.15)
    assert len(estimate["probes_m"]) == 3 and len(estimate["planning_us"]) == 9
    # the tracking error is the real board's in-plane one, recomputed from the log
    log = np.load(tmp_path / "log.npz")
    np.testing.assert_allclose(log["board_center"], [0.5, 0.0, 0.035])
    np.testing.assert_allclose(log["told_board_center"], [0.5, 0.0, 0.02])
    n = log["board_rotation"][:, 2]
    wipe = log["phase"] == int(Phase.WIPE)
    err = log["p_des"][wipe] - log["p_act"][wipe]
    in_plane = np.linalg.norm(err - np.outer(err @ n, n), axis=1)
    assert m["tracking_rms_mm"] == pytest.approx(np.sqrt(np.mean(in_plane**2)) * 1e3, rel=1e-9)


@pytest.mark.slow
def test_a_board_40_mm_lower_than_told_faults_with_no_contact(tmp_path) -> None:
    scenario = scenario_from_dict({"task": {"laps": 1, "lap_duration_s": 2.0},
                                   "scene": _scene(-40.0, 0.0, 0.0)})
    result = run_wipe(scenario, out_dir=tmp_path, figures=False)
    m = result.metrics
    assert not m["completed"]
    assert "no contact: probe 1 descended past where the board can be" in m["fault_reason"]
    assert m["board_estimate"] is None
    assert m["limit_violations"] == 0 and m["solver_failures"] == 0
    log = np.load(tmp_path / "log.npz")
    fault = log["phase"] == int(Phase.FAULT)
    assert fault.any() and np.all(log["safe"][fault])  # the safe hold from the fault on
    assert np.max(np.abs(log["f_meas"])) < 1e-9  # it never touched anything


# ------------------------------------------------------------------ the scenario
def test_the_told_and_the_real_board_round_trip_through_print_config(tmp_path, capsys) -> None:
    assert cli_main(["wipe", "--print-config"]) == 0
    text = capsys.readouterr().out
    assert "\n[board]\ncenter = [0.5, 0.0, 0.02]\n" in text
    path = tmp_path / "default.toml"
    path.write_text(text)
    default = load_scenario(path)
    assert default == Scenario() == scenario_from_dict({})
    assert default.scene.board_center == default.board.center
    assert default.scene.board_rotation == default.board.rotation
    # a board told and a board real apart survive a round trip
    apart = scenario_from_dict({"board": {"center": [0.5, 0.01, 0.03]},
                                "scene": _scene(15.0, 5.0, 0.0)})
    path.write_text(scenario_to_toml(apart))
    again = load_scenario(path)
    assert again.board == apart.board and again.board.center == (0.5, 0.01, 0.03)
    assert again.scene.board_center == apart.scene.board_center
    assert again.scene.board_center == pytest.approx((0.5, 0.0, 0.035), abs=1e-15)
    # SceneConfig re-orthonormalises every matrix it is given: the last bit may move
    np.testing.assert_allclose(again.scene.board_rotation, apart.scene.board_rotation,
                               rtol=0, atol=1e-16)
    # [board] alone moves the simulated board with it
    moved = scenario_from_dict({"board": {"center": [0.45, 0.0, 0.05],
                                          "rotation": _rotation(10.0, 0.0).tolist()}})
    assert moved.scene.board_center == moved.board.center == (0.45, 0.0, 0.05)
    np.testing.assert_allclose(moved.scene.board_rotation, moved.board.rotation, atol=1e-15)
    with pytest.raises(ConfigError, match=r"board\.rotation: rotation must be a proper rotation"):
        scenario_from_dict({"board": {"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}})
    with pytest.raises(ConfigError, match=r"board\.centre: unknown key; valid keys of \[board\]"):
        scenario_from_dict({"board": {"centre": [0.5, 0.0, 0.02]}})
    with pytest.raises(ConfigError, match=r"task\.probe_points"):
        scenario_from_dict({"task": {"probe_points": 2}})
