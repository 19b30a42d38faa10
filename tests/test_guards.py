"""The guards a moving task runs (qpwipe/behaviours/guards.py), on issue 17's table.

Each guard's check against states made by hand (a closed form for its value), then real
MuJoCo runs: a force reading stuck at 0 while the pad pushes on the board, a contact
threshold above what the board gives, a board higher than told met by the approach, a push
off the path, a joint driven to its velocity limit; and the runs that must not fault (the
default scenario, the figure eight, a high-friction board), each guard's value kept well
inside its bound. The crossing times and forces are measured independently of what the guards
read: the tool position by Pinocchio's forward kinematics of each state (the controller has
its own compiled kinematics), the force as the pad's true normal force in MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from qpwipe.backends.base import Backend
from qpwipe.backends.mujoco.backend import MujocoBackend, SimRobotState
from qpwipe.backends.mujoco.config import ForceSensorConfig, SceneConfig
from qpwipe.baselines.impedance import ImpedanceController
from qpwipe.behaviours import Board, ContactRamp, ScalarPath, WipingBehaviour, WipingConfig
from qpwipe.behaviours.guards import (
    ForceLimitGuard,
    LimitGuard,
    MissingForceGuard,
    TrackingGuard,
    VelocityGuard,
)
from qpwipe.behaviours.wiping import Phase
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.errors import QpwipeValueError
from qpwipe.realtime.loop import ControlLoop, LoopConfig
from qpwipe.robot.state import RobotState, TorqueCommand

BOARD = Board((0.5, 0.0, 0.02))
"""The board the behaviour is told of: the default scene's."""

QUICK = {"laps": 1, "lap_duration_s": 2.0, "hover_height_m": 0.01,
         "approach_velocity_m_s": 0.4, "approach_acceleration_m_s2": 1.5}
"""A shorter task than the default (one 2 s lap, 1 cm of hover), its descent unchanged
(1 cm/s, as in the issue's runs)."""


def _state(q: np.ndarray | None = None, dq: np.ndarray | None = None,
           f_ext: np.ndarray | None = None) -> RobotState:
    return RobotState(t=0.0, q=np.zeros(7) if q is None else q,
                      dq=np.zeros(7) if dq is None else dq,
                      f_ext=np.zeros(6) if f_ext is None else f_ext)


# ------------------------------------------------------------------ the checks, by hand

def test_the_tracking_guard_faults_just_beyond_its_bound_naming_value_and_bound() -> None:
    error = np.zeros(6)
    guard = TrackingGuard(error, 0.02)
    error[:3] = (0.012, -0.016, 0.0)  # 20 mm: at the bound
    error[3:] = 1.0  # the orientation part is not the position error
    assert guard.check(_state()) is None
    error[2] = 1e-3  # sqrt(20^2 + 1) = 20.025 mm
    reason = guard.check(_state())
    assert reason is not None and reason.startswith("tracking guard")
    assert "20.0 mm" in reason and "guard_tracking_error_m" in reason


def test_the_force_guard_reads_the_pressing_force_along_the_told_normal() -> None:
    normal = np.array([0.0, 0.6, 0.8])
    guard = ForceLimitGuard(normal, 60.0)
    f = np.zeros(6)
    f[:3] = -60.0 * normal  # pressing 60 N: at the bound
    f[3:] = 500.0  # moments do not count
    assert guard.check(_state(f_ext=f)) is None
    f[:3] += np.array([40.0, 0.0, 0.0])  # a tangential force does not press
    assert guard.check(_state(f_ext=f)) is None
    f[:3] = -60.5 * normal
    reason = guard.check(_state(f_ext=f))
    assert reason is not None and reason.startswith("force guard")
    assert "60.5 N" in reason and "max_force_n 60.0 N" in reason


