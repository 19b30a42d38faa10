"""Controller.step: equation of motion, hard limits, gravity at rest, closed loops, bad input."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.control.solver import SolveStatus
from qpwipe.errors import InvalidStateError, QpwipeValueError, TaskNotFound
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration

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
            # (the controller was reset: its wrench filter starts at this f_ext, so the
            # coefficient times the latest pressing force is the measured friction)
            v_ref = ctrl.tracking.v_ref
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
        ctrl.tracking.p_ref[:], ctrl.tracking.v_ref[:], ctrl.tracking.a_ref[:] = p, v, a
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
            ctrl.tracking.p_ref[2] -= 0.02 * DT  # 2 cm/s toward the wall
            ctrl.tracking.v_ref[2] = -0.02
            if -state.f_ext[2] > 5.0:
                in_contact = True
                ctrl.tracking.v_ref[:] = 0.0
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
    ],
)
def test_bad_states_raise_naming_the_field_and_change_nothing(robot, field, mutate, message):
    ctrl = Controller(robot)
    good = RobotState.from_values(robot.q_home)
    ctrl.tracking.set_reference(robot.tool_pose(robot.q_home).translation)
    ctrl.step(good)
    before = (ctrl.command.tau_total.copy(), ctrl.tau_d_prev.copy(), ctrl.diagnostics.cycle)
    bad = good.copy()
    mutate(bad)
    with pytest.raises(InvalidStateError, match=message) as info:
        ctrl.step(bad)
    assert info.value.field == field
    assert f"RobotState.{field}" in str(info.value)
    assert isinstance(info.value, ValueError)
    np.testing.assert_array_equal(ctrl.command.tau_total, before[0])
    np.testing.assert_array_equal(ctrl.tau_d_prev, before[1])
    assert ctrl.diagnostics.cycle == before[2]


def test_failed_solve_returns_the_safe_rate_limited_torque(robot, monkeypatch) -> None:
    ctrl = Controller(robot)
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


def test_fused_assembly_equals_the_generic_task_path(robot) -> None:
    """step's fused QP assembly builds exactly the H, g, C, l, u, lb, ub of the tasks' generic
    ``compute_qp_objective`` path, in and out of contact, with non-unit weights."""
    rng = np.random.default_rng(8)
    for i in range(30):
        q = random_configuration(robot, rng, margin=0.1)
        state = RobotState.from_values(q, rng.uniform(-1, 1, 7), rng.normal(size=6) * 4)
        pose = robot.tool_pose(q)
        a, b = Controller(robot), Controller(robot)
        for ctrl in (a, b):
            ctrl.set_task_weight("tracking", 2.5)
            ctrl.set_task_weight("posture", 0.01)
            ctrl.set_task_weight("force", 0.7)
            ctrl.tracking.set_reference(pose.translation + 0.01, rng.normal(size=3) * 0 + 0.1,
                                        rotation=pose.rotation)
            if i % 2:
                ctrl.enter_contact(pin.exp3(np.array([0.1, -0.2, 0.3])), 8.0)
        generic = b.build_problem_generic(state)
        a.check_state(state)
        a.terms.update(state.q, state.dq)
        a._build(state)
        fused = a.problem
        for name in ("H", "g", "C", "l", "u", "lb", "ub"):
            np.testing.assert_allclose(getattr(fused, name), getattr(generic, name),
                                       rtol=1e-10, atol=1e-9, err_msg=name)


def test_vectorised_bounds_match_a_scalar_reference() -> None:
    from qpwipe.control.constraints import JointAccelerationBounds
    from qpwipe.robot.limits import PANDA_LIMITS as L

    bounds = JointAccelerationBounds(L, DT, position_margin_rad=0.02, velocity_margin=0.05,
                                     braking_fraction=0.5)
    rng = np.random.default_rng(4)
    for _ in range(200):
        q = rng.uniform(L.q_min - 0.01, L.q_max + 0.01)
        dq = rng.uniform(-1, 1, 7) * L.dq_max
        lo, up = bounds.update(q, dq)
        for j in range(7):
            qmax, qmin = L.q_max[j] - 0.02, L.q_min[j] + 0.02
            vmax, ab = L.dq_max[j] * 0.95, L.ddq_max[j] * 0.5
            d_up = qmax - q[j] - dq[j] * DT
            u = min((vmax - dq[j]) / DT, 2 * d_up / DT**2,
                    (np.sqrt(2 * ab * max(d_up, 0.0)) - dq[j]) / DT)
            d_lo = q[j] + dq[j] * DT - qmin
            lw = max((-vmax - dq[j]) / DT, -2 * d_lo / DT**2,
                     (-np.sqrt(2 * ab * max(d_lo, 0.0)) - dq[j]) / DT)
            assert up[j] == pytest.approx(u, rel=1e-9, abs=1e-6)
            assert lo[j] == pytest.approx(min(lw, u), rel=1e-9, abs=1e-6)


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
    assert not warmed.tracking._integral.any() and warmed.force._integral == 0.0
    np.testing.assert_array_equal(warmed.tau_d_prev, 0.0)
    np.testing.assert_array_equal(warmed.command.tau_total, 0.0)
    worst = 0.0
    for k in range(1200):
        for ctrl in (plain, warmed):
            if k < 300:
                ctrl.tracking.p_ref[2] -= 0.02 * DT
                ctrl.tracking.v_ref[2] = -0.02
            elif k == 300:
                ctrl.tracking.v_ref[:] = 0.0
                ctrl.enter_contact(np.eye(3), 8.0)
        if k == 700:
            assert abs(warmed.force._integral) > 0.0
            before = (warmed._params.copy(), warmed.diagnostics.cycle)
            warmed.warm_up(state, steps=5)
            np.testing.assert_array_equal(warmed._params, before[0])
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
    params = ctrl._params.copy()
    with pytest.raises(QpwipeValueError, match="steps must be an int >= 1"):
        ctrl.warm_up(good, steps=0)
    with pytest.raises(QpwipeValueError, match=r"reference must be a tuple \(p, v, a, R, w, dw\)"):
        ctrl.warm_up(good, reference=(np.zeros(3),))  # type: ignore[arg-type]
    bad = good.copy()
    bad.q[1] = np.nan
    with pytest.raises(InvalidStateError, match="finite"):
        ctrl.warm_up(bad)
    np.testing.assert_array_equal(ctrl._params, params)
    assert ctrl.diagnostics.cycle == 0


def test_the_contact_switch_does_what_the_tasks_own_setters_do(robot) -> None:
    """A prepared contact switch (one compiled scatter) leaves the controller exactly as the
    tasks' checked setters do, in and out of contact, and the torques agree cycle by cycle."""
    board = pin.exp3(np.array([0.2, -0.1, 0.4]))
    weights = np.array([1.0, 0.8, 0.0, 0.5, 0.5, 2.0])
    by_setters, by_switch = Controller(robot), Controller(robot)
    switch = by_switch.contact_switch(board, weights)
    pose = robot.tool_pose(robot.q_home)
    for ctrl in (by_setters, by_switch):
        ctrl.tracking.set_reference(pose.translation, rotation=pose.rotation)
    rng = np.random.default_rng(4)

    def run(cycles: int) -> None:
        for _ in range(cycles):
            state = RobotState.from_values(robot.q_home + rng.normal(size=7) * 0.01,
                                           rng.normal(size=7) * 0.05, rng.normal(size=6) * 3)
            by_setters.step(state)
            by_switch.step(state)
            # the solver's rounding (memory alignment) differs between two controllers
            np.testing.assert_allclose(by_switch.command.tau_total,
                                       by_setters.command.tau_total, rtol=0, atol=1e-8)

    def same() -> None:
        # what a switch sets, exactly; the rest (integrators, the last command) to the
        # solver's rounding
        for task, name in (("tracking", "selection_rotation"), ("tracking", "axis_weights"),
                           ("tracking", "_sqrt_w"), ("tracking", "_selected"),
                           ("force", "normal")):
            np.testing.assert_array_equal(getattr(getattr(by_switch, task), name),
                                          getattr(getattr(by_setters, task), name), name)
        assert by_switch.in_contact == by_setters.in_contact
        assert by_switch.force.desired_force_n == by_setters.force.desired_force_n
        np.testing.assert_allclose(by_switch._params, by_setters._params, rtol=0, atol=1e-8)

    run(20)
    for force in (8.0, 11.5):
        by_setters.tracking.set_selection(board, weights)
        by_setters.force.set_desired_force(force)
        by_setters.force.activate(board[:, 2])
        switch.enter(force)
        same()
        assert by_switch.in_contact and by_switch.force.desired_force_n == force
        np.testing.assert_allclose(by_switch.tracking._sqrt_w[:, 0], np.sqrt(weights))
        run(30)
        by_setters.tracking.set_selection(board, np.ones(6))
        by_setters.force.deactivate()
        switch.leave()
        same()
        assert not by_switch.in_contact and by_switch.force._integral == 0.0
        run(10)
    # enter() without a force keeps the task's desired force
    by_switch.force.set_desired_force(3.0)
    switch.enter()
    assert by_switch.force.desired_force_n == 3.0 and by_switch.in_contact


