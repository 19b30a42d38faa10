"""The controller's solver by name (``[solver] name``), the two solvers against each other on
whole runs, and the fused step (assembly, active-set solve, torque in one compiled call)
against its parts applied one by one.

Oracles: proxsuite as the controller runs it (the design's solver), on every cycle of the
default run and of a run on a friction-1.0 board; the parts of the step (``assemble``, the
solver's ``solve``, ``finish``) called separately on the same inputs.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.apps.bench.qp_record import RecordedQPs, record_wipe_qps
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours.wiping import Board, WipingBehaviour
from qpwipe.control.assembly import assemble, finish
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.control.qp import ActiveSetSolver, active_set
from qpwipe.control.qp.fused_step import FusedStep
from qpwipe.control.qp.solvers import make_solver
from qpwipe.control.solver import ProxQPSolver, QPProblem, SolverSettings, SolveStatus
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.realtime.config import LoopConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState

X_TOLERANCE = 1e-6
"""Largest |x_active_set - x_proxsuite| on a cycle's QP (x = [ddq rad/s^2; f_n N])."""
TORQUE_TOLERANCE_NM = 1e-6
"""Largest difference of the commanded torques of two whole runs [N m]."""
TIGHT_EPS_ABS = 1e-12
"""proxsuite's tolerance where it is the oracle. At the controller's eps_abs = 1e-8 its
point is up to 7e-5 away from the exact solution on one QP of the default run (H's smallest
eigenvalue is 1e-3 there: a residual of 1e-8 allows an error of 1e-5 in x), so a 1e-6
comparison needs proxsuite solved tighter."""
RUNS = {"default": {}, "friction-1.0": {"scene": {"board_friction": 1.0}}}


def scenario(run: str, **solver: object):
    return scenario_from_dict({**RUNS[run], "solver": solver})


@pytest.fixture(scope="module", params=list(RUNS))
def runs(request) -> tuple[str, dict[str, RecordedQPs]]:
    """One whole run (the task of the defaults, about 20 800 cycles) with proxsuite as the
    controller runs it, with proxsuite at TIGHT_EPS_ABS, and with the active-set solver."""
    name = request.param
    return name, {
        "proxsuite": record_wipe_qps(scenario(name, name="proxsuite")),
        "proxsuite_tight": record_wipe_qps(scenario(name, name="proxsuite",
                                                    eps_abs=TIGHT_EPS_ABS)),
        "active_set": record_wipe_qps(scenario(name, name="active_set")),
    }


# ----------------------------------------------------------------- choosing the solver
def test_the_solver_is_chosen_by_name() -> None:
    assert SolverSettings().name == "active_set"
    assert isinstance(Controller().solver, ActiveSetSolver)
    proxsuite = Controller(config=ControllerConfig(solver=SolverSettings(name="proxsuite")))
    assert isinstance(proxsuite.solver, ProxQPSolver) and proxsuite._fused is None
    settings = SolverSettings(name="active_set", max_iter=37, warm_start=False)
    solver = make_solver(settings, 8, 7)
    assert isinstance(solver, ActiveSetSolver)
    assert solver.settings.max_iter == 37 and not solver.settings.warm_start
    ctrl = Controller(config=ControllerConfig(solver=SolverSettings(name="active_set")))
    assert isinstance(ctrl.solver, ActiveSetSolver)
    assert isinstance(ctrl._fused, FusedStep) and ctrl._fused.solver is ctrl.solver
    with pytest.raises(QpwipeValueError, match=r"'active_set', 'proxsuite'.*'daqp'"):
        SolverSettings(name="daqp")


def test_the_scenario_names_the_solver() -> None:
    assert scenario_from_dict({}).controller.solver.name == "active_set"
    assert scenario_from_dict(
        {"solver": {"name": "proxsuite"}}).controller.solver.name == "proxsuite"
    with pytest.raises(ConfigError, match=r"solver.*name.*'active_set', 'proxsuite'"):
        scenario_from_dict({"solver": {"name": "osqp"}})


def test_fused_step_refuses_a_solver_of_another_size() -> None:
    with pytest.raises(QpwipeValueError, match="n=6, n_in=7"):
        FusedStep(Controller(), ActiveSetSolver(6, 7))


