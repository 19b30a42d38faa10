"""Controller.step: equation of motion, hard limits, gravity at rest, closed loops, bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.control.reference import PoseReference
from qpwipe.control.solver import SolverSettings, SolveStatus
from qpwipe.errors import InvalidStateError, QpwipeValueError, TaskNotFound
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration
from tests.test_tasks import ElbowDamping, PythonElbowDamping

DT = 1e-3


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    return pin.exp3(rng.normal(size=3))


def _check_limits(ctrl: Controller, state: RobotState, prev: np.ndarray) -> None:
    lim = ctrl.robot.limits
    tau = ctrl.command.tau_total
    g = ctrl.command.gravity
    tol = 1e-9
    assert np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= lim.tau_max + tol)
    assert np.all(np.abs(tau - g) <= lim.tau_max + tol)
    assert np.all(np.abs(ctrl.command.tau_without_gravity - prev) <= lim.dtau_max * DT + tol)
    np.testing.assert_allclose(ctrl.command.tau_without_gravity, tau - g, atol=1e-12)


@pytest.mark.slow
def test_equation_of_motion_and_limits_hold_over_10000_random_states(robot) -> None:
    rng = np.random.default_rng(2024)
    ctrl = Controller(robot)
    lim = robot.limits
    model, data = robot.model, robot.model.createData()
    solved = 0
    n_states = 10_000
    for i in range(n_states):
        q = random_configuration(robot, rng, margin=0.03)
        dq = rng.uniform(-0.8, 0.8) * lim.dq_max * rng.uniform(0, 1, 7)
        f_ext = np.concatenate([rng.normal(size=3) * 10, rng.normal(size=3)])
        state = RobotState.from_values(q, dq, f_ext, t=i * DT)
        # The previous command: the one that gave a moderate joint acceleration at this state
        # (a command that a running controller could have sent), inside the torque box.
        ddq_prev = rng.uniform(-3.0, 3.0, 7)
        tau_prev = pin.rnea(model, data, q, dq, ddq_prev)
        g = robot.gravity(q)
        box = np.minimum(lim.tau_max, lim.tau_max + g) - 1.0
        prev = np.clip(tau_prev - g, -box, np.minimum(lim.tau_max, lim.tau_max - g) - 1.0)
        ctrl.reset(prev)
        pose = robot.tool_pose(q)
        ctrl.tracking.set_reference(
            pose.translation + rng.normal(size=3) * 0.01,
            rng.normal(size=3) * 0.1,
            rng.normal(size=3),
            pin.exp3(rng.normal(size=3) * 0.05) @ pose.rotation,
        )
        in_contact = i % 2 == 0
        R_board = _random_rotation(rng)
        if in_contact:
            ctrl.enter_contact(R_board, float(rng.uniform(0, 30)))
        else:
            ctrl.leave_contact(R_board)
        ctrl.posture.set_reference(random_configuration(robot, rng))
        tau = ctrl.step(state)
        assert tau is ctrl.command.tau_total
        _check_limits(ctrl, state, prev)
        if ctrl.diagnostics.status is not SolveStatus.SOLVED:
            assert ctrl.command.safe and ctrl.diagnostics.safe_fallback
            continue
        solved += 1
        x = ctrl.solver.result.x
        ddq, f_n = x[:7], x[7]
        # independent: RNEA with the QP's accelerations plus the contact terms
        J = pin.computeFrameJacobian(model, data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
        expected = pin.rnea(model, data, q, dq, ddq)
        if in_contact:
            n = R_board[:, 2]
            # measured friction along the reference's in-plane direction, capped at mu_max f_n
            v_ref = ctrl.tracking.reference.velocity
            v_plane = v_ref - (n @ v_ref) * n
            friction = np.zeros(3)
            if np.linalg.norm(v_plane) >= ctrl.config.sliding_speed_m_s:
                u = v_plane / np.linalg.norm(v_plane)
                cap = ctrl.config.friction_max_coefficient * max(-(n @ f_ext[:3]), 0.0)
                friction = np.clip(u @ f_ext[:3], 0.0, cap) * u
            expected = expected + J[:3].T @ friction - J[:3].T @ n * f_n
            assert -1e-6 <= f_n <= ctrl.force.max_force_n + 1e-6
        else:
            assert abs(f_n) <= 1e-6
        np.testing.assert_allclose(tau, expected, atol=1e-4)
        # joint velocity after this step within the limit (with the controller's margin)
        assert np.all(np.abs(dq + ddq * DT) <= lim.dq_max + 1e-6)
    # Random states with a random previous command are adversarial (the 1 N m torque-rate
    # window is far from what the random tasks ask); some QPs are infeasible by construction
    # and return the safe torque, which the limit checks above covered. 83.3 % solve here with
    # the FR3 (94.6 % with the Panda): its wrist's velocity limits are twice the Panda's, so the
    # random states (up to 0.8 dq_max, 0.03 rad from a limit) more often cannot brake in time.
    assert solved >= (0.8 if robot.name == "fr3" else 0.9) * n_states


def test_at_rest_with_zero_error_the_torque_is_gravity(robot) -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = random_configuration(robot, rng, margin=0.2)
        ctrl = Controller(robot)
        pose = robot.tool_pose(q)
        ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
        ctrl.posture.set_reference(q)
        tau = ctrl.step(RobotState.from_values(q))
        assert ctrl.diagnostics.status is SolveStatus.SOLVED
        g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q)
        np.testing.assert_allclose(tau, g, atol=1e-3)
        np.testing.assert_allclose(ctrl.command.tau_without_gravity, 0.0, atol=1e-3)


def _circle_reference(t: float, start: np.ndarray, radius: float, period: float):
    """A circle through ``start`` in the horizontal plane, speed ramped over the first second."""
    centre = start + np.array([0.0, radius, 0.0])
    om = 2 * np.pi / period
    if t < 1.0:
        th, w, dw = om * t * t / 2, om * t, om
    else:
        th, w, dw = om * (t - 0.5), om, 0.0
    ang = -np.pi / 2 + th
    e_r = np.array([np.cos(ang), np.sin(ang), 0.0])
    e_t = np.array([-np.sin(ang), np.cos(ang), 0.0])
    return centre + radius * e_r, radius * w * e_t, radius * dw * e_t - radius * w * w * e_r


@pytest.mark.slow
def test_free_space_circle_converges_below_a_millimetre(robot) -> None:
    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, joint_damping=0.5)
    state = plant.read()
    pose = robot.tool_pose(robot.q_home)
    start, R = pose.translation.copy(), pose.rotation.copy()
    ctrl.tracking.set_reference(start, rotation=R)
    errors = []
    for _ in range(5000):
        prev = ctrl.command.tau_without_gravity.copy()
        p, v, a = _circle_reference(state.t, start, 0.1, 3.0)
        ref = ctrl.tracking.reference
        ref.position[:], ref.velocity[:], ref.acceleration[:] = p, v, a
        ctrl.step(state)
        assert ctrl.diagnostics.status is SolveStatus.SOLVED
        _check_limits(ctrl, state, prev)
        # error between the reference and the pose of the state the controller answered
        errors.append(np.linalg.norm(robot.tool_pose(state.q).translation - p))
        plant.write(ctrl.command)
        state = plant.read()
    # unmodelled joint damping in the plant; the PD with feedforward still stays sub-mm
    assert max(errors[-3000:]) < 1e-3


@pytest.mark.slow
def test_force_task_reaches_the_asked_force_on_a_spring_wall(robot) -> None:
    pose = robot.tool_pose(robot.q_home)
    wall_z = pose.translation[2] - 0.005
    stiffness, damping = 5000.0, 30.0

    def wall(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        depth = wall_z - tool.translation[2]
        wrench = np.zeros(6)
        if depth > 0.0:
            wrench[2] = max(stiffness * depth - damping * twist[2], 0.0)
        return wrench

    ctrl = Controller(robot)
    plant = PinocchioBackend(robot, environment=wall, substeps=8)
    state = plant.read()
    ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
    forces = []
    in_contact = False
    for _ in range(3000):
        prev = ctrl.command.tau_without_gravity.copy()
        if not in_contact:
            ctrl.tracking.reference.position[2] -= 0.02 * DT  # 2 cm/s toward the wall
            ctrl.tracking.reference.velocity[2] = -0.02
            if -state.f_ext[2] > 5.0:
                in_contact = True
                ctrl.tracking.reference.velocity[:] = 0.0
                ctrl.enter_contact(np.eye(3), 12.0)
        ctrl.step(state)
        _check_limits(ctrl, state, prev)
        plant.write(ctrl.command)
        state = plant.read()
        forces.append(-state.f_ext[2])
    assert in_contact
    assert np.mean(forces[-500:]) == pytest.approx(12.0, abs=0.1)
    assert np.std(forces[-500:]) < 0.1


@pytest.mark.parametrize(
    ("field", "mutate", "message"),
    [
        ("q", lambda s: s.q.__setitem__(2, np.nan), "finite"),
        ("dq", lambda s: s.dq.__setitem__(0, np.inf), "finite"),
        ("f_ext", lambda s: s.f_ext.__setitem__(5, np.nan), "finite"),
        ("dq", lambda s: setattr(s, "dq", np.zeros(6)), r"shape \(7,\)"),
        ("q", lambda s: s.q.__setitem__(3, 0.5), "joint 4"),
        ("t", lambda s: setattr(s, "t", float("nan")), "finite number"),
        ("t", lambda s: setattr(s, "t", None), "finite number"),
        ("q", lambda s: setattr(s, "q", s.q.astype(np.float32)), "float64"),
        ("dq", lambda s: setattr(s, "dq", np.zeros(14)[::2]), "contiguous"),
        ("f_ext", lambda s: setattr(s, "f_ext", np.zeros(5)), r"shape \(6,\)"),
    ],
)
@pytest.mark.parametrize("solver", ["active_set", "proxsuite"])
def test_bad_states_raise_naming_the_field_and_change_nothing(robot, field, mutate, message,
                                                              solver):
    """The active-set controller checks the state inside its fused call, proxsuite's before
    Pinocchio: either way the error names the field and no buffer of the controller moves."""
    ctrl = Controller(robot, ControllerConfig(solver=SolverSettings(name=solver)))
    assert (ctrl._fused is not None) == (solver == "active_set")
    good = RobotState.from_values(robot.q_home)
    ctrl.tracking.set_reference(robot.tool_pose(robot.q_home).translation)
    ctrl.step(good)
    buffers = {"parts": ctrl.parts_buffer, "problem": ctrl.problem.buffer,
               "command": ctrl._command_buffer, "x": ctrl.solver.result.x}
    if solver == "active_set":
        buffers["workspace"] = ctrl.solver.workspace  # type: ignore[attr-defined]
    before = {name: buffer.copy() for name, buffer in buffers.items()}
    cycle = ctrl.diagnostics.cycle
    bad = good.copy()
    mutate(bad)
    with pytest.raises(InvalidStateError, match=message) as info:
        ctrl.step(bad)
    assert info.value.field == field
    assert f"RobotState.{field}" in str(info.value)
    assert isinstance(info.value, ValueError)
    for name, buffer in buffers.items():
        np.testing.assert_array_equal(buffer, before[name], name)
    assert ctrl.diagnostics.cycle == cycle
    ctrl.step(good)  # and it steps on
    assert ctrl.diagnostics.status is SolveStatus.SOLVED


def test_failed_solve_returns_the_safe_rate_limited_torque(robot, monkeypatch) -> None:
    # proxsuite's solve, failing (tests/test_solver_choice.py fails the fused active-set step)
    ctrl = Controller(robot, ControllerConfig(solver=SolverSettings(name="proxsuite")))
    state = RobotState.from_values(robot.q_home, np.full(7, 0.3))
    ctrl.tracking.set_reference(robot.tool_pose(robot.q_home).translation)

    def fail(problem, reinitialise=False):
        ctrl.solver.result.status = SolveStatus.PRIMAL_INFEASIBLE
        return ctrl.solver.result

    monkeypatch.setattr(ctrl.solver, "solve", fail)
    tau = ctrl.step(state)
    g = robot.gravity(robot.q_home)
    assert ctrl.command.safe and ctrl.diagnostics.failures == 1
    assert np.all(np.isfinite(tau))
    # the braking hold (qpwipe.control.safe_stop) from rest's command: what it wants above
    # gravity, M ddq + C dq - d dq with ddq = -dq / brake_time, clipped to the rate limit
    cfg, dq = ctrl.config, state.dq
    data = robot.model.createData()
    M = pin.crba(robot.model, data, robot.q_home)
    M = np.triu(M) + np.triu(M, 1).T
    coriolis = pin.rnea(robot.model, data, robot.q_home, dq, np.zeros(7)) - g
    damping = np.minimum(cfg.safe_damping, 0.2 * np.diag(M) / cfg.dt)
    wanted = M @ (-dq / cfg.safe_brake_time_s) + coriolis - damping * dq
    np.testing.assert_allclose(tau - g, np.clip(wanted, -0.95, 0.95), atol=1e-12)
    assert np.count_nonzero(np.abs(wanted) > 0.95) >= 4  # the rate limit binds


def test_weights_and_gains_by_task_name(robot) -> None:
    ctrl = Controller(robot)
    ctrl.set_task_weight("posture", 0.01)
    assert ctrl.posture.weight == 0.01
    ctrl.set_task_gains("tracking", kp_pos=100.0, kd_pos=20.0)
    assert ctrl.tracking.kp_pos == 100.0
    with pytest.raises(TaskNotFound, match="tasks are"):
        ctrl.set_task_weight("elbow", 1.0)
    with pytest.raises(QpwipeValueError, match="regularization"):
        ctrl.set_task_weight("regularization", 0.0)
    with pytest.raises(QpwipeValueError, match="friction_compensation"):
        ControllerConfig(friction_compensation=2.0)


def test_torque_convention_of_the_command(robot) -> None:
    ctrl = Controller(robot)
    q = robot.q_home
    ctrl.tracking.set_reference(robot.tool_pose(q).translation + np.array([0.01, 0, 0]))
    ctrl.step(RobotState.from_values(q))
    cmd = ctrl.command
    np.testing.assert_allclose(cmd.gravity, robot.gravity(q), atol=1e-12)
    np.testing.assert_allclose(cmd.tau_total - cmd.gravity, cmd.tau_without_gravity)
    assert not cmd.safe


@pytest.mark.parametrize("how", ["config", "set_task_weight"])
def test_force_weight_zero_drops_the_force_row_and_keeps_the_normal_row(robot, how) -> None:
    """In contact, a force weight of 0 removes the row ``f_n = f_ref`` and nothing else: the
    normal-motion row has its own weight ``normal_weight`` and still damps the normal axis that
    tracking released. H changes by -w_f on f_n's diagonal only, g by w_f f_ref on f_n only;
    the normal row is ``normal_weight (n^T J_lin)^T (n^T J_lin)`` with Pinocchio's Jacobian."""
    q = robot.q_home + 0.05
    pose = robot.tool_pose(q)
    board = pin.exp3(np.array([0.1, -0.2, 0.3]))
    normal = board[:, 2]
    f_ext = np.concatenate([-7.0 * normal, np.zeros(3)])
    state = RobotState.from_values(q, np.full(7, 0.1), f_ext)

    def stepped(force_weight: float, normal_weight: float = 1.0) -> Controller:
        if how == "config":
            cfg = ControllerConfig(force_weight=force_weight, normal_weight=normal_weight)
            ctrl = Controller(robot, cfg)
        else:
            ctrl = Controller(robot, ControllerConfig(normal_weight=normal_weight))
            ctrl.set_task_weight("force", force_weight)
        ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
        ctrl.enter_contact(board, 8.0)
        ctrl.step(state)
        return ctrl

    full, zero, neither = stepped(0.6), stepped(0.0), stepped(0.0, normal_weight=0.0)
    expected_dH = np.zeros((8, 8))
    expected_dH[7, 7] = -0.6
    np.testing.assert_allclose(zero.problem.H - full.problem.H, expected_dH, rtol=0, atol=1e-12)
    expected_dg = np.zeros(8)
    expected_dg[7] = 0.6 * full.force.reference_force_n
    np.testing.assert_allclose(zero.problem.g - full.problem.g, expected_dg, rtol=0, atol=1e-9)
    model, data = robot.model, robot.model.createData()
    J = pin.computeFrameJacobian(model, data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
    nJ = normal @ J[:3]
    np.testing.assert_allclose(zero.problem.H[:7, :7] - neither.problem.H[:7, :7],
                               np.outer(nJ, nJ), rtol=0, atol=1e-9)
    assert np.abs(np.outer(nJ, nJ)).max() > 0.1  # the row is not negligible


@pytest.mark.slow
def test_warm_up_leaves_the_controller_as_it_was(robot) -> None:
    """A controller warmed up before its first step, and again halfway through a contact
    (integrators and the wrench filter running), answers every state as one never warmed up."""
    pose = robot.tool_pose(robot.q_home)
    wall_z = pose.translation[2] - 0.003

    def wall(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        wrench = np.zeros(6)
        depth = wall_z - tool.translation[2]
        if depth > 0.0:
            wrench[2] = max(5000.0 * depth - 30.0 * twist[2], 0.0)
        return wrench

    plain, warmed = Controller(robot), Controller(robot)
    plant = PinocchioBackend(robot, environment=wall, substeps=8)
    state = plant.read()
    for ctrl in (plain, warmed):
        ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
    warmed.warm_up(state)
    assert warmed.diagnostics.cycle == 0 and warmed.diagnostics.status is SolveStatus.NOT_RUN
    assert not warmed.tracking.integral.any() and warmed.force.integral == 0.0
    np.testing.assert_array_equal(warmed.tau_d_prev, 0.0)
    np.testing.assert_array_equal(warmed.command.tau_total, 0.0)
    worst = 0.0
    for k in range(1200):
        for ctrl in (plain, warmed):
            if k < 300:
                ctrl.tracking.reference.position[2] -= 0.02 * DT
                ctrl.tracking.reference.velocity[2] = -0.02
            elif k == 300:
                ctrl.tracking.reference.velocity[:] = 0.0
                ctrl.enter_contact(np.eye(3), 8.0)
        if k == 700:
            assert abs(warmed.force.integral) > 0.0
            before = (warmed.parts_buffer.copy(), warmed.diagnostics.cycle)
            warmed.warm_up(state, steps=5)
            np.testing.assert_array_equal(warmed.parts_buffer, before[0])
            assert warmed.diagnostics.cycle == before[1]
        plain.step(state)
        warmed.step(state)
        assert warmed.diagnostics.status is SolveStatus.SOLVED
        worst = max(worst, float(np.abs(warmed.command.tau_total - plain.command.tau_total).max()))
        plant.write(plain.command)
        state = plant.read()
    assert -state.f_ext[2] > 5.0  # the run did press on the wall
    assert worst < 1e-6  # N m: the solver's tolerance, against torques of tens of N m
    assert warmed.diagnostics.cycle == plain.diagnostics.cycle == 1200


def test_warm_up_rejects_bad_input_and_changes_nothing(robot) -> None:
    ctrl = Controller(robot)
    good = RobotState.from_values(robot.q_home)
    params = ctrl.parts_buffer.copy()
    with pytest.raises(QpwipeValueError, match="steps must be an int >= 1"):
        ctrl.warm_up(good, steps=0)
    with pytest.raises(QpwipeValueError, match="reference must be a PoseReference, got tuple"):
        ctrl.warm_up(good, reference=(np.zeros(3),))  # type: ignore[arg-type]
    bad = good.copy()
    bad.q[1] = np.nan
    with pytest.raises(InvalidStateError, match="finite"):
        ctrl.warm_up(bad)
    np.testing.assert_array_equal(ctrl.parts_buffer, params)
    assert ctrl.diagnostics.cycle == 0


def test_a_gain_assigned_directly_takes_effect_like_set_gains(robot) -> None:
    """``tracking.kp_pos = ...`` is what the law reads next, as ``set_task_gains`` is, in and
    out of contact."""
    assigned, by_api = Controller(robot), Controller(robot)
    pose = robot.tool_pose(robot.q_home)
    rng = np.random.default_rng(6)
    for ctrl in (assigned, by_api):
        ctrl.tracking.set_reference(pose.translation + 0.01, rotation=pose.rotation)
    assigned.tracking.kp_pos = 150.0
    assigned.tracking.kd_rot = 12.0
    by_api.set_task_gains("tracking", kp_pos=150.0, kd_rot=12.0)
    for k in range(40):
        if k == 20:
            for ctrl in (assigned, by_api):
                ctrl.enter_contact(np.eye(3), 6.0)
        state = RobotState.from_values(robot.q_home + rng.normal(size=7) * 0.01,
                                       rng.normal(size=7) * 0.05, rng.normal(size=6))
        assigned.step(state)
        by_api.step(state)
        np.testing.assert_allclose(assigned.command.tau_total, by_api.command.tau_total,
                                   rtol=0, atol=1e-8)


def test_tasks_of_ones_own_are_added_and_removed_by_name(robot) -> None:
    """A compiled task and its Python twin give the same QP and torques; the added task
    changes the QP by exactly its row; removing it restores the built-ins' QP."""
    plain = Controller(robot)
    fast = Controller(robot, tasks=[ElbowDamping(weight=0.05, kd=8.0)])
    slow = Controller(robot)
    slow.add_task(PythonElbowDamping(weight=0.05, kd=8.0))
    state = RobotState.from_values(robot.q_home, np.full(7, 0.2))
    pose = robot.tool_pose(robot.q_home)
    for ctrl in (plain, fast, slow):
        ctrl.tracking.set_reference(pose.translation + 0.005, rotation=pose.rotation)
        ctrl.step(state)
        assert ctrl.diagnostics.status is SolveStatus.SOLVED
    np.testing.assert_array_equal(fast.problem.H, slow.problem.H)
    np.testing.assert_array_equal(fast.problem.g, slow.problem.g)
    np.testing.assert_allclose(fast.command.tau_total, slow.command.tau_total, atol=1e-9)
    row = np.eye(8)[3]
    np.testing.assert_allclose(fast.problem.H - plain.problem.H, 0.05 * np.outer(row, row),
                               atol=1e-12)
    np.testing.assert_allclose(fast.problem.g - plain.problem.g, 0.05 * 8.0 * 0.2 * row,
                               atol=1e-12)
    x = fast.solver.result.x
    assert fast.diagnostics.task_residuals["elbow"] == pytest.approx(abs(x[3] + 8.0 * 0.2))
    assert isinstance(fast.task("elbow"), ElbowDamping)
    removed = fast.remove_task("elbow")
    assert isinstance(removed, ElbowDamping) and "elbow" not in fast.tasks
    assert "elbow" not in fast.diagnostics.task_residuals
    fast.reset()
    plain.reset()
    fast.step(state)
    plain.step(state)
    np.testing.assert_array_equal(fast.problem.H, plain.problem.H)


def test_adding_and_removing_tasks_refuses_what_it_cannot_do(robot) -> None:
    ctrl = Controller(robot, tasks=[ElbowDamping()])
    with pytest.raises(QpwipeValueError, match="a task named 'elbow' already exists"):
        ctrl.add_task(ElbowDamping())
    with pytest.raises(QpwipeValueError, match="a task must be a Task"):
        ctrl.add_task(object())  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="built-in task: set its weight to 0"):
        ctrl.remove_task("posture")
    with pytest.raises(TaskNotFound, match="tasks are"):
        ctrl.remove_task("wrist")

    class NotCompiled(ElbowDamping):
        rows_function = staticmethod(lambda *args: None)  # type: ignore[assignment]

    with pytest.raises(QpwipeValueError, match="rows_function must be compiled"):
        ctrl.add_task(NotCompiled(name="other"))

    class BadShape(PythonElbowDamping):
        def compute_qp_objective(self, terms, state, dt):  # type: ignore[no-untyped-def]
            return np.zeros((1, 7)), np.zeros(1), np.zeros(1)

    ctrl.add_task(BadShape(name="bad"))
    with pytest.raises(QpwipeValueError, match=r"task 'bad': compute_qp_objective must give"):
        ctrl.step(RobotState.from_values(robot.q_home))


def test_warm_up_takes_a_pose_reference_and_restores_added_tasks(robot) -> None:
    ctrl = Controller(robot, tasks=[ElbowDamping()])
    state = RobotState.from_values(robot.q_home, np.full(7, 0.1))
    pose = robot.tool_pose(robot.q_home)
    first = PoseReference()
    first.set(pose.translation + np.array([0.0, 0.01, 0.0]), np.array([0.0, 0.05, 0.0]),
              rotation=pose.rotation)
    ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
    elbow = ctrl.task("elbow")
    before = (ctrl.parts_buffer.copy(), elbow.buffer.copy())
    ctrl.warm_up(state, reference=first)
    np.testing.assert_array_equal(ctrl.parts_buffer, before[0])
    np.testing.assert_array_equal(elbow.buffer, before[1])
    assert ctrl.diagnostics.cycle == 0
    # the warm-up solved the first cycle's QP: the first real step is that QP again
    ctrl.tracking.reference.copy(first)
    ctrl.step(state)
    assert ctrl.diagnostics.iterations <= 2