def test_the_velocity_guard_faults_at_its_margin_below_the_limit(robot) -> None:
    limits = robot.limits
    guard = VelocityGuard(limits, 0.03)
    dq = 0.97 * limits.dq_max.copy()
    dq[3] = -dq[3]
    assert guard.check(_state(q=robot.q_home.copy(), dq=dq)) is None
    dq[3] *= 1.0 + 1e-6
    reason = guard.check(_state(q=robot.q_home.copy(), dq=dq))
    assert reason is not None and reason.startswith("velocity guard: joint 4")
    assert f"{dq[3]:+.4f} rad/s" in reason and "97 %" in reason
    assert LimitGuard(limits).check(_state(q=robot.q_home.copy(), dq=dq)) is None


def test_the_missing_force_guard_needs_both_depths_and_no_force() -> None:
    """Past the told board by ``p`` and ahead of the tool by ``a`` (along the normal), a
    guard of bound ``d`` faults when ``min(p, a) > d`` and the pressing force is below the
    floor: a board lower than told (the tool follows the reference) and a force that is
    there both pass."""
    reference, error = np.zeros(3), np.zeros(6)
    guard = MissingForceGuard(reference, error, BOARD, 0.5e-3, 5.0)
    n = BOARD.normal
    f = np.zeros(6)

    def place(past_board_m: float, ahead_of_tool_m: float) -> None:
        reference[:] = BOARD.point - past_board_m * n
        error[:3] = -ahead_of_tool_m * n  # p_ref - p: the reference below the tool

    place(0.02, 0.0001)  # 2 cm past the told board, following: a lower board
    assert guard.check(_state(f_ext=f)) is None
    place(0.0004, 0.003)  # held back, but not yet 0.5 mm past the told board
    assert guard.check(_state(f_ext=f)) is None
    place(0.0006, 0.0006)
    reason = guard.check(_state(f_ext=f))
    assert reason is not None and reason.startswith("missing-force guard")
    assert "0.60 mm" in reason and "0.50 mm bound" in reason and "0.00 N measured" in reason
    f[:3] = -5.0 * n  # the contact threshold is measured: a force is there
    assert guard.check(_state(f_ext=f)) is None
    f[:] = 0.0
    guard.set_board(Board((0.5, 0.0, 0.02 - 0.001)))  # probed 1 mm lower than told
    assert guard.check(_state(f_ext=f)) is None
    guard.set_board(BOARD)
    assert guard.check(_state(f_ext=f)) is not None


def test_the_guard_settings_are_scenario_keys_checked_on_load() -> None:
    from qpwipe.apps.scenario import scenario_from_dict, scenario_to_toml
    from qpwipe.errors import ConfigError

    text = scenario_to_toml()
    for line in ("guard_tracking_error_m = 0.02", "guard_missing_force_depth_m = 0.0005",
                 "guard_velocity_margin = 0.03"):
        assert line in text
    for key, bad in (("guard_tracking_error_m", 0.0), ("guard_missing_force_depth_m", -1e-3),
                     ("guard_velocity_margin", 1.0), ("guard_velocity_margin", math.nan)):
        with pytest.raises(ConfigError, match=f"task.{key}"):
            scenario_from_dict({"task": {key: bad}})
    with pytest.raises(QpwipeValueError, match="guard_velocity_margin"):
        WipingConfig(guard_velocity_margin=-0.1)


def test_the_behaviour_builds_its_guards_from_its_config_and_its_controller(robot) -> None:
    cfg = WipingConfig(guard_tracking_error_m=0.03, guard_missing_force_depth_m=1e-3,
                       guard_velocity_margin=0.1, contact_threshold_n=4.0)
    qp = WipingBehaviour(Controller(robot, ControllerConfig(max_force_n=45.0)), BOARD, cfg)
    kinds = {type(guard): guard for guard in qp.guards}
    assert set(kinds) == {LimitGuard, VelocityGuard, ForceLimitGuard, TrackingGuard,
                          MissingForceGuard}
    assert kinds[ForceLimitGuard].max_force_n == 45.0
    assert kinds[TrackingGuard].bound_m == 0.03
    missing = kinds[MissingForceGuard]
    assert (missing.depth_m, missing.force_floor_n) == (1e-3, 4.0)
    np.testing.assert_allclose(kinds[VelocityGuard].bound, 0.9 * robot.limits.dq_max)
    # the impedance law lags an equilibrium by design: no tracking-based guards
    impedance = WipingBehaviour(ImpedanceController(robot), BOARD, cfg)
    assert {type(g) for g in impedance.guards} == {LimitGuard, VelocityGuard, ForceLimitGuard}


