"""The wiping state machine on a Pinocchio plant with a spring board (no simulator artefacts).

The board here is where the behaviour is told it is, and the tests run without probes
(``probe_points = 0``) unless they say otherwise; tests/test_board_estimate.py finds boards
that are not where they were told."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.baselines.impedance import ImpedanceConfig, ImpedanceController
from qpwipe.behaviours.wiping import Board, Phase, WipingBehaviour, WipingConfig
from qpwipe.control.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import RobotModel

BOARD_Z = 0.02


def _board_env(stiffness: float = 20_000.0, mu: float = 0.3, z: float = BOARD_Z):
    def wrench(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        w = np.zeros(6)
        depth = z - tool.translation[2]
        if depth > 0.0:
            normal = max(stiffness * depth - 80.0 * twist[2], 0.0)
            w[2] = normal
            w[:2] = -mu * normal * twist[:2] / np.sqrt(twist[:2] @ twist[:2] + 1e-6)
        return w

    return wrench


SHORT = WipingConfig(
    laps=1,
    lap_duration_s=2.0,
    hover_height_m=0.02,
    descend_speed_m_s=0.02,
    force_ramp_s=0.3,
    retract_distance_m=0.03,
    done_hold_s=0.2,
    approach_velocity_m_s=0.3,
    approach_acceleration_m_s2=1.0,
    probe_points=0,
)


def _run(behaviour: WipingBehaviour, plant: PinocchioBackend, max_cycles: int = 20_000):
    state = plant.read()
    phases, forces, errors = [], [], []
    limits = behaviour.limits
    prev = np.zeros(7)
    for _ in range(max_cycles):
        behaviour.step(state)
        cmd = behaviour.command
        # hard limits on every cycle
        assert np.all(np.abs(cmd.tau_total) <= limits.tau_max + 1e-9)
        assert np.all(np.abs(cmd.tau_without_gravity - prev) <= 1.0 + 1e-9)
        prev = cmd.tau_without_gravity.copy()
        plant.write(cmd)
        state = plant.read()
        phases.append(int(behaviour.phase))
        forces.append(behaviour.measured_force_n)
        if behaviour.phase is Phase.WIPE:
            e = behaviour.reference_position - behaviour.controller.terms.position
            errors.append(np.hypot(e[0], e[1]))
        if behaviour.done or behaviour.phase is Phase.FAULT:
            break
    return np.array(phases), np.array(forces), np.array(errors)


@pytest.mark.slow
@pytest.mark.parametrize("probes", [0, 3])
def test_the_phases_happen_in_order_and_the_circle_is_tracked(robot, probes) -> None:
    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    config = dataclasses.replace(SHORT, probe_points=probes)
    behaviour = WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), config)
    phases, forces, errors = _run(behaviour, plant, max_cycles=40_000)
    assert behaviour.done, behaviour.fault_reason
    order = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert order == [
        Phase.APPROACH,
        *([Phase.PROBE] if probes else []),
        Phase.DESCEND,
        Phase.WIPE,
        Phase.RETRACT,
        Phase.RETURN,
        Phase.DONE,
    ]
    assert list(behaviour.phase_starts) == [Phase(p).name for p in order]
    wipe = phases == Phase.WIPE
    ramp_end = np.argmax(wipe) + int(SHORT.force_ramp_s * 1000)
    steady = forces[ramp_end:][phases[ramp_end:] == Phase.WIPE]
    assert np.mean(steady) == pytest.approx(SHORT.wipe_force_n, abs=0.3)
    assert np.std(steady) < 1.0
    assert np.max(errors) < 3e-3 and np.sqrt(np.mean(errors**2)) < 1e-3
    assert behaviour.contact_lost_cycles == 0
    # contact declared at the seed's threshold without a spike
    contact_force = forces[np.argmax(wipe)]
    assert SHORT.contact_threshold_n <= contact_force < SHORT.contact_threshold_n + 2.0
    assert np.max(forces[:ramp_end]) < 15.0
    # ends at home
    home = robot.tool_pose(robot.q_home).translation
    np.testing.assert_allclose(behaviour.controller.terms.position, home, atol=2e-3)


@pytest.mark.slow
def test_no_board_where_expected_faults_and_holds(robot) -> None:
    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, environment=_board_env(z=-0.2), substeps=2)
    behaviour = WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), SHORT)
    _run(behaviour, plant)
    assert behaviour.phase is Phase.FAULT
    assert "no contact" in (behaviour.fault_reason or "")
    # the safe hold keeps being computed after the fault
    state = plant.read()
    behaviour.step(state)
    assert behaviour.command.safe


def test_limit_breach_faults(robot) -> None:
    ctrl = Controller(robot)
    behaviour = WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), SHORT)
    plant = PinocchioBackend(robot)
    state = plant.read()
    state.dq[3] = robot.limits.dq_max[3] + 0.1
    behaviour.step(state)
    assert behaviour.phase is Phase.FAULT
    assert "joint 4 velocity" in (behaviour.fault_reason or "")
    assert behaviour.command.safe


@pytest.mark.slow
def test_impedance_baseline_runs_the_same_behaviour() -> None:
    # The seed's controller on the seed's robot. On the FR3 in this plant (rigid bodies, no rotor
    # inertia) its rotational damping, 2 sqrt(30) = 11 N m s/rad about the tool axis, is more
    # than the bare FR3 wrist (M_77 = 0.0019 kg m^2) can take from a damper held over 1 ms
    # (stable below 2 M_77 / T = 3.8 N m s/rad): it would fault in the approach.
    robot = RobotModel(robot="panda")
    imp = ImpedanceController(
        robot, ImpedanceConfig(translational_stiffness=400.0, rotational_stiffness=30.0)
    )
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    # the impedance approach is slower to press: allow a deeper descent
    cfg = dataclasses.replace(SHORT, descend_depth_m=0.05, approach_velocity_m_s=0.2,
                              approach_acceleration_m_s2=0.5)
    behaviour = WipingBehaviour(imp, Board((0.5, 0.0, BOARD_Z)), cfg)
    phases, _, _ = _run(behaviour, plant, max_cycles=40_000)
    assert Phase.WIPE in set(phases.tolist())
    assert behaviour.phase in (Phase.DONE, Phase.RETURN, Phase.RETRACT) or behaviour.done


def test_bad_task_configuration_raises_naming_the_field() -> None:
    with pytest.raises(QpwipeValueError, match="radius_m"):
        WipingConfig(radius_m=0.0)
    with pytest.raises(QpwipeValueError, match="laps"):
        WipingConfig(laps=0)
    with pytest.raises(QpwipeValueError, match="contact_lost_threshold_n"):
        WipingConfig(contact_lost_threshold_n=20.0, wipe_force_n=10.0)


@pytest.mark.slow
def test_warm_up_changes_nothing_the_behaviour_does(robot) -> None:
    """Warmed up before its first cycle, the wiping task commands the same torques, cycle for
    cycle, through approach, descent, contact and wiping, as without the warm-up."""
    plain = WipingBehaviour(Controller(robot), Board((0.5, 0.0, BOARD_Z)), SHORT)
    warmed = WipingBehaviour(Controller(robot), Board((0.5, 0.0, BOARD_Z)), SHORT)
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    state = plant.read()
    warmed.warm_up(state)
    assert warmed.phase is plain.phase and warmed.events == [] and warmed.phase_starts == {}
    assert warmed.controller.diagnostics.cycle == 0
    worst = 0.0
    for k in range(3000):
        plain.step(state)
        warmed.step(state)
        worst = max(worst, float(np.abs(warmed.command.tau_total - plain.command.tau_total).max()))
        plant.write(plain.command)
        state = plant.read()
        if k == 1500:  # once started (a second loop run), the warm-up does nothing
            controller = warmed.controller
            controller.warm_up = lambda *a, **kw: pytest.fail("warm-up after the start")
            warmed.warm_up(state)
            del controller.warm_up
    assert plain.phase is Phase.WIPE and warmed.phase is Phase.WIPE
    assert warmed.events == plain.events
    assert worst < 1e-6  # N m


def test_impedance_warm_up_is_harmless(robot) -> None:
    imp = ImpedanceController(robot)
    behaviour = WipingBehaviour(imp, Board((0.5, 0.0, BOARD_Z)), SHORT)
    plant = PinocchioBackend(robot)
    behaviour.warm_up(plant.read())
    behaviour.step(plant.read())
    assert behaviour.phase is Phase.APPROACH and np.all(np.isfinite(behaviour.command.tau_total))


@pytest.mark.slow
def test_transitions_start_motions_planned_in_advance(robot, monkeypatch) -> None:
    """Warmed up, the behaviour builds no trajectory, time law or contact switch, nor checks a
    rotation, on any cycle, the first included: every transition starts a motion planned
    beforehand (the approach in the warm-up). The reference is continuous at the lift-off,
    and the run still completes."""
    import qpwipe.control.controller
    import qpwipe.control.tasks.tracking
    import qpwipe.motion.profiles
    import qpwipe.motion.trajectory

    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    behaviour = WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), SHORT)
    behaviour.warm_up(plant.read())
    built: list[str] = []

    def counting(owner: object, name: str) -> None:
        original = getattr(owner, name)

        def wrapper(*args: object, **kwargs: object) -> object:
            built.append(name)
            return original(*args, **kwargs)

        monkeypatch.setattr(owner, name, wrapper)

    counting(qpwipe.motion.trajectory.PathTrajectory, "__init__")
    counting(qpwipe.motion.profiles.TrapezoidalProfile, "__init__")
    counting(qpwipe.control.controller.Controller, "contact_switch")
    counting(qpwipe.control.controller, "check_rotation")
    counting(qpwipe.control.tasks.tracking, "check_rotation")
    references = []
    event_counts = []
    for _ in range(20_000):
        state = plant.read()
        behaviour.step(state)
        plant.write(behaviour.command)
        references.append(behaviour.reference_position.copy())
        event_counts.append(len(behaviour.events))
        if behaviour.done or behaviour.phase is Phase.FAULT:
            break
    assert behaviour.done, behaviour.fault_reason
    assert built == []
    texts = [text for _, text in behaviour.events]
    assert texts.index("enter RETRACT") < texts.index("unloaded: lifting off") < texts.index(
        "enter RETURN")
    lift_off = event_counts.index(texts.index("unloaded: lifting off") + 1)
    step = np.linalg.norm(references[lift_off] - references[lift_off - 1])
    assert step < 1e-12  # m: the lift-off starts where the unloading held the tool
    # and the unloading holds the tool where the circle ended (the planned end point)
    wipe_end = event_counts.index(texts.index("enter RETRACT") + 1)
    step = np.linalg.norm(references[wipe_end + 1] - references[wipe_end])
    assert step < 1e-12


def test_the_first_cycle_starts_the_warm_ups_approach_only_if_the_arm_has_not_moved(
        robot) -> None:
    """The approach planned in the warm-up starts at the warm-up's tool pose; the first cycle
    keeps it when no joint moved more than APPROACH_REUSE_RAD since, and plans from its own
    pose otherwise, so the reference never starts away from the tool."""
    from qpwipe.behaviours.wiping import APPROACH_REUSE_RAD

    at_warm_up = PinocchioBackend(robot).read()
    for shift, reused in ((0.0, True), (0.5 * APPROACH_REUSE_RAD, True),
                          (2.0 * APPROACH_REUSE_RAD, False), (0.01, False)):
        behaviour = WipingBehaviour(Controller(robot), Board((0.5, 0.0, BOARD_Z)), SHORT)
        behaviour.warm_up(at_warm_up)
        first = at_warm_up.copy()
        first.q[1] += shift
        first.t += 0.004
        behaviour.step(first)
        tool = robot.tool_pose(first.q).translation
        planned_from = robot.tool_pose(at_warm_up.q).translation
        expected = planned_from if reused else tool
        np.testing.assert_allclose(behaviour.reference_position, expected, rtol=0, atol=1e-12)
        assert np.linalg.norm(behaviour.reference_position - tool) < 1.5 * APPROACH_REUSE_RAD
        assert behaviour.phase_starts["APPROACH"] == first.t


@pytest.mark.parametrize("kind", ["qp", "impedance"])
def test_a_bad_first_state_is_named_before_anything_is_planned_from_it(robot, kind) -> None:
    """A state of the wrong shape, or with NaN, on the warm-up or the first cycle raises the
    controller's InvalidStateError naming the field (not an error from the planning): the
    warm-up changes nothing, the first cycle faults the task."""
    from qpwipe.errors import InvalidStateError

    def make() -> WipingBehaviour:
        ctrl = Controller(robot) if kind == "qp" else ImpedanceController(robot)
        return WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), SHORT)

    good = PinocchioBackend(robot).read()
    short = good.copy()
    short.q = np.zeros(6)
    nan = good.copy()
    nan.dq[2] = np.nan
    for bad, message in ((short, r"q: must be an array of shape \(7,\)"),
                         (nan, "dq: must be finite")):
        behaviour = make()
        with pytest.raises(InvalidStateError, match=message):
            behaviour.warm_up(bad)
        assert behaviour.events == [] and behaviour._planned_approach is None
        behaviour.warm_up(good)  # still usable
        behaviour.step(good)
        assert behaviour.phase is Phase.APPROACH
        behaviour = make()
        with pytest.raises(InvalidStateError, match=message):
            behaviour.step(bad)
        assert behaviour.phase is Phase.FAULT
        assert "state rejected" in (behaviour.fault_reason or "")


@pytest.mark.slow
def test_a_fault_while_wiping_leaves_contact_mode(robot) -> None:
    """A fault during WIPE releases the contact: the controller tracks all six axes again, so
    a later task on the same controller does not start with its normal axis released."""
    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    behaviour = WipingBehaviour(ctrl, Board((0.5, 0.0, BOARD_Z)), SHORT)
    state = plant.read()
    for _ in range(20_000):
        behaviour.step(state)
        plant.write(behaviour.command)
        state = plant.read()
        if behaviour.phase is Phase.WIPE and ctrl.in_contact:
            break
    assert behaviour.phase is Phase.WIPE and ctrl.in_contact
    state.dq[2] = robot.limits.dq_max[2] + 0.1
    behaviour.step(state)
    assert behaviour.phase is Phase.FAULT and "joint 3 velocity" in (behaviour.fault_reason or "")
    assert not ctrl.in_contact
    np.testing.assert_array_equal(ctrl.tracking.axis_weights, np.ones(6))
    assert behaviour.command.safe


def test_a_board_that_is_not_a_rotation_is_refused_when_the_task_is_built(robot) -> None:
    skewed = Board((0.5, 0.0, BOARD_Z), ((1.0, 0.2, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)))
    for ctrl in (Controller(robot), ImpedanceController(robot)):
        with pytest.raises(QpwipeValueError, match="board_rotation must be a rotation matrix"):
            WipingBehaviour(ctrl, skewed, SHORT)


def test_a_planned_segment_refuses_a_bad_start_time_and_does_not_move(robot) -> None:
    behaviour = WipingBehaviour(Controller(robot), Board((0.5, 0.0, BOARD_Z)), SHORT)
    descend = behaviour.passes[0].descent.segment
    before = (descend.t_start, descend.t_end, descend.trajectory.t_start)
    with pytest.raises(QpwipeValueError, match="t_start must be finite"):
        descend.start_at(float("nan"))
    assert (descend.t_start, descend.t_end, descend.trajectory.t_start) == before


def test_the_behaviour_is_a_behaviour_and_its_guard_a_guard(robot) -> None:
    from qpwipe.behaviours.base import Behaviour, Guard

    behaviour = WipingBehaviour(Controller(robot), Board((0.5, 0.0, BOARD_Z)), SHORT)
    assert isinstance(behaviour, Behaviour)
    assert all(isinstance(guard, Guard) for guard in behaviour.guards)
    assert len(behaviour.passes) == 1


@pytest.mark.slow
def test_the_default_path_time_law_and_force_given_explicitly_change_nothing(robot) -> None:
    """The config's circle, the seed's trapezoid and the contact ramp passed as objects give
    the default task's references and forces bit for bit, cycle for cycle, through the whole
    run, and its torques to rounding (two controllers of the same settings differ by up to
    about 1e-13 N m: their arrays' memory alignment changes the rounding of vectorised
    sums)."""
    from qpwipe.behaviours.phases import ContactRamp
    from qpwipe.motion import CircularPath, TrapezoidalProfile

    board = Board((0.5, 0.0, BOARD_Z))
    circle = CircularPath(board.project(np.array(SHORT.circle_center)), SHORT.radius_m)
    given = WipingBehaviour(
        Controller(robot), board, SHORT, path=circle,
        time_law=TrapezoidalProfile(0.0, circle.length * SHORT.laps, SHORT.wipe_duration_s),
        force_profile=ContactRamp(SHORT.wipe_force_n, SHORT.force_ramp_s),
    )
    default = WipingBehaviour(Controller(robot), board, SHORT)
    plant = PinocchioBackend(robot, environment=_board_env(), substeps=4)
    state = plant.read()
    worst = 0.0
    for _ in range(20_000):
        default.step(state)
        given.step(state)
        worst = max(worst, float(np.abs(given.command.tau_total
                                        - default.command.tau_total).max()))
        for mine, theirs in zip(given.reference, default.reference, strict=True):
            np.testing.assert_array_equal(mine, theirs)
        assert given.desired_force_n == default.desired_force_n
        plant.write(default.command)
        state = plant.read()
        if default.done or default.phase is Phase.FAULT:
            break
    assert default.done and given.done, (default.fault_reason, given.fault_reason)
    assert given.events == default.events
    assert worst < 1e-9  # N m


def _tilted_board_env(board: Board, stiffness: float = 20_000.0, mu: float = 0.3):
    n, o = board.normal, board.point

    def wrench(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        w = np.zeros(6)
        depth = float(n @ (o - tool.translation))
        if depth > 0.0:
            normal = max(stiffness * depth - 80.0 * float(n @ twist[:3]), 0.0)
            sliding = twist[:3] - float(n @ twist[:3]) * n
            w[:3] = normal * n - mu * normal * sliding / np.sqrt(sliding @ sliding + 1e-6)
        return w

    return wrench


@pytest.mark.slow
def test_a_custom_path_in_the_board_frame_with_a_custom_force_on_a_tilted_board(robot) -> None:
    """An open path (a line in board coordinates) on a board tilted 0.2 rad, pressed with a
    force rising along the path from 8 to 12 N after the seed's ramp: every WIPE cycle asks
    the profile's force for the time since contact and the time law's arc length, the
    measured force follows it, the path is tracked in the board plane, and the stroke ends at
    the path's end mapped to the base frame."""
    from qpwipe.behaviours.phases import ContactRamp
    from qpwipe.motion import RectilinearPath

    R = pin.exp3(np.array([0.0, 0.2, 0.0]))
    board = Board((0.5, 0.0, 0.05), tuple(tuple(row) for row in R.tolist()))
    line = RectilinearPath((-0.06, -0.04, 0.0), (0.06, 0.05, 0.0))  # board frame
    ramp = ContactRamp(8.0, SHORT.force_ramp_s)
    asked: list[tuple[float, float, float]] = []

    def rising(t_s: float, s_m: float, contact_force_n: float) -> float:
        asked.append((t_s, s_m, contact_force_n))
        return ramp(t_s, s_m, contact_force_n) + 4.0 * s_m / line.length

    behaviour = WipingBehaviour(Controller(robot), board, SHORT, path=line, path_frame="board",
                                force_profile=rising)
    plant = PinocchioBackend(robot, environment=_tilted_board_env(board), substeps=4)
    state = plant.read()
    law = behaviour.time_law
    wipe_cycles, errors, force_errors, ends = 0, [], [], []
    for _ in range(20_000):
        wiping = behaviour.phase is Phase.WIPE
        behaviour.step(state)
        if wiping and behaviour.phase is Phase.RETRACT:  # the stroke's last cycle
            ends.append(behaviour.reference_position.copy())
        if behaviour.phase is Phase.WIPE:
            wipe_cycles += 1
            t_contact = behaviour.phase_starts["WIPE"]
            s = law.sample(state.t - (t_contact + SHORT.force_ramp_s))[0]
            assert asked[-1] == (state.t - t_contact, s, asked[0][2])
            expected = ramp(state.t - t_contact, s, asked[0][2]) + 4.0 * s / line.length
            assert behaviour.desired_force_n == expected
            e = behaviour.reference_position - behaviour.controller.terms.position
            errors.append(np.linalg.norm(e - (e @ board.normal) * board.normal))
            if state.t > t_contact + SHORT.force_ramp_s:
                force_errors.append(behaviour.desired_force_n - behaviour.measured_force_n)
        plant.write(behaviour.command)
        state = plant.read()
        if behaviour.done or behaviour.phase is Phase.FAULT:
            break
    assert behaviour.done, behaviour.fault_reason
    assert len(asked) == wipe_cycles + 1 > 1000  # the stroke's last cycle enters RETRACT
    errors_m = np.array(errors)
    assert errors_m.max() < 3e-3 and np.sqrt(np.mean(errors_m**2)) < 1e-3
    assert np.sqrt(np.mean(np.square(force_errors))) < 1.0
    assert behaviour.contact_lost_cycles == 0
    assert len(ends) == 1
    np.testing.assert_allclose(ends[0], board.R @ line.end + board.point, atol=1e-12)
    np.testing.assert_allclose(behaviour.touch_point, board.R @ line.start + board.point,
                               atol=1e-15)