def test_the_contact_switch_refuses_bad_input_and_changes_nothing(robot) -> None:
    ctrl = Controller(robot)
    with pytest.raises(QpwipeValueError, match="board_rotation must be a rotation matrix"):
        ctrl.contact_switch(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(QpwipeValueError, match=r"board_rotation must have shape \(3, 3\)"):
        ctrl.contact_switch(np.eye(2))
    with pytest.raises(QpwipeValueError, match="axis_weights must be >= 0"):
        ctrl.contact_switch(np.eye(3), np.array([1.0, 1.0, -0.1, 1.0, 1.0, 1.0]))
    with pytest.raises(QpwipeValueError, match="axis_weights must have shape"):
        ctrl.contact_switch(np.eye(3), np.ones(5))
    switch = ctrl.contact_switch(np.eye(3))
    params = ctrl._params.copy()
    with pytest.raises(QpwipeValueError, match="exceeds the task's max_force_n"):
        switch.enter(ctrl.force.max_force_n + 1.0)
    with pytest.raises(QpwipeValueError, match="desired force must be >= 0"):
        switch.enter(-1.0)
    with pytest.raises(QpwipeValueError, match="desired force must be finite"):
        ctrl.enter_contact(np.eye(3), math.nan)
    np.testing.assert_array_equal(ctrl._params, params)
    assert not ctrl.in_contact


def test_a_gain_assigned_directly_takes_effect_like_set_gains(robot) -> None:
    """``tracking.kp_pos = ...`` refreshes the per-axis gains the assembly reads, as
    ``set_task_gains`` does, in and out of contact (the contact switch no longer refreshes
    them as a side effect)."""
    assigned, by_api = Controller(robot), Controller(robot)
    pose = robot.tool_pose(robot.q_home)
    rng = np.random.default_rng(6)
    for ctrl in (assigned, by_api):
        ctrl.tracking.set_reference(pose.translation + 0.01, rotation=pose.rotation)
    assigned.tracking.kp_pos = 150.0
    assigned.tracking.kd_rot = 12.0
    by_api.set_task_gains("tracking", kp_pos=150.0, kd_rot=12.0)
    np.testing.assert_array_equal(assigned.tracking._kp6, [150.0] * 3 + [400.0] * 3)
    np.testing.assert_array_equal(assigned.tracking._kd6, [60.0] * 3 + [12.0] * 3)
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


def test_the_contact_switch_is_a_read_only_snapshot(robot) -> None:
    switch = Controller(robot).contact_switch(np.eye(3))
    for array in (switch.rotation, switch.contact_weights, switch.normal):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 2.0


def _sliding_contact(robot, config: ControllerConfig | None = None):
    """A controller pressing on a tilted board while its reference slides along board x."""
    q = robot.q_home.copy()
    ctrl = Controller(robot, config)
    board = pin.exp3(np.array([0.1, -0.2, 0.3]))
    pose = robot.tool_pose(q)
    ctrl.tracking.set_reference(pose.translation, board[:, 0] * 0.1, rotation=pose.rotation)
    ctrl.enter_contact(board, 10.0)
    return ctrl, q, board


def _wrench(board: np.ndarray, pressing_n: float, friction_n: float) -> np.ndarray:
    """Franka's sign: pressing along -n, the pad's friction pushing the board along +u."""
    f = np.zeros(6)
    f[:3] = -pressing_n * board[:, 2] + friction_n * board[:, 0]
    return f


@pytest.mark.slow
def test_friction_feedforward_is_the_filtered_coefficient_times_the_latest_force(robot) -> None:
    """The fed-forward friction, on both paths, against an independent computation: the
    first-order filter in closed form over the whole history, ``w_k = (1 - a)^k x_0 +
    sum_j a (1 - a)^(k - j) x_j`` (``a = 1 - exp(-2 pi f_c T)``), its friction over its
    pressing force capped at ``friction_max_coefficient``, times the latest pressing force."""
    config = ControllerConfig(friction_max_coefficient=0.8)
    fused, q, board = _sliding_contact(robot, config)
    generic, _, _ = _sliding_contact(robot, config)
    a = 1.0 - math.exp(-2.0 * math.pi * config.wrench_filter_hz * config.dt)
    rng = np.random.default_rng(3)
    pressing = 10.0 + rng.normal(size=400) * 2.0
    friction = (0.3 + 0.8 * (np.arange(400) > 200)) * pressing + rng.normal(size=400) * 0.5
    u = board[:, 0]
    capped = 0
    for k in range(400):
        state = RobotState.from_values(q, np.zeros(7), _wrench(board, pressing[k], friction[k]),
                                       t=k * DT)
        fused.step(state)
        generic.build_problem_generic(state)
        weights = a * (1.0 - a) ** (k - np.arange(k + 1))
        weights[0] = (1.0 - a) ** k
        along_f, pressing_f = weights @ friction[:k + 1], weights @ pressing[:k + 1]
        coefficient = min(along_f / pressing_f, 0.8)
        capped += coefficient == 0.8
        expected = coefficient * pressing[k] * u
        np.testing.assert_allclose(fused._friction_force, expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(generic._friction_force, expected, rtol=1e-9, atol=1e-12)
    assert 50 < capped < 200  # both sides of the cap were exercised


def test_friction_feedforward_follows_a_step_of_the_pressing_force_at_once(robot) -> None:
    """Coulomb friction ``mu N`` moves with the normal force in the same instant: with the
    board's friction coefficient steady at 0.7, a step of the pressing force from 10 to 14 N
    changes the fed-forward friction to 0.7 x 14 N on that very cycle (what the wrench filter
    only reaches after tens of cycles), so it cancels the friction's response to the normal
    force, whose lag makes the contact chatter at period 2 (docs/formulation.md)."""
    ctrl, q, board = _sliding_contact(robot)
    for k in range(300):
        pressing = 10.0 if k < 200 else 14.0
        state = RobotState.from_values(q, np.zeros(7), _wrench(board, pressing, 0.7 * pressing),
                                       t=k * DT)
        ctrl.step(state)
        magnitude = float(np.linalg.norm(ctrl._friction_force))
        assert magnitude == pytest.approx(0.7 * pressing, rel=1e-9), k
        np.testing.assert_allclose(ctrl._friction_force / magnitude, board[:, 0], atol=1e-12)


@pytest.mark.parametrize(("pressing_n", "friction_n", "v_scale"), [
    (10.0, -3.0, 1.0),   # the board pushes the pad along the motion: nothing fed forward
    (-2.0, 1.0, 1.0),    # pulling off the board
    (10.0, 5.0, 0.0),    # the reference at rest
])
def test_friction_feedforward_is_off_where_it_would_feed_back(robot, pressing_n, friction_n,
                                                               v_scale) -> None:
    ctrl, q, board = _sliding_contact(robot)
    ctrl.tracking.v_ref[:3] *= v_scale
    state = RobotState.from_values(q, np.zeros(7), _wrench(board, pressing_n, friction_n))
    ctrl.step(state)
    np.testing.assert_array_equal(ctrl._friction_force, 0.0)