def test_the_tracking_error_the_guards_read_is_the_last_steps_and_zero_before(robot) -> None:
    backend = MujocoBackend(SceneConfig(robot_meshes=False))
    try:
        behaviour = WipingBehaviour(Controller(robot), BOARD, WipingConfig(**QUICK))
        state = backend.read()
        behaviour.warm_up(state)
        error = behaviour.sink.tracking_error
        assert not np.any(error)  # nothing for the guards before the first step
        for _ in range(300):  # into the approach, moving
            behaviour.step(state)
            reference = behaviour.reference_position.copy()
            tool = robot.tool_pose(state.q).translation  # Pinocchio's, not the controller's
            backend.write(behaviour.command)
            state = backend.read()
        np.testing.assert_allclose(error[:3], reference - tool, atol=1e-9)
        assert np.linalg.norm(backend.read().dq) > 0.1
    finally:
        backend.close()


# ------------------------------------------------------------------ runs in MuJoCo

class ZeroForceReading(Backend):
    """A real :class:`MujocoBackend` whose force reading is broken: ``f_ext`` of every state
    it reads is zero; the physics, the true pad force (``pad_normal_force_n``) and every
    other field are the simulator's."""

    def __init__(self, inner: MujocoBackend) -> None:
        self.inner = inner
        self.torque_convention = inner.torque_convention
        self.paces_itself = inner.paces_itself
        self.period_s = inner.period_s

    def read(self) -> SimRobotState:
        state = self.inner.read()
        state.f_ext[:] = 0.0
        return state

    def write(self, command: TorqueCommand) -> None:
        self.inner.write(command)

    # the simulator's two halves of a write, so that the loop's hook sees the state its
    # command answers (see qpwipe.backends.base)
    def submit(self, command: TorqueCommand) -> None:
        self.inner.submit(command)

    def advance(self) -> None:
        self.inner.advance()

    def reset(self, q: np.ndarray | None = None) -> SimRobotState:
        self.inner.reset(q)
        return self.read()

    def close(self) -> None:
        self.inner.close()


@dataclass
class Run:
    """What a guarded run did, cycle by cycle: the reference, the tool (Pinocchio's forward
    kinematics of the state), the pad's true and measured forces, the velocities, the
    safe-hold flags."""

    behaviour: WipingBehaviour
    t: list[float] = field(default_factory=list)
    reference: list[np.ndarray] = field(default_factory=list)
    tool: list[np.ndarray] = field(default_factory=list)
    true_force: list[float] = field(default_factory=list)
    measured_force: list[float] = field(default_factory=list)
    dq: list[np.ndarray] = field(default_factory=list)
    safe: list[bool] = field(default_factory=list)

    @property
    def fault_t(self) -> float:
        return next(t for t, text in self.behaviour.events if text.startswith("fault: "))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.array(getattr(self, name)) for name in
                ("t", "reference", "tool", "true_force", "measured_force", "dq", "safe")}