# ----------------------------------------------------------------- the two solvers agree
@pytest.mark.slow
def test_active_set_matches_proxsuite_on_every_cycle_of_the_run(runs) -> None:
    """On each QP of the proxsuite run, the active-set solver (warm-started through the
    cycles as the controller calls it) and proxsuite at eps_abs 1e-13 (cold, on each QP)
    agree to 1e-6; where the run's own proxsuite (eps_abs 1e-8) differs from the active-set
    point by more than that, the active-set point is the exact one (tight proxsuite's)."""
    name, recorded = runs
    run = recorded["proxsuite"]
    assert run.count > 20_000
    assert np.all(run.status == list(SolveStatus).index(SolveStatus.SOLVED))
    active_set = ActiveSetSolver(8, 7)
    tight = ProxQPSolver(8, 7, SolverSettings(name="proxsuite", eps_abs=1e-13, max_iter=10_000,
                                              warm_start=False, reinitialise=True))
    problem = QPProblem(8, 7)
    to_tight = np.zeros(run.count)
    to_run = np.zeros(run.count)
    for k in range(run.count):
        run.problem(k, problem)
        x = active_set.solve(problem).x
        assert active_set.result.status is SolveStatus.SOLVED, (name, k)
        assert tight.solve(problem).status is SolveStatus.SOLVED, (name, k)
        to_tight[k] = np.max(np.abs(x - tight.result.x))
        to_run[k] = np.max(np.abs(x - run.x[k]))
        if to_run[k] > X_TOLERANCE:
            run_to_tight = np.max(np.abs(run.x[k] - tight.result.x))
            assert to_tight[k] < 1e-2 * run_to_tight, (name, k, to_tight[k], run_to_tight)
    worst = int(np.argmax(to_tight))
    assert to_tight[worst] <= X_TOLERANCE, (name, worst, to_tight[worst])
    assert to_tight[worst] > 0.0 and np.median(to_run) > 0.0  # something was compared


@pytest.mark.slow
def test_whole_runs_command_the_same_torques(runs) -> None:
    """The task run closed loop with the active-set solver (through the fused step) and with
    proxsuite at TIGHT_EPS_ABS: the same cycles and phases, the torques within 1e-6 N m on
    every cycle."""
    name, recorded = runs
    proxsuite_run, active_set_run = recorded["proxsuite_tight"], recorded["active_set"]
    assert active_set_run.count == proxsuite_run.count
    np.testing.assert_array_equal(active_set_run.phase, proxsuite_run.phase)
    for run in (proxsuite_run, active_set_run):
        assert np.all(run.status == list(SolveStatus).index(SolveStatus.SOLVED))
    difference = np.abs(active_set_run.tau - proxsuite_run.tau)
    assert float(difference.max()) <= TORQUE_TOLERANCE_NM, (
        name, np.unravel_index(np.argmax(difference), difference.shape), difference.max())
    assert float(np.abs(proxsuite_run.tau).max()) > 10.0  # torques of a real run compared


# ----------------------------------------------------------------- the fused step
SHORT_TASK = {"laps": 1, "lap_duration_s": 1.5, "force_ramp_s": 0.2, "done_hold_s": 0.1,
              "descend_speed_m_s": 0.03, "hover_height_m": 0.01, "approach_velocity_m_s": 0.5,
              "approach_acceleration_m_s2": 2.0, "probe_points": 0}
"""The whole task in about 5900 cycles (free space, contact, a fast lap with torque rows
active, lift-off), on the board it is told (no probes: they would add 8 s of touches)."""


def parts_one_by_one(ctrl: Controller, state: RobotState) -> SolveStatus:
    """The step after Pinocchio as three calls: the assembly, the solver's solve, finish."""
    terms = ctrl.terms
    pin.computeAllTerms(terms.model, terms.data, state.q, state.dq)
    assemble(state.q, state.dq, state.f_ext, terms.pinocchio_addresses, terms.buffer,
             ctrl.parts_buffer, ctrl.problem.buffer)
    result = ctrl.solver.solve(ctrl.problem)
    if result.status is SolveStatus.SOLVED:
        finish(result.x, ctrl.parts_buffer, ctrl.problem.buffer, terms.buffer,
               ctrl._command_buffer, ctrl._active)
    return result.status


