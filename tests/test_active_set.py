"""The compiled dual active-set solver (qpwipe.control.qp) on the controller's recorded QPs,
on constructed degenerate and infeasible problems, and on random ones.

Oracles: proxsuite at a tight tolerance, the KKT conditions computed here from the problem
data and the solver's multipliers, and closed-form solutions (projections with H = I).
"""

from __future__ import annotations

import daqp
import numpy as np
import proxsuite
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from qpwipe.apps.bench.qp_record import RecordedQPs, record_wipe_qps
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.control.controller import Controller
from qpwipe.control.qp import active_set
from qpwipe.control.qp.active_set_solver import (
    ActiveSetSettings,
    ActiveSetSolver,
    make_workspace,
)
from qpwipe.control.solver import QPProblem, SolveStatus
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.state import RobotState

X_TOLERANCE = 1e-6
"""Largest |x - x_proxsuite| (absolute: x is [ddq rad/s^2; f_n N], entries of order 1-10, so
1e-6 is a relative 1e-7 of the typical entry and stays meaningful where an entry is near 0)."""

SHORT_TASK = {"laps": 1, "lap_duration_s": 1.5, "force_ramp_s": 0.2, "done_hold_s": 0.1,
              "descend_speed_m_s": 0.03, "hover_height_m": 0.01, "approach_velocity_m_s": 0.5,
              "approach_acceleration_m_s2": 2.0}
"""The whole task (approach in free space, descent, contact, one fast lap, lift-off, return)
in about 5900 cycles; the fast lap drives torque rows active on ~80 of them."""


@pytest.fixture(scope="session", params=["default", "friction-1.0"])
def recorded(request) -> RecordedQPs:
    data: dict = {"task": SHORT_TASK, "solver": {"name": "proxsuite"}}  # proxsuite's solutions
    if request.param == "friction-1.0":
        data["scene"] = {"board_friction": 1.0}
    return record_wipe_qps(scenario_from_dict(data))


def proxsuite_solution(problem: QPProblem) -> np.ndarray:
    """proxsuite's dense solver, cold, at a tolerance far below the comparison's."""
    qp = proxsuite.proxqp.dense.QP(problem.n, 0, problem.n_in, True)
    qp.settings.eps_abs = 1e-13
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 10_000
    qp.settings.verbose = False
    qp.init(problem.H, problem.g, None, None, problem.C, problem.l, problem.u, problem.lb,
            problem.ub)
    qp.solve()
    assert qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
    return np.array(qp.results.x)


def kkt_errors(problem: QPProblem, x: np.ndarray, y: np.ndarray, z: np.ndarray
               ) -> dict[str, float]:
    """The KKT conditions of ``problem`` at (x, y, z), ``H x + g + C^T y + z = 0``: the
    stationarity residual, the largest violation, the complementarity products (a positive
    multiplier's upper slack, a negative one's lower slack) and the largest multiplier on a
    side that is not active (a sign error). Each is 0 at the exact solution."""
    Cx = problem.C @ x
    values = np.concatenate([Cx, x])
    lower = np.concatenate([problem.l, problem.lb])
    upper = np.concatenate([problem.u, problem.ub])
    multipliers = np.concatenate([y, z])
    upper_slack = np.where(np.isfinite(upper), upper - values, np.inf)
    lower_slack = np.where(np.isfinite(lower), values - lower, np.inf)
    positive = np.maximum(multipliers, 0.0)
    negative = np.maximum(-multipliers, 0.0)
    with np.errstate(invalid="ignore"):
        complementarity = np.concatenate([
            np.where(positive > 0, positive * upper_slack, 0.0),
            np.where(negative > 0, negative * lower_slack, 0.0),
        ])
    inactive = (upper_slack > 1e-7) & (lower_slack > 1e-7)
    return {
        "stationarity": float(np.max(np.abs(
            problem.H @ x + problem.g + problem.C.T @ y + z))),
        "primal": float(np.max(np.maximum(lower - values, values - upper), initial=0.0)),
        "complementarity": float(np.max(complementarity, initial=0.0)),
        "sign": float(np.max(np.where(
            upper_slack > 1e-7, positive, 0.0), initial=0.0) + np.max(np.where(
            lower_slack > 1e-7, negative, 0.0), initial=0.0)),
        "inactive_multiplier": float(np.max(np.abs(multipliers[inactive]), initial=0.0)),
    }