def guarded_run(behaviour: WipingBehaviour, backend: Backend, sim: MujocoBackend,
                max_s: float, hold_s: float = 0.3, each_cycle=None) -> Run:
    """Run ``behaviour`` on ``backend`` (``sim`` its simulator) through the control loop until
    it is done, ``hold_s`` after a fault, or ``max_s`` of simulated time, recording every
    cycle (:class:`Run`)."""
    run = Run(behaviour)

    def hook(cycle: int, state: RobotState, command: TorqueCommand) -> None:
        run.t.append(state.t)
        run.reference.append(behaviour.reference_position.copy())
        run.tool.append(behaviour.sink.robot.tool_pose(state.q).translation)
        run.true_force.append(sim.read().pad_normal_force_n)
        run.measured_force.append(behaviour.measured_force_n)
        run.dq.append(state.dq.copy())
        run.safe.append(command.safe)
        if each_cycle is not None:
            each_cycle(state)

    def should_stop() -> bool:
        if behaviour.done:
            return True
        return behaviour.fault_reason is not None and run.t[-1] >= run.fault_t + hold_s

    try:
        ControlLoop(behaviour, backend, LoopConfig(realtime=False), on_cycle=hook).run(
            max_cycles=round(max_s / backend.period_s), should_stop=should_stop)
    finally:
        backend.close()
    return run


def blocked_depth_m(run: Run, board: Board) -> np.ndarray:
    """Per cycle: how far the reference is past the told board and past the tool along the
    normal, the smaller of the two [m]."""
    a, n = run.arrays(), board.normal
    past_board = (board.point - a["reference"]) @ n
    past_tool = (a["tool"] - a["reference"]) @ n
    return np.minimum(past_board, past_tool)


@pytest.mark.slow
@pytest.mark.parametrize("solref", [(0.2, 0.25), (0.6, 0.25)], ids=["felt", "9x-softer"])
def test_a_force_reading_stuck_at_zero_faults_within_50_ms_of_the_bound_below_15_n(
        robot, solref) -> None:
    """Issue 17: "a force reading that stays at 0 while the pad pushes on a board: pushed up
    to 115 N". The pad reaches the board, the reading says 0 N; once the reference is
    ``guard_missing_force_depth_m`` past the told board and the tool, the task faults within
    50 ms (1 ms here), the pad's true force peaks below 1.5 times the wipe force (13.7 N on
    the default felt, 10.2 N on a board 9 times softer; 196 N without the guard, before the
    descent's own 3 cm miss), and the arm holds: every command after the fault is the safe
    hold, which brakes the arm and lets the pad come off the load (below the contact
    threshold from 50 ms after the fault, at rest and off the board 0.6 s after it)."""
    sim = MujocoBackend(SceneConfig(robot_meshes=False, contact_solref=solref))
    cfg = WipingConfig(**QUICK)
    behaviour = WipingBehaviour(Controller(robot), BOARD, cfg)
    run = guarded_run(behaviour, ZeroForceReading(sim), sim, max_s=6.0, hold_s=0.65)
    reason = behaviour.fault_reason
    assert reason is not None and reason.startswith("missing-force guard"), reason
    a = run.arrays()
    assert not np.any(a["measured_force"])  # the reading really was broken
    crossed = blocked_depth_m(run, BOARD) > cfg.guard_missing_force_depth_m
    assert np.any(crossed)
    t_cross = a["t"][np.argmax(crossed)]
    t_fault = run.fault_t
    assert 0.0 <= t_fault - t_cross <= 0.050
    assert a["true_force"].max() <= 1.5 * cfg.wipe_force_n
    after = a["t"] >= t_fault
    assert np.all(a["safe"][after]) and not np.any(a["safe"][~after])
    assert a["t"][-1] >= t_fault + 0.64
    assert a["true_force"][a["t"] >= t_fault + 0.05].max() < cfg.contact_threshold_n
    last = a["t"] >= t_fault + 0.6
    assert a["true_force"][last].max() < 0.5
    assert np.abs(a["dq"][last]).max() < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("threshold_n", [100.0, 50.0])
