"""The franka_ros Cartesian impedance baseline against an independent computation of its law.

The reference here recomputes everything from Pinocchio and NumPy directly (Jacobian, gravity,
Coriolis as ``nle - g``, the quaternion orientation error the way franka_ros writes it with
Eigen, the nullspace projector with a pseudo-inverse), sharing no code with
:mod:`qpwipe.baselines.impedance`, whose compiled law solves with ``J J^T`` instead. They agree
to 1e-12 N m on every cycle here: the pseudo-inverse's own rounding is ~1e-13 N m for these
states (the solve is closer still to exact arithmetic, see the null-space tests).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.baselines._impedance_law import nullspace_torque
from qpwipe.baselines.impedance import ImpedanceConfig, ImpedanceController
from qpwipe.errors import InvalidStateError, QpwipeValueError
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState
from tests.conftest import random_configuration


# ------------------------------------------------------------------ independent reference
def _quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Shepperd's method)."""
    tr = float(np.trace(R))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    return out / np.linalg.norm(out)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of ``(w, x, y, z)`` quaternions."""
    w1, v1 = a[0], a[1:]
    w2, v2 = b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def _orientation_error(R: np.ndarray, R_d: np.ndarray) -> np.ndarray:
    """franka_ros: align the sign of q to q_d, error = q^-1 q_d, e = -R vec(error)."""
    q, q_d = _quat_from_matrix(R), _quat_from_matrix(R_d)
    if q @ q_d < 0.0:
        q = -q
    q_inv = np.concatenate([[q[0]], -q[1:]])
    err = _quat_mul(q_inv, q_d)
    return -R @ err[1:]


def _exact_nullspace(J: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(I - J^T (J J^T)^-1 J) v`` in exact rational arithmetic (J of full row rank)."""
    Jf = [[Fraction(x) for x in row] for row in J]
    vf = [Fraction(x) for x in v]
    n = len(vf)
    A = [[sum(Jf[r][k] * Jf[c][k] for k in range(n)) for c in range(6)] for r in range(6)]
    b = [sum(Jf[r][k] * vf[k] for k in range(n)) for r in range(6)]
    for c in range(6):  # Gauss-Jordan, exact
        pivot = next(r for r in range(c, 6) if A[r][c] != 0)
        A[c], A[pivot], b[c], b[pivot] = A[pivot], A[c], b[pivot], b[c]
        for r in range(6):
            if r != c and A[r][c] != 0:
                f = A[r][c] / A[c][c]
                A[r] = [A[r][i] - f * A[c][i] for i in range(6)]
                b[r] -= f * b[c]
    y = [b[r] / A[r][r] for r in range(6)]
    return np.array([float(vf[k] - sum(Jf[r][k] * y[r] for r in range(6))) for k in range(n)])