def test_bad_paths_time_laws_and_force_profiles_are_refused_naming_them(robot) -> None:
    from qpwipe.motion import RectilinearPath

    board = Board((0.5, 0.0, BOARD_Z))
    ctrl = Controller(robot)
    line = RectilinearPath((-0.05, 0.0, 0.0), (0.05, 0.0, 0.0))
    two_laps = dataclasses.replace(SHORT, laps=2)
    with pytest.raises(QpwipeValueError, match="laps = 2: a path that is not periodic"):
        WipingBehaviour(ctrl, board, two_laps, path=line, path_frame="board")
    with pytest.raises(QpwipeValueError, match=r"off the board plane.*path_frame='board'"):
        WipingBehaviour(ctrl, board, SHORT, path=line)  # board coordinates read as base ones
    with pytest.raises(QpwipeValueError, match="path_frame must be 'base' or 'board'"):
        WipingBehaviour(ctrl, board, SHORT, path=line, path_frame="tool")  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="path must be an ArcLengthPath"):
        WipingBehaviour(ctrl, board, SHORT, path=[0.0, 1.0])  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="time_law must be a time law"):
        WipingBehaviour(ctrl, board, SHORT, time_law=2.0)  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="force_profile must be a function"):
        WipingBehaviour(ctrl, board, SHORT, force_profile=10.0)  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="unsupported controller type object"):
        WipingBehaviour(object(), board, SHORT)  # type: ignore[arg-type]