def test_a_contact_threshold_the_board_never_gives_ends_without_pressing_hard(
        robot, threshold_n) -> None:
    """Issue 17: ``contact_threshold_n = 100`` pressed to 99.9 N, ``50`` to 56 N. The load
    check refuses such a file; a config that got past it (set here behind the dataclass's
    back) meets the missing-force guard instead: the reference goes past the board while
    the measured force stays under the threshold, and the descent ends at about 14 N."""
    sim = MujocoBackend(SceneConfig(robot_meshes=False))
    cfg = WipingConfig(**QUICK)
    object.__setattr__(cfg, "contact_threshold_n", threshold_n)
    behaviour = WipingBehaviour(Controller(robot), BOARD, cfg)
    run = guarded_run(behaviour, sim, sim, max_s=6.0)
    reason = behaviour.fault_reason
    assert reason is not None and reason.startswith("missing-force guard"), reason
    assert f"below the {threshold_n} N contact threshold" in reason
    a = run.arrays()
    assert a["true_force"].max() <= 1.5 * cfg.wipe_force_n
    assert np.all(a["safe"][a["t"] >= run.fault_t])


@pytest.mark.parametrize("sensor", [
    ForceSensorConfig(),
    ForceSensorConfig(force_noise_std_n=0.5, torque_noise_std_nm=0.05, cutoff_hz=50.0, seed=7),
], ids=["exact", "noisy-50Hz"])
@pytest.mark.slow
def test_a_force_above_max_force_faults_within_a_few_ms(robot, sensor) -> None:
    """The board is 4 cm higher than told: the approach (30 mm above the told surface) runs
    into it, where nothing but the guards watches the force. The force guard faults on the
    cycle the measured force first exceeds ``max_force_n`` (60 N), and within 5 ms of the
    true force exceeding it (the 50 Hz filter's lag)."""
    sim = MujocoBackend(SceneConfig(board_center=(0.5, 0.0, 0.06), robot_meshes=False),
                        sensor)
    behaviour = WipingBehaviour(Controller(robot), BOARD, WipingConfig(laps=1))
    max_force = behaviour.sink.max_force_n
    run = guarded_run(behaviour, sim, sim, max_s=4.0)
    reason = behaviour.fault_reason
    assert reason is not None and reason.startswith("force guard"), reason
    assert "APPROACH" in behaviour.phase_starts and "DESCEND" not in behaviour.phase_starts
    a = run.arrays()
    t_fault = run.fault_t
    t_measured = a["t"][np.argmax(a["measured_force"] > max_force)]
    t_true = a["t"][np.argmax(a["true_force"] > max_force)]
    assert t_measured == t_fault
    assert 0.0 <= t_fault - t_true <= 0.005
    assert np.all(a["safe"][a["t"] >= t_fault])


@pytest.mark.slow
def test_a_push_off_the_path_faults_on_the_tracking_error(robot) -> None:
    """60 N sideways on the pad while it wipes (an obstacle, a person): the arm gives way;
    the task faults within 2 ms of the tool leaving the reference by more than
    ``guard_tracking_error_m``, with no limit violated and no solver failure before; then
    only the safe hold."""
    sim = MujocoBackend(SceneConfig(robot_meshes=False))
    cfg = WipingConfig(**QUICK)
    behaviour = WipingBehaviour(Controller(robot), BOARD, cfg)

    def push(state: RobotState) -> None:
        wipe_start = behaviour.phase_starts.get("WIPE")
        if behaviour.fault_reason is not None:
            sim.apply_external_wrench()  # the obstacle goes away
        elif wipe_start is not None and state.t >= wipe_start + 0.8:
            sim.apply_external_wrench(np.array([0.0, 60.0, 0.0]))

    # the probes first (WIPE from about 8.5 s)
    run = guarded_run(behaviour, sim, sim, max_s=12.0, each_cycle=push)
    reason = behaviour.fault_reason
    assert reason is not None and reason.startswith("tracking guard"), reason
    a = run.arrays()
    error = np.linalg.norm(a["reference"] - a["tool"], axis=1)
    t_fault = run.fault_t
    t_cross = a["t"][np.argmax(error > cfg.guard_tracking_error_m)]
    assert 0.0 <= t_fault - t_cross <= 0.002
    before = a["t"] < t_fault
    assert np.all(np.abs(a["dq"][before]) <= robot.limits.dq_max)
    assert behaviour.controller.diagnostics.failures == 0
    assert np.all(a["safe"][~before]) and not np.any(a["safe"][before])