def _reference_law(robot: RobotModel, q: np.ndarray, dq: np.ndarray, p_d: np.ndarray,
                   R_d: np.ndarray, k_t: float, k_r: float, k_dt: float, k_dr: float,
                   k_ns: float, q_ns: np.ndarray, exact_nullspace: bool = False
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``(tau_d, g)``: the impedance law without gravity, and gravity, at ``(q, dq)``.

    The null-space projection uses ``pinv``, or exact rational arithmetic with
    ``exact_nullspace``: pinv's own rounding is ``~eps cond(J) |v|``, 5e-12 N m at some of the
    random states below (cond(J) ~ 600, |v| ~ 50 N m), too much for a 1e-12 comparison."""
    model = robot.model
    data = model.createData()
    frame = robot.tool_frame_id
    pin.framesForwardKinematics(model, data, q)
    pose = data.oMf[frame]
    J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    nle = pin.nonLinearEffects(model, data, q, dq).copy()
    coriolis = nle - g
    e = np.concatenate([pose.translation - p_d, _orientation_error(pose.rotation, R_d)])
    K = np.diag([k_t] * 3 + [k_r] * 3)
    D = np.diag(2.0 * np.sqrt([k_dt] * 3 + [k_dr] * 3))
    tau_task = J.T @ (-K @ e - D @ (J @ dq))
    v = k_ns * (q_ns - q) - 2.0 * math.sqrt(k_ns) * dq
    if exact_nullspace:
        tau_null = _exact_nullspace(J, v)
    else:
        tau_null = (np.eye(7) - J.T @ np.linalg.pinv(J.T)) @ v
    return tau_task + tau_null + coriolis, g


def _random_case(robot: RobotModel, rng: np.random.Generator):
    q = random_configuration(robot, rng, margin=0.15)
    dq = rng.uniform(-1.0, 1.0, 7)
    pose = robot.tool_pose(q)
    p_d = pose.translation + rng.uniform(-0.05, 0.05, 3)
    R_d = pose.rotation @ pin.exp3(rng.uniform(-0.4, 0.4, 3))
    return q, dq, p_d, R_d


# ------------------------------------------------------------------------------ the law
@pytest.mark.parametrize("seed", range(6))
def test_step_equals_the_law_at_random_states(robot: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(seed)
    k_t, k_r = rng.uniform(50.0, 400.0), rng.uniform(5.0, 30.0)
    k_dt = float(rng.uniform(50.0, 400.0)) if seed % 2 else None
    k_ns = float(rng.uniform(0.0, 20.0))
    cfg = ImpedanceConfig(translational_stiffness=k_t, rotational_stiffness=k_r,
                          damping_stiffness=k_dt, nullspace_stiffness=k_ns, filter_factor=1.0)
    for _ in range(5):
        q, dq, p_d, R_d = _random_case(robot, rng)
        expected, g = _reference_law(robot, q, dq, p_d, R_d, k_t, k_r,
                                     k_t if k_dt is None else k_dt, k_r, k_ns, robot.q_home,
                                     exact_nullspace=True)
        ctrl = ImpedanceController(robot, cfg)
        # Start within one rate step of the law so that the saturation lets it through.
        ctrl.reset(expected + rng.uniform(-0.9, 0.9, 7))
        ctrl.set_target(p_d, R_d)
        tau = ctrl.step(RobotState.from_values(q, dq))
        np.testing.assert_allclose(ctrl.command.tau_without_gravity, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ctrl.command.gravity, g, rtol=0, atol=1e-12)
        np.testing.assert_allclose(tau, expected + g, rtol=0, atol=1e-12)
        assert ctrl.command.safe is False


def test_new_targets_act_from_the_next_cycle_with_filter_one(robot: RobotModel) -> None:
    """franka_ros filters the targets after computing the torque: with filter_factor = 1 the
    target set before cycle k is the equilibrium of cycle k + 1."""
    rng = np.random.default_rng(7)
    cfg = ImpedanceConfig(translational_stiffness=300.0, rotational_stiffness=20.0,
                          nullspace_stiffness=0.5, filter_factor=1.0)
    ctrl = ImpedanceController(robot, cfg)
    q, dq, p_prev, R_prev = _random_case(robot, rng)
    ctrl.set_target(p_prev, R_prev)  # the first target initialises the equilibrium
    ctrl.step(RobotState.from_values(q, dq))
    for _ in range(4):
        q, dq, p_new, R_new = _random_case(robot, rng)
        expected, _ = _reference_law(robot, q, dq, p_prev, R_prev, 300.0, 20.0, 300.0, 20.0,
                                     0.5, robot.q_home)
        ctrl.reset(expected + rng.uniform(-0.5, 0.5, 7))
        # reset() forgets the filter; re-initialise it on the previous target, then set the new
        ctrl.set_target(p_prev, R_prev)
        ctrl.set_target(p_new, R_new)
        ctrl.step(RobotState.from_values(q, dq))
        np.testing.assert_allclose(ctrl.command.tau_without_gravity, expected, atol=1e-8)
        np.testing.assert_allclose(ctrl.position_d, p_new, atol=1e-12)
        np.testing.assert_allclose(ctrl.quat_d.matrix(), R_new, atol=1e-9)
        p_prev, R_prev = p_new, R_new


def test_default_filter_moves_the_equilibrium_by_the_factor(robot: RobotModel) -> None:
    ctrl = ImpedanceController(robot, ImpedanceConfig(filter_factor=0.005))
    state = RobotState.from_values(robot.q_home)
    ctrl.step(state)  # initialises the equilibrium at the current pose
    start = ctrl.position_d.copy()
    ctrl.set_target(start + np.array([0.1, 0.0, 0.0]))
    ctrl.step(state)
    np.testing.assert_allclose(ctrl.position_d - start, [0.0005, 0.0, 0.0], atol=1e-12)


def test_torque_rate_saturation_when_the_law_jumps(robot: RobotModel) -> None:
    rng = np.random.default_rng(11)
    cfg = ImpedanceConfig(translational_stiffness=400.0, rotational_stiffness=30.0,
                          filter_factor=1.0, max_torque_step_nm=1.0)
    q, dq, p_d, R_d = _random_case(robot, rng)
    law_a, _ = _reference_law(robot, q, dq, p_d, R_d, 400.0, 30.0, 400.0, 30.0, 0.5,
                              robot.q_home)
    ctrl = ImpedanceController(robot, cfg)
    ctrl.reset(law_a + 0.3)
    ctrl.set_target(p_d, R_d)
    ctrl.step(RobotState.from_values(q, dq))
    np.testing.assert_allclose(ctrl.command.tau_without_gravity, law_a, atol=1e-8)
    # A far target: the law jumps by much more than 1 N m on several joints.
    p_far = p_d + np.array([0.15, -0.15, 0.1])
    law_b, g_b = _reference_law(robot, q, dq, p_far, R_d, 400.0, 30.0, 400.0, 30.0, 0.5,
                                robot.q_home)
    jump = law_b - law_a
    assert np.max(np.abs(jump)) > 5.0
    ctrl.set_target(p_far, R_d)
    ctrl.step(RobotState.from_values(q, dq))
    first = ctrl.command.tau_without_gravity.copy()
    np.testing.assert_allclose(first, law_a, atol=1e-8)  # p_far acts from the next cycle
    previous = first
    for _ in range(8):
        ctrl.step(RobotState.from_values(q, dq))
        tau = ctrl.command.tau_without_gravity.copy()
        np.testing.assert_allclose(tau, previous + np.clip(law_b - previous, -1.0, 1.0),
                                   atol=1e-8)
        assert np.all(np.abs(tau - previous) <= 1.0 + 1e-9)
        np.testing.assert_allclose(ctrl.command.tau_total, tau + g_b, atol=1e-8)
        previous = tau
    big = np.abs(jump) > 8.0
    assert np.any(big)
    np.testing.assert_allclose(previous[big] - law_a[big], 8.0 * np.sign(jump[big]), atol=1e-8)


def test_damping_follows_damping_stiffness_not_k(robot: RobotModel) -> None:
    """The seed's setting: K varies, D stays at 2 sqrt(200) per translational axis."""
    for k in (230.0, 250.0, 270.0):
        ctrl = ImpedanceController(robot, ImpedanceConfig(translational_stiffness=k,
                                                          damping_stiffness=200.0))
        np.testing.assert_allclose(ctrl.damping[:3], 2.0 * math.sqrt(200.0))
        np.testing.assert_allclose(ctrl.stiffness[:3], k)
        np.testing.assert_allclose(ctrl.damping[3:], 2.0 * math.sqrt(10.0))


class _ReferenceController:
    """The whole cycle in plain numpy, state included: :func:`_reference_law`, then the rate
    saturation, then franka_ros' filters (stiffness, position, and a textbook slerp of the
    orientation, shortest path)."""

    def __init__(self, robot: RobotModel, cfg: ImpedanceConfig) -> None:
        self.robot, self.cfg = robot, cfg
        self.k = np.array([cfg.translational_stiffness] * 3 + [cfg.rotational_stiffness] * 3)
        self.k_target = self.k.copy()
        self.tau_prev = np.zeros(7)
        self.p_d: np.ndarray | None = None
        self.quat_d = np.array([1.0, 0.0, 0.0, 0.0])
        self.p_target, self.R_target = np.zeros(3), np.eye(3)

    def set_target(self, p: np.ndarray, R: np.ndarray) -> None:
        self.p_target, self.R_target = p.copy(), R.copy()
        if self.p_d is None:
            self.p_d, self.quat_d = p.copy(), _quat_from_matrix(R)

    def step(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        cfg = self.cfg
        R_d = pin.Quaternion(self.quat_d[0], *self.quat_d[1:]).matrix()
        law, g = _reference_law(self.robot, q, dq, self.p_d, R_d, self.k[0], self.k[3],
                                cfg.translational_stiffness, cfg.rotational_stiffness,
                                cfg.nullspace_stiffness, self.robot.q_home)
        step = cfg.max_torque_step_nm
        self.tau_prev = self.tau_prev + np.clip(law - self.tau_prev, -step, step)
        a = cfg.filter_factor
        self.k = self.k + a * (self.k_target - self.k)
        self.p_d = self.p_d + a * (self.p_target - self.p_d)
        target = _quat_from_matrix(self.R_target)
        if target @ self.quat_d < 0.0:
            target = -target
        theta = math.acos(min(1.0, float(target @ self.quat_d)))
        if theta < 1e-9:
            self.quat_d = (1.0 - a) * self.quat_d + a * target
        else:
            self.quat_d = (math.sin((1.0 - a) * theta) * self.quat_d
                           + math.sin(a * theta) * target) / math.sin(theta)
        return self.tau_prev + g


@pytest.mark.slow
def test_a_closed_loop_run_equals_the_numpy_reference_on_every_cycle(robot: RobotModel) -> None:
    """600 cycles on a Pinocchio plant (the compiled controller drives it): a target moving on
    a circle with a turning orientation, a stiffness change half-way, the rate saturation active
    in the first cycles; every torque equals the reference's to 1e-12 N m."""
    cfg = ImpedanceConfig(translational_stiffness=300.0, rotational_stiffness=20.0,
                          nullspace_stiffness=2.0, filter_factor=0.05)
    ctrl = ImpedanceController(robot, cfg)
    ref = _ReferenceController(robot, cfg)
    plant = PinocchioBackend(robot)
    plant.reset(robot.q_home)
    start = robot.tool_pose(robot.q_home)
    saturated = 0
    worst = 0.0
    for k in range(600):
        state = plant.read()
        angle = 2.0 * math.pi * k / 600.0
        p = start.translation + np.array([0.1 * math.cos(angle) - 0.05, 0.1 * math.sin(angle),
                                          -0.02])
        R = start.rotation @ pin.exp3(np.array([0.0, 0.0, 0.5 * math.sin(angle)]))
        ctrl.set_target(p, R)
        ref.set_target(p, R)
        if k == 300:
            ctrl.set_stiffness(200.0, 10.0)
            ref.k_target = np.array([200.0] * 3 + [10.0] * 3)
        previous = ctrl.tau_d_prev.copy()
        tau = ctrl.step(state)
        expected = ref.step(state.q, state.dq)
        worst = max(worst, float(np.abs(tau - expected).max()))
        saturated += int(np.any(np.abs(ctrl.tau_d_prev - previous) >= 1.0 - 1e-12))
        assert np.all(np.abs(ctrl.tau_d_prev - previous) <= 1.0 + 1e-12)
        plant.write(ctrl.command)
    assert worst <= 1e-12, f"max |tau - reference| = {worst:.3g} N m"
    assert saturated >= 3  # the saturation was exercised
    np.testing.assert_allclose(ctrl.stiffness, ref.k, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.position_d, ref.p_d, rtol=0, atol=1e-12)
    assert abs(abs(float(ctrl.quat_d.coeffs()[[3, 0, 1, 2]] @ ref.quat_d)) - 1.0) < 1e-14


# --------------------------------------------------------------------- the null-space solve
def _projected(J: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.zeros(J.shape[1])
    nullspace_torque(J, v, np.zeros((6, 6)), np.zeros(6), out)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
def test_nullspace_solve_matches_exact_arithmetic_and_the_pseudo_inverse(
        robot: RobotModel, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for _ in range(5):
        q = random_configuration(robot, rng, margin=0.1)
        J = pin.computeFrameJacobian(robot.model, robot.model.createData(), q,
                                     robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED)
        v = rng.uniform(-50.0, 50.0, 7)
        out = _projected(J, v)
        exact = _exact_nullspace(J, v)
        np.testing.assert_allclose(out, exact, rtol=0, atol=1e-12)
        pinv = (np.eye(7) - J.T @ np.linalg.pinv(J.T)) @ v
        np.testing.assert_allclose(out, pinv, rtol=0, atol=1e-10 * np.linalg.cond(J))
        np.testing.assert_allclose(J @ out, 0.0, atol=1e-11)  # nothing left in the task space


def test_nullspace_solve_where_the_jacobian_loses_rank() -> None:
    """A rank-5 Jacobian (two equal rows): J J^T is singular, the solve skips the lost
    direction and the torque is still pinv's projection (a 2-dimensional null space)."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 7))
    J[5] = J[2]
    v = rng.normal(size=7) * 10.0
    out = _projected(J, v)
    pinv = (np.eye(7) - J.T @ np.linalg.pinv(J.T)) @ v
    np.testing.assert_allclose(out, pinv, rtol=0, atol=1e-12)
    np.testing.assert_allclose(J @ out, 0.0, atol=1e-12)
    assert np.linalg.norm(out) > 1.0  # not the trivial answer


# ------------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("field, index", [("q", 2), ("dq", 5), ("f_ext", 1)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_state_is_rejected_and_changes_nothing(robot: RobotModel, field: str,
                                                          index: int, bad: float) -> None:
    ctrl = ImpedanceController(robot)
    good = RobotState.from_values(robot.q_home, np.full(7, 0.1))
    ctrl.step(good)
    prev, target = ctrl.tau_d_prev.copy(), ctrl.position_d.copy()
    command = ctrl.command.tau_total.copy()
    state = good.copy()
    getattr(state, field)[index] = bad
    with pytest.raises(InvalidStateError, match=field):
        ctrl.step(state)
    np.testing.assert_array_equal(ctrl.tau_d_prev, prev)
    np.testing.assert_array_equal(ctrl.position_d, target)
    np.testing.assert_array_equal(ctrl.command.tau_total, command)
    with pytest.raises(InvalidStateError):
        ctrl.hold(state)


def test_joint_far_beyond_its_limit_is_rejected(robot: RobotModel) -> None:
    ctrl = ImpedanceController(robot)
    q = robot.q_home.copy()
    q[3] = robot.limits.q_max[3] + 0.2
    with pytest.raises(InvalidStateError, match="joint 4"):
        ctrl.step(RobotState.from_values(q))


def test_non_finite_target_and_bad_config_are_rejected(robot: RobotModel) -> None:
    ctrl = ImpedanceController(robot)
    with pytest.raises(QpwipeValueError):
        ctrl.set_target(np.array([0.5, math.nan, 0.2]))
    with pytest.raises(QpwipeValueError):
        ctrl.set_stiffness(-1.0)
    with pytest.raises(QpwipeValueError):
        ImpedanceConfig(filter_factor=0.0)
    with pytest.raises(QpwipeValueError):
        ImpedanceConfig(translational_stiffness=math.inf)
    with pytest.raises(QpwipeValueError):
        ImpedanceConfig(damping_stiffness=-5.0)


def test_non_finite_or_improper_rotation_target_is_rejected(robot: RobotModel) -> None:
    ctrl = ImpedanceController(robot)
    state = RobotState.from_values(robot.q_home)
    ctrl.step(state)
    with pytest.raises(QpwipeValueError, match="rotation"):
        ctrl.set_target(ctrl.terms.position.copy(), np.full((3, 3), math.nan))
    with pytest.raises(QpwipeValueError, match="rotation"):
        ctrl.set_target(ctrl.terms.position.copy(), np.ones((3, 3)))
    ctrl.step(state)
    assert np.all(np.isfinite(ctrl.command.tau_total))