def assert_kkt(problem: QPProblem, solver: ActiveSetSolver, scale: float = 1.0) -> None:
    errors = kkt_errors(problem, solver.result.x, solver.dual_rows, solver.dual_box)
    for name, value in errors.items():
        assert value <= 1e-9 * scale, f"{name}: {value:.3g}"


def cost(problem: QPProblem, x: np.ndarray) -> float:
    return float(0.5 * x @ problem.H @ x + problem.g @ x)


def box_problem(n: int, n_in: int) -> QPProblem:
    """H = I, g = 0, no row bounds and a wide box: fill in what a case needs."""
    problem = QPProblem(n, n_in)
    problem.H[:] = np.eye(n)
    problem.l[:] = -np.inf
    problem.u[:] = np.inf
    problem.lb[:] = -100.0
    problem.ub[:] = 100.0
    return problem


# ----------------------------------------------------------------- the controller's QPs
@pytest.mark.slow
def test_recordings_cover_the_task(recorded: RecordedQPs) -> None:
    assert set(np.unique(recorded.phase)) >= {0, 1, 2, 3, 4}  # approach ... return
    Cx = np.einsum("kij,kj->ki", recorded.C, recorded.x)
    rows_active = (Cx > recorded.u - 1e-7) | (Cx < recorded.l + 1e-7)
    assert rows_active.any(axis=1).sum() >= 20
    assert (recorded.lb[:, -1] == recorded.ub[:, -1]).sum() >= 1000  # f_n = 0 off the board


@pytest.mark.slow
def test_matches_proxsuite_on_every_recorded_cycle(recorded: RecordedQPs) -> None:
    """Warm-started through the cycles as the controller would call it, against proxsuite
    at eps_abs = 1e-13 (cold) on each cycle; and the KKT conditions from the data."""
    solver = ActiveSetSolver(8, 7)
    problem = QPProblem(8, 7)
    worst = 0.0
    for k in range(recorded.count):
        recorded.problem(k, problem)
        result = solver.solve(problem)
        assert result.status is SolveStatus.SOLVED, k
        difference = float(np.max(np.abs(result.x - proxsuite_solution(problem))))
        assert difference <= X_TOLERANCE, (k, difference)
        worst = max(worst, difference)
        assert_kkt(problem, solver, scale=1.0 + float(np.max(np.abs(problem.g))))
    assert worst > 0.0  # two different solvers: the comparison compared something


@pytest.mark.slow
def test_never_worse_than_the_controllers_proxsuite(recorded: RecordedQPs) -> None:
    """Against the solution proxsuite returned in the run (warm-started, eps_abs 1e-8): as
    feasible, and a cost as low to its tolerance; where the two differ, proxsuite's point is
    the approximate one."""
    solver = ActiveSetSolver(8, 7)
    problem = QPProblem(8, 7)
    for k in range(recorded.count):
        recorded.problem(k, problem)
        x = solver.solve(problem).x
        theirs = recorded.x[k]
        assert problem.max_violation(x) <= 1e-9  # (n_in = 7 here)
        slack = 1e-7 * (1.0 + abs(cost(problem, theirs)))
        assert cost(problem, x) <= cost(problem, theirs) + slack, k


def test_the_controller_steps_with_it(robot) -> None:
    states = []
    q = robot.q_home + 0.05
    for i in range(5):
        states.append(RobotState.from_values(q + 0.01 * i, np.full(7, 0.05 * i)))
    torques = []
    for solver in (None, ActiveSetSolver(8, 7)):
        ctrl = Controller(robot, solver=solver)
        pose = robot.tool_pose(q)
        ctrl.tracking.set_reference(pose.translation + 0.003, rotation=pose.rotation)
        out = []
        for state in states:
            out.append(ctrl.step(state).copy())
            assert ctrl.diagnostics.status is SolveStatus.SOLVED
        torques.append(np.array(out))
    np.testing.assert_allclose(torques[1], torques[0], atol=1e-6)


# ----------------------------------------------------------------- constructed cases
def solve(problem: QPProblem, settings: ActiveSetSettings | None = None
          ) -> ActiveSetSolver:
    solver = ActiveSetSolver(problem.n, problem.n_in, settings)
    solver.solve(problem)
    return solver