def velocity_limit_run(robot) -> tuple[Run, WipingConfig]:
    """The QP's own velocity margin set to 0 and a 1.5 m/s approach: the QP drives joints up
    to their limits."""
    sim = MujocoBackend(SceneConfig(robot_meshes=False))
    cfg = WipingConfig(laps=1, approach_velocity_m_s=1.5, approach_acceleration_m_s2=5.0)
    behaviour = WipingBehaviour(Controller(robot, ControllerConfig(velocity_margin=0.0)),
                                BOARD, cfg)
    return guarded_run(behaviour, sim, sim, max_s=2.0), cfg


def test_a_joint_near_its_velocity_limit_faults_before_the_limit(robot) -> None:
    """The velocity guard faults on the first cycle any joint is beyond 97 % of its limit,
    before any joint has exceeded it; then only the safe hold."""
    run, cfg = velocity_limit_run(robot)
    reason = run.behaviour.fault_reason
    assert reason is not None and reason.startswith("velocity guard"), reason
    a = run.arrays()
    fraction = np.max(np.abs(a["dq"]) / robot.limits.dq_max, axis=1)
    i_fault = int(np.argmax(a["t"] >= run.fault_t))
    assert np.argmax(fraction > 1.0 - cfg.guard_velocity_margin) == i_fault
    assert fraction[:i_fault + 1].max() <= 1.0
    assert np.all(a["safe"][i_fault:]) and not np.any(a["safe"][:i_fault])


@pytest.mark.xfail(strict=True, reason=(
    "the state at this fault cannot be braked within the torque-rate limit: the QP (velocity "
    "margin 0) accelerates joint 2 at ~30 rad/s^2 with tau_d = +28 N m when the guard fires, "
    "and at 0.95 N m per cycle the command needs ~29 ms to reach 0, while joint 2 gains "
    "~0.7 rad/s (125 % of its limit; the braking hold cannot do better). The fix belongs in "
    "the QP: a velocity bound that keeps every motion brakeable within the torque-rate limit"))
def test_the_hold_after_a_fault_at_speed_stays_within_the_velocity_limits(robot) -> None:
    run, _ = velocity_limit_run(robot)
    a = run.arrays()
    assert run.behaviour.fault_reason is not None
    assert np.all(np.abs(a["dq"]) <= robot.limits.dq_max)


# ------------------------------------------------------------------ no false positives

class FigureEight(ScalarPath):
    """examples/03_figure_eight.py's path: two tangent loops of radius 5 cm, board frame."""

    R = 0.05
    length, periodic = 4 * math.pi * R, True

    def evaluate_into(self, s, ds, dds, p, v, a):
        R = self.R
        c, n, turn = math.cos(s / R), math.sin(s / R), math.copysign(1.0, math.sin(s / R / 2))
        p[0], p[1], p[2] = R * n, turn * R * (1.0 - c), 0.0
        v[0], v[1], v[2] = c * ds, turn * n * ds, 0.0
        a[0], a[1], a[2] = c * dds - n * ds * ds / R, turn * (n * dds + c * ds * ds / R), 0.0


