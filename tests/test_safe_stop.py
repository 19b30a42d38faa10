"""The safe hold brakes every joint to rest through the arm's dynamics (qpwipe.control.safe_stop).

Checked against the formula computed here with Pinocchio, and in closed loop on the rigid-body
plant (qpwipe.backends.pinocchio_sim) from a state moving at half of every joint's velocity
limit: the arm comes to rest within a bound computed from the limits, no joint speeds up, and
it stops in a fraction of the distance the former damping-only hold needed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import RobotModel


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


def expected_hold(robot: RobotModel, cfg: ControllerConfig, q, dq, tau_d_prev) -> np.ndarray:
    """The braking hold from its definition, with Pinocchio's own functions."""
    model, data = robot.model, robot.model.createData()
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(model, data, q, dq, np.zeros(7))
    g = pin.computeGeneralizedGravity(model, data, q)
    ddq = np.clip(-dq / cfg.safe_brake_time_s, -robot.limits.ddq_max, robot.limits.ddq_max)
    damping = np.minimum(cfg.safe_damping, 0.2 * np.diag(M) / cfg.dt)
    tau = M @ ddq + h - damping * dq
    tau_max = robot.limits.tau_max * (1.0 - cfg.torque_margin)
    step = robot.limits.dtau_max * cfg.dt * (1.0 - cfg.rate_margin)
    lower = np.maximum.reduce([-tau_max, g - tau_max, g + tau_d_prev - step])
    upper = np.minimum.reduce([tau_max, g + tau_max, g + tau_d_prev + step])
    return np.clip(tau, np.minimum(lower, upper), upper)


@pytest.mark.parametrize("seed", range(4))
def test_the_hold_is_the_braking_law_at_random_states(robot: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cfg = ControllerConfig()
    controller = Controller(robot, cfg)
    plant = PinocchioBackend(robot)
    state = plant.reset()
    lo, hi = robot.limits.q_min + 0.1, robot.limits.q_max - 0.1
    for _ in range(5):
        state.q[:] = rng.uniform(lo, hi)
        state.dq[:] = rng.uniform(-0.6, 0.6) * robot.limits.dq_max
        previous = controller.tau_d_prev.copy()
        tau = controller.hold(state)
        expected = expected_hold(robot, cfg, state.q, state.dq, previous)
        np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-9)
        assert controller.command.safe


def test_at_rest_the_hold_is_the_gravity_torque(robot: RobotModel) -> None:
    controller = Controller(robot)
    state = PinocchioBackend(robot).reset()
    tau = controller.hold(state)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), state.q)
    np.testing.assert_allclose(tau, g, rtol=0, atol=1e-12)
    np.testing.assert_allclose(controller.command.tau_without_gravity, 0.0, atol=1e-12)


def stop_from_motion(robot: RobotModel, controller: Controller, hold, cycles: int):
    """Run ``hold`` on the rigid-body plant from home moving at half of every joint's velocity
    limit, with the last command the torque of that motion at zero acceleration; return the
    velocities [rad/s] and positions [rad] of every cycle."""
    plant = PinocchioBackend(robot)
    state = plant.reset()
    state.dq[:] = 0.5 * robot.limits.dq_max * np.array([1, -1, 1, -1, 1, -1, 1])
    data = robot.model.createData()
    coriolis = pin.rnea(robot.model, data, state.q, state.dq, np.zeros(7)) - \
        pin.computeGeneralizedGravity(robot.model, data, state.q)
    controller.tau_d_prev[:] = coriolis
    dq, q = [state.dq.copy()], [state.q.copy()]
    for _ in range(cycles):
        hold(state)
        plant.write(controller.command)
        state = plant.read()
        dq.append(state.dq.copy())
        q.append(state.q.copy())
    return np.array(dq), np.array(q)


def test_the_hold_brakes_a_moving_arm_to_rest_within_the_limits_bound(robot: RobotModel) -> None:
    """From half of every velocity limit: no joint speeds up by more than 5 % of its limit
    (the torque-rate limit delays the braking torques unevenly, and the joints are coupled), every
    joint is at rest (< 0.01 rad/s) within the time the acceleration limit needs plus the
    torque-rate ramp plus five time constants, and the torque stays in its box on every
    cycle (the plant refuses a torque beyond its limits)."""
    cfg = ControllerConfig()
    controller = Controller(robot, cfg)
    dq, _ = stop_from_motion(robot, controller, controller.hold, cycles=600)
    speed = np.abs(dq)
    gain = speed.max(axis=0) - speed[0]
    assert np.all(gain <= 0.05 * robot.limits.dq_max), gain / robot.limits.dq_max
    v0, a_max = speed[0], robot.limits.ddq_max
    ramp_s = robot.limits.tau_max / (robot.limits.dtau_max * (1 - cfg.rate_margin))
    bound_s = float(np.max(v0 / a_max)) + 0.05 + 5 * cfg.safe_brake_time_s
    at_rest = np.all(speed < 0.01, axis=1)
    first = int(np.argmax(at_rest))
    assert at_rest[first] and np.all(at_rest[first:])
    assert first * cfg.dt <= bound_s, (first * cfg.dt, bound_s, ramp_s)


@pytest.mark.slow
def test_the_braking_stops_in_a_fraction_of_the_damping_only_distance(robot: RobotModel) -> None:
    """The damping-only hold (gravity, joint damping, the same rate limit) lets the same
    motion coast several times further."""
    cfg = ControllerConfig()
    braking = Controller(robot, cfg)
    _, q_brake = stop_from_motion(robot, braking, braking.hold, cycles=1500)
    damping = Controller(robot, cfg)

    def damping_only(state) -> None:
        damping.terms.update(state.q, state.dq)
        tau_d = np.clip(-cfg.safe_damping * state.dq, damping.tau_d_prev - 0.95,
                        damping.tau_d_prev + 0.95)
        damping.command.set_total(damping.terms.g + tau_d, damping.terms.g)
        damping.tau_d_prev[:] = tau_d

    _, q_damp = stop_from_motion(robot, damping, damping_only, cycles=1500)
    travel_brake = np.abs(q_brake[-1] - q_brake[0])
    travel_damp = np.abs(q_damp[-1] - q_damp[0])
    assert np.max(travel_brake) < 0.5 * np.max(travel_damp), (travel_brake, travel_damp)
    assert np.all(travel_brake < 0.35), travel_brake


def test_a_bad_brake_time_is_refused_naming_the_key() -> None:
    with pytest.raises(QpwipeValueError, match="safe_brake_time_s"):
        ControllerConfig(safe_brake_time_s=0.0)