def test_unconstrained_and_box_closed_forms() -> None:
    problem = box_problem(3, 0)
    problem.H[:] = np.diag([2.0, 4.0, 0.5])
    problem.g[:] = [-2.0, 40.0, -1.0]
    problem.lb[:] = [-1.0, -3.0, -10.0]
    problem.ub[:] = [0.5, 3.0, 10.0]
    solver = solve(problem)
    # diagonal H: the minimiser clipped to the box, coordinate by coordinate
    np.testing.assert_allclose(solver.result.x, np.clip([1.0, -10.0, 2.0], problem.lb,
                                                        problem.ub), atol=1e-15)
    assert sorted(solver.active_set) == [(0, 1), (1, -1)]
    assert_kkt(problem, solver)


def test_redundant_active_rows() -> None:
    """Three rows on one hyperplane (x0 <= 1, twice, and 2 x0 <= 2): the projection of
    (2, 0, 0) is (1, 0, 0); the second and third rows depend on the first."""
    problem = box_problem(3, 3)
    problem.g[:] = [-2.0, 0.0, 0.0]
    problem.C[:] = [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]
    problem.u[:] = [1.0, 1.0, 2.0]
    solver = solve(problem)
    assert solver.result.status is SolveStatus.SOLVED
    np.testing.assert_allclose(solver.result.x, [1.0, 0.0, 0.0], atol=1e-15)
    assert len(solver.active_set) == 1
    assert_kkt(problem, solver)