def assert_clear_of_every_bound(metrics: dict, log, behaviour: WipingBehaviour) -> None:
    """No fault, and each guard's value over the whole run far from its bound."""
    assert behaviour.fault_reason is None and metrics["completed"]
    cfg, a, n = behaviour.config, log.arrays(), behaviour.normal
    error = a["p_des"] - a["p_act"]
    assert np.linalg.norm(error, axis=1).max() < 0.1 * cfg.guard_tracking_error_m
    # the missing-force guard's board: the told one until the probes found it, then the
    # estimate (the stroke's plane, the pad's face at the contact threshold)
    told, found = behaviour.board, behaviour.surface
    past_board = np.where(a["phase"] >= int(Phase.DESCEND), (found.point - a["p_des"]) @ n,
                          (told.point - a["p_des"]) @ told.normal)
    blocked = np.minimum(past_board, -(error @ n))
    no_force = a["f_meas"] < cfg.contact_threshold_n
    assert blocked[no_force].max() < 0.5 * cfg.guard_missing_force_depth_m
    assert a["f_meas"].max() < 0.5 * behaviour.sink.max_force_n
    fraction = np.abs(a["dq"]) / behaviour.limits.dq_max
    assert fraction.max() < 1.0 - cfg.guard_velocity_margin - 0.1


@pytest.mark.slow
def test_the_default_scenario_meets_every_target_with_the_guards_on() -> None:
    from qpwipe.apps.scenario import Scenario
    from qpwipe.apps.wipe import run_wipe

    result = run_wipe(Scenario(), figures=False)
    assert all(result.metrics["targets_met"].values()), result.metrics["targets_met"]
    assert len(result.behaviour.guards) == 5
    assert_clear_of_every_bound(result.metrics, result.log, result.behaviour)


@pytest.mark.slow
def test_the_figure_eight_meets_every_target_with_the_guards_on(robot) -> None:
    from qpwipe.apps.wipe import WipeLog, check_targets, compute_metrics

    ramp = ContactRamp(10.0, 0.5)
    behaviour = WipingBehaviour(
        Controller(robot), BOARD, WipingConfig(laps=1), path=FigureEight(), path_frame="board",
        force_profile=lambda t_s, s_m, f0: ramp(t_s, s_m, f0) + 2.0 * math.sin(s_m / 0.05))
    log = WipeLog(30_000, behaviour, true_force=True)
    sim = MujocoBackend(SceneConfig(robot_meshes=False))
    try:
        ControlLoop(behaviour, sim, LoopConfig(realtime=False), on_cycle=log.record).run(
            29_000, should_stop=lambda: behaviour.done or behaviour.fault_reason is not None)
        metrics = compute_metrics(log, behaviour, robot)
    finally:
        sim.close()
    met = check_targets(metrics)  # the coverage is not logged, as in the example
    assert False not in met.values(), met
    assert_clear_of_every_bound(metrics, log, behaviour)


@pytest.mark.slow
def test_a_high_friction_board_meets_every_target_with_the_guards_on() -> None:
    from qpwipe.apps.scenario import scenario_from_dict
    from qpwipe.apps.wipe import run_wipe

    scenario = scenario_from_dict({"scene": {"board_friction": 1.0, "robot_meshes": False},
                                   "task": {"laps": 1}})
    result = run_wipe(scenario, figures=False)
    assert all(result.metrics["targets_met"].values()), result.metrics["targets_met"]
    assert_clear_of_every_bound(result.metrics, result.log, result.behaviour)


@pytest.mark.slow
def test_an_estimated_force_reading_meets_every_target_with_the_guards_on() -> None:
    """``f_ext`` estimated Franka's way (a momentum observer on the joint torques, 5 ms of
    lag, joint-torque noise, a quarter of the joint losses unseen): the guard that reads the
    force most closely, the missing-force one, stays at a fifth of its bound (0.09 mm)."""
    from qpwipe.apps.scenario import scenario_from_dict
    from qpwipe.apps.wipe import run_wipe

    scenario = scenario_from_dict({
        "sensor": {"mode": "estimated", "joint_torque_noise_std_nm": 0.2,
                   "link_side_loss_fraction": 0.25},
        "scene": {"robot_meshes": False}, "task": QUICK,
    })
    result = run_wipe(scenario, figures=False)
    assert all(result.metrics["targets_met"].values()), result.metrics["targets_met"]
    assert_clear_of_every_bound(result.metrics, result.log, result.behaviour)