@pytest.mark.slow
def test_the_fused_step_is_its_parts_applied_one_by_one() -> None:
    """On every cycle of a short wiping run (MuJoCo) driven by the fused controller, a second
    controller given the same parameters, filter state and warm start applies the parts one
    by one to the same state: the same QP, solution, torque, integrators, flags and active
    set, bit for bit."""
    sc = scenario_from_dict({"task": SHORT_TASK, "solver": {"name": "active_set"}})
    robot = RobotModel(pad=sc.scene.pad)
    fused = Controller(robot, sc.controller)
    parts = Controller(robot, sc.controller)
    assert fused._fused is not None
    compared = {"cycles": 0, "torque_rows_active": 0, "in_contact": 0}
    original: Callable[[RobotState], np.ndarray] = fused.step
    solver = parts.solver
    assert isinstance(solver, ActiveSetSolver)

    def step(state: RobotState) -> np.ndarray:
        np.copyto(parts.parts_buffer, fused.parts_buffer)
        np.copyto(solver.workspace, fused.solver.workspace)  # type: ignore[attr-defined]
        status = parts_one_by_one(parts, state)
        tau = original(state)
        assert status is fused.diagnostics.status is SolveStatus.SOLVED
        for name in ("parts_buffer", "_command_buffer", "_active"):
            np.testing.assert_array_equal(getattr(parts, name), getattr(fused, name), name)
        np.testing.assert_array_equal(parts.problem.buffer, fused.problem.buffer)
        np.testing.assert_array_equal(solver.result.x, fused.solver.result.x)
        np.testing.assert_array_equal(solver.workspace, fused.solver.workspace)
        np.testing.assert_array_equal(parts.command.tau_total, tau)
        compared["cycles"] += 1
        compared["torque_rows_active"] += bool(fused._active[:2].any())
        compared["in_contact"] += fused.in_contact
        return tau

    fused.step = step  # type: ignore[method-assign]
    backend = MujocoBackend(sc.scene, sc.sensor)
    try:
        point = backend.board_surface_point
        board = Board((float(point[0]), float(point[1]), float(point[2])),
                      tuple(tuple(r) for r in backend.board_rotation.tolist()))
        behaviour = WipingBehaviour(fused, board, sc.task)
        loop = ControlLoop(behaviour, backend, LoopConfig(realtime=False, capacity=8000))
        loop.run(max_cycles=7000, should_stop=lambda: behaviour.done)
    finally:
        backend.close()
    assert behaviour.done
    assert compared["cycles"] > 5000
    assert compared["in_contact"] > 1000
    assert compared["torque_rows_active"] >= 10


def test_a_failed_fused_step_returns_the_safe_rate_limited_torque(robot) -> None:
    """A solve that fails inside the fused step (its iteration limit set to 0 in the
    workspace, so the first violated constraint ends it) takes the controller's failure
    path: no torque of the QP, the safe hold (braking within the rate limit)."""
    ctrl = Controller(robot)
    assert ctrl._fused is not None and isinstance(ctrl.solver, ActiveSetSolver)
    state = RobotState.from_values(robot.q_home, np.full(7, 0.3))
    ctrl.tracking.set_reference(robot.tool_pose(robot.q_home).translation)
    ctrl.solver.workspace[active_set.MAX_ITER_SLOT] = 0.0
    tau = ctrl.step(state)
    assert ctrl.diagnostics.status is SolveStatus.MAX_ITERATIONS
    assert ctrl.command.safe and ctrl.diagnostics.failures == 1
    # the braking hold from rest's command (as tests/test_controller.py's failing proxsuite):
    # M ddq + C dq - d dq with ddq = -dq / brake_time above gravity, within the rate limit
    cfg, dq, g = ctrl.config, state.dq, robot.gravity(robot.q_home)
    data = robot.model.createData()
    M = pin.crba(robot.model, data, robot.q_home)
    M = np.triu(M) + np.triu(M, 1).T
    coriolis = pin.rnea(robot.model, data, robot.q_home, dq, np.zeros(7)) - g
    damping = np.minimum(cfg.safe_damping, 0.2 * np.diag(M) / cfg.dt)
    wanted = M @ (-dq / cfg.safe_brake_time_s) + coriolis - damping * dq
    np.testing.assert_allclose(tau - g, np.clip(wanted, -0.95, 0.95), atol=1e-12)


def test_the_fused_step_is_cached_with_what_it_calls() -> None:
    """fused_step carries compiled copies of the assembly, the solver and finish: its cache
    key (qpwipe.control._jit) covers them, so a change to any of them compiles it again."""
    from qpwipe.control import _jit
    from qpwipe.control.qp import fused_step as module

    def digest_without(name: str) -> str:
        saved = module.__dict__[name]
        module.__dict__[name] = None
        try:
            return _jit.dependency_digest(module.fused_step.py_func)
        finally:
            module.__dict__[name] = saved

    digest = _jit.dependency_digest(module.fused_step.py_func)
    assert digest_without("active_set") != digest
    assert digest_without("assembly") != digest
    assert digest_without("call_law") != digest  # an intrinsic's code is in the key too


def test_recorded_qps_round_trip_and_refuse_a_file_without_torques(tmp_path) -> None:
    recorded = record_wipe_qps(scenario_from_dict({"task": SHORT_TASK}), max_cycles=50)
    path = tmp_path / "run.npz"
    recorded.save(path)
    again = RecordedQPs.load(path)
    np.testing.assert_array_equal(again.tau, recorded.tau)
    np.testing.assert_array_equal(again.buffers(), recorded.buffers())
    assert np.abs(recorded.tau).max() > 1.0  # the commanded torques, gravity included
    with np.load(path) as data:
        np.savez(tmp_path / "old.npz", **{k: data[k] for k in data if k != "tau"})
    with pytest.raises(QpwipeValueError, match="has no tau"):
        RecordedQPs.load(tmp_path / "old.npz")