def test_a_bound_and_a_row_active_together() -> None:
    """x0 <= 1 (box) and x0 + x1 <= 1 (row) from c = (3, 1): both active at (1, 0), with
    multipliers 1 and 1."""
    problem = box_problem(2, 1)
    problem.g[:] = [-3.0, -1.0]
    problem.C[0] = [1.0, 1.0]
    problem.u[0] = 1.0
    problem.ub[0] = 1.0
    solver = solve(problem)
    np.testing.assert_allclose(solver.result.x, [1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(solver.dual_rows, [1.0], atol=1e-14)
    np.testing.assert_allclose(solver.dual_box, [1.0, 0.0], atol=1e-14)
    assert_kkt(problem, solver)


def test_a_row_equal_to_a_bound_and_an_overdetermined_corner() -> None:
    """x0 <= 1 as a row and as a bound; and in 2-D a corner where three constraints meet
    (x <= (1, 1) and x0 + x1 <= 2) from c = (5, 3): the solution is the corner, where two of
    the three are active (the third depends on them)."""
    problem = box_problem(3, 1)
    problem.g[:] = [-3.0, 0.0, 0.0]
    problem.C[0] = [1.0, 0.0, 0.0]
    problem.u[0] = 1.0
    problem.ub[0] = 1.0
    solver = solve(problem)
    np.testing.assert_allclose(solver.result.x, [1.0, 0.0, 0.0], atol=1e-15)
    assert len(solver.active_set) == 1
    assert_kkt(problem, solver)

    corner = box_problem(2, 1)
    corner.g[:] = [-5.0, -3.0]
    corner.C[0] = [1.0, 1.0]
    corner.u[0] = 2.0
    corner.ub[:] = 1.0
    solver = solve(corner)
    np.testing.assert_allclose(solver.result.x, [1.0, 1.0], atol=1e-15)
    assert len(solver.active_set) == 2
    assert_kkt(corner, solver)


def test_equality_rows_and_infinite_bounds() -> None:
    problem = box_problem(3, 2)
    problem.C[:] = [[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]]
    problem.l[:] = [1.0, -np.inf]
    problem.u[:] = [1.0, np.inf]
    problem.lb[:] = -np.inf
    problem.ub[:] = np.inf
    solver = solve(problem)
    np.testing.assert_allclose(solver.result.x, [1 / 3, 1 / 3, 1 / 3], atol=1e-15)
    assert_kkt(problem, solver)
    problem.g[:] = [3.0, 0.0, 0.0]  # pulls x0 down: the equality is active from below
    solver = solve(problem)
    assert solver.active_set == [(0, -1)]
    np.testing.assert_allclose(solver.result.x, [-5 / 3, 4 / 3, 4 / 3], atol=1e-14)
    np.testing.assert_allclose(solver.dual_rows, [-4 / 3, 0.0], atol=1e-14)
    assert_kkt(problem, solver)


def test_infeasible_problems_are_reported() -> None:
    crossed = box_problem(2, 1)
    crossed.C[0] = [1.0, 0.0]
    crossed.l[0], crossed.u[0] = 2.0, 1.0
    assert solve(crossed).result.status is SolveStatus.PRIMAL_INFEASIBLE

    problem = box_problem(2, 1)
    problem.C[0] = [1.0, 1.0]
    problem.l[0], problem.u[0] = 10.0, 11.0  # x0 + x1 >= 10 ...
    problem.lb[:], problem.ub[:] = -1.0, 1.0  # ... with |x| <= 1
    solver = solve(problem)
    assert solver.result.status is SolveStatus.PRIMAL_INFEASIBLE
    assert solver.active_set == []  # the next solve starts cold

    opposed = box_problem(2, 2)  # x0 >= 1 and x0 <= 0, as two rows
    opposed.C[:] = [[1.0, 0.0], [1.0, 0.0]]
    opposed.l[:] = [1.0, -np.inf]
    opposed.u[:] = [np.inf, 0.0]
    assert solve(opposed).result.status is SolveStatus.PRIMAL_INFEASIBLE


def test_bad_data_is_reported() -> None:
    problem = box_problem(2, 1)
    problem.H[:] = np.diag([1.0, -1.0])
    assert solve(problem).result.status is SolveStatus.DUAL_INFEASIBLE  # not convex
    problem = box_problem(2, 1)
    problem.g[1] = np.nan
    assert solve(problem).result.status is SolveStatus.NOT_FINITE
    problem = box_problem(2, 1)
    problem.C[0, 1] = np.inf
    assert solve(problem).result.status is SolveStatus.NOT_FINITE
    problem = box_problem(2, 1)
    problem.lb[0] = np.inf
    assert solve(problem).result.status is SolveStatus.NOT_FINITE


def test_iteration_limit() -> None:
    problem = box_problem(2, 1)  # needs two additions (see the bound-and-row case)
    problem.g[:] = [-3.0, -1.0]
    problem.C[0] = [1.0, 1.0]
    problem.u[0] = 1.0
    problem.ub[0] = 1.0
    solver = solve(problem, ActiveSetSettings(max_iter=1, warm_start=False))
    assert solver.result.status is SolveStatus.MAX_ITERATIONS
    assert solver.result.iterations == 1


@pytest.mark.slow
def test_warm_start_from_a_wrong_active_set(recorded: RecordedQPs) -> None:
    """Every recorded problem from a deliberately wrong start (every box upper side, or every
    row's lower side then the force's box) reaches the cold solution."""
    cold = ActiveSetSolver(8, 7, ActiveSetSettings(warm_start=False))
    warm = ActiveSetSolver(8, 7)
    problem = QPProblem(8, 7)
    wrong_starts = [[(7 + j, 1) for j in range(8)], [(i, -1) for i in range(7)] + [(14, 1)]]
    for k in range(0, recorded.count, 7):
        recorded.problem(k, problem)
        x = cold.solve(problem).x.copy()
        warm.set_active_set(wrong_starts[k % 2])
        result = warm.solve(problem)
        assert result.status is SolveStatus.SOLVED
        np.testing.assert_allclose(result.x, x, atol=1e-9, rtol=0)


def test_warm_start_keeps_the_previous_active_set() -> None:
    problem = box_problem(2, 1)
    problem.g[:] = [-3.0, -1.0]
    problem.C[0] = [1.0, 1.0]
    problem.u[0] = 1.0
    problem.ub[0] = 1.0
    solver = ActiveSetSolver(2, 1)
    assert solver.solve(problem).iterations == 2
    assert solver.solve(problem).iterations == 0  # installed, nothing left to add
    assert solver.solve(problem, reinitialise=True).iterations == 2


def test_errors_are_clear() -> None:
    with pytest.raises(QpwipeValueError, match="does not match"):
        ActiveSetSolver(8, 7).solve(QPProblem(3, 2))
    with pytest.raises(QpwipeValueError, match="max_iter"):
        ActiveSetSettings(max_iter=0)
    with pytest.raises(QpwipeValueError, match="primal_tolerance"):
        ActiveSetSettings(primal_tolerance=0.0)
    with pytest.raises(QpwipeValueError, match="side"):
        ActiveSetSolver(2, 1).set_active_set([(0, 2)])
    with pytest.raises(QpwipeValueError, match="at most"):
        ActiveSetSolver(2, 1).set_active_set([(0, 1), (1, 1), (2, 1)])


# ----------------------------------------------------------------- from compiled code
@njit(cache=True)
def _solve_in_a_kernel(problem, x, workspace):  # pragma: no cover - compiled
    return active_set.solve_packed(problem, x, workspace)


@njit(cache=True)
def _solve_into_in_a_kernel(H, g, C, l, u, lb, ub, x, workspace):  # noqa: E741
    return active_set.solve_into(H, g, C, l, u, lb, ub, x, workspace)


@pytest.mark.slow
def test_callable_from_compiled_code(recorded: RecordedQPs) -> None:
    problem = QPProblem(8, 7)
    python = ActiveSetSolver(8, 7)
    workspace = make_workspace(8, 7)
    workspace_into = make_workspace(8, 7)
    x = np.zeros(8)
    x_into = np.zeros(8)
    for k in range(0, recorded.count, 11):
        recorded.problem(k, problem)
        expected = python.solve(problem).x
        assert _solve_in_a_kernel(problem.buffer, x, workspace) == active_set.SOLVED
        assert _solve_into_in_a_kernel(problem.H, problem.g, problem.C, problem.l, problem.u,
                                       problem.lb, problem.ub, x_into,
                                       workspace_into) == active_set.SOLVED
        np.testing.assert_array_equal(x, expected)
        np.testing.assert_array_equal(x_into, expected)
    # sizes that do not match the workspace
    assert _solve_in_a_kernel(problem.buffer[:-1], x, workspace) == active_set.BAD_WORKSPACE
    assert _solve_into_in_a_kernel(problem.H, problem.g, problem.C, problem.l, problem.u,
                                   problem.lb, problem.ub, np.zeros(7),
                                   workspace) == active_set.BAD_WORKSPACE


# ----------------------------------------------------------------- random problems
@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8), n_in=st.integers(0, 9),
       log_condition=st.floats(0.0, 6.0))
def test_random_feasible_problems(seed: int, n: int, n_in: int, log_condition: float) -> None:
    """Random strictly convex QPs (condition number up to 1e6) around a feasible point, with
    equalities, one-sided and free rows: KKT holds and the cost is daqp's (proxsuite 0.8
    calls some of these primal infeasible, e.g. seed 138744, n 2, n_in 1, log_condition 2)."""
    rng = np.random.default_rng(seed)
    problem = QPProblem(n, n_in)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    eigenvalues = np.logspace(0.0, -log_condition, n)
    problem.H[:] = (Q * eigenvalues) @ Q.T
    problem.H[:] = 0.5 * (problem.H + problem.H.T)
    problem.g[:] = rng.normal(size=n) * 3.0
    problem.C[:] = rng.normal(size=(n_in, n))
    feasible = rng.normal(size=n)
    values = problem.C @ feasible
    kinds = rng.integers(0, 4, size=n_in)  # two-sided, equality, upper only, free
    width = rng.uniform(0.0, 1.0, size=(2, n_in))
    problem.l[:] = np.where(kinds == 3, -np.inf, np.where(kinds == 2, -np.inf,
                            values - width[0] * (kinds != 1)))
    problem.u[:] = np.where(kinds == 3, np.inf, values + width[1] * (kinds != 1))
    problem.lb[:] = feasible - rng.uniform(0.0, 2.0, size=n)
    problem.ub[:] = feasible + rng.uniform(0.0, 2.0, size=n)
    solver = solve(problem)
    assert solver.result.status is SolveStatus.SOLVED
    scale = 1.0 + float(np.max(np.abs(problem.g))) + 10.0 ** log_condition
    assert_kkt(problem, solver, scale=scale)
    reference, _, exitflag, _ = daqp.solve(
        problem.H, problem.g, problem.C, np.concatenate([problem.ub, problem.u]),
        np.concatenate([problem.lb, problem.l]), np.zeros(n + n_in, dtype=np.int32))
    assert exitflag == 1
    assert cost(problem, solver.result.x) <= cost(problem, reference) + 1e-9 * scale


def test_the_solvers_cache_key_covers_the_modules_it_is_split_into(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The solve's numba cache is keyed on every compiled function it inlines, in whichever
    module: a changed step (``_active_set_steps``) or a changed factor update the steps call
    (``_factors``, two calls down) compiles it again; putting them back restores the key."""
    from qpwipe.control import _jit
    from qpwipe.control.qp import _active_set_steps, _factors

    def key() -> str:
        return _jit.dependency_digest(active_set.solve_into.py_func)

    digest = key()
    monkeypatch.setattr(_active_set_steps, "iterate", _factors.reset_J)
    assert key() != digest
    monkeypatch.undo()
    assert key() == digest
    monkeypatch.setattr(_active_set_steps, "add_normal", _factors.drop)
    assert key() != digest
    monkeypatch.undo()
    monkeypatch.setattr(_factors, "cholesky", _factors.drop)
    assert key() != digest
    monkeypatch.undo()
    assert key() == digest
