"""MujocoBackend: lockstep timing, torque refusal and clipping, reset, the f_ext sign and frame,
the ink."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.backends.mujoco.backend import MujocoBackend, SimRobotState
from qpwipe.backends.mujoco.config import (
    ForceSensorConfig,
    Perturbation,
    SceneConfig,
    board_rotation_from_normal,
)
from qpwipe.backends.mujoco.ink import InkArea
from qpwipe.errors import BackendError, QpwipeValueError, TorqueLimitError
from qpwipe.robot.limits import PANDA_LIMITS
from qpwipe.robot.model import Q_HOME, RobotModel
from qpwipe.robot.state import TorqueCommand

# Tolerances of the static wrench checks. Held by a pure J^T W torque the arm has no stiffness of
# its own: it settles on the board's (damped) contact within about a second, after which the
# contact wrench averaged over 200 ms matches the commanded one to about 1e-3 N and 5e-4 N m.
# A sign or frame error shows as several newtons; a wrong moment reference point as the applied
# 0.03-0.05 N m.
FORCE_TOL_N = 0.02
MOMENT_TOL_NM = 0.003
SETTLE_CYCLES = 1500


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def tool_rotation(robot: RobotModel) -> np.ndarray:
    """Tool orientation at home: flange z straight down."""
    return robot.tool_pose(Q_HOME).rotation


@pytest.fixture(scope="module")
def q_touch(robot: RobotModel, tool_rotation: np.ndarray) -> np.ndarray:
    """Pad face resting on the default board at its centre, (0.5, 0, 0.02) in the base frame."""
    return robot.inverse_kinematics(np.array([0.5, 0.0, 0.02]), tool_rotation)


@pytest.fixture(scope="module")
def backend() -> MujocoBackend:
    return MujocoBackend()


def press(
    backend: MujocoBackend,
    robot: RobotModel,
    q0: np.ndarray,
    wrench: np.ndarray,
    cycles: int,
    push: np.ndarray | None = None,
) -> np.ndarray:
    """Hold the arm with Pinocchio's gravity plus ``J^T wrench`` (the wrench the robot applies at
    the tool point, base frame) and return the f_ext samples, one per cycle."""
    state = backend.reset(q0)
    if push is not None:
        backend.apply_external_wrench(push[:3], push[3:])
    command = TorqueCommand()
    samples = np.zeros((cycles, 6))
    for k in range(cycles):
        q = state.q.copy()
        J = pin.computeFrameJacobian(
            robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        g = robot.gravity(q)
        command.set_total(g + J.T @ wrench, g)
        backend.write(command)
        state = backend.read()
        samples[k] = state.f_ext
    return samples


# ------------------------------------------------------------------------------ interface


def test_backend_interface(backend: MujocoBackend) -> None:
    assert isinstance(backend, Backend)
    assert backend.torque_convention is TorqueConvention.TOTAL
    assert backend.paces_itself is False
    assert backend.period_s == 1e-3
    state = backend.reset()
    assert isinstance(state, SimRobotState)
    assert backend.read() is state
    np.testing.assert_allclose(state.q, Q_HOME)
    assert state.t == 0.0 and not state.dq.any()
    assert state.perturbed is False and backend.perturbed is False
    command = TorqueCommand()
    backend.write(command)
    assert backend.read() is state  # the same object, updated in place
    assert state.t == pytest.approx(1e-3)


@pytest.mark.parametrize("substeps", [1, 3])
def test_each_write_advances_exactly_one_millisecond(substeps: int, robot: RobotModel) -> None:
    backend = MujocoBackend(SceneConfig(substeps=substeps, robot_meshes=False))
    state = backend.reset()
    command = TorqueCommand()
    g = robot.gravity(Q_HOME)
    command.set_total(g, g)
    for k in range(1, 61):
        backend.write(command)
        assert state.t == pytest.approx(k * 1e-3, abs=1e-12)
        assert backend.data.time == state.t
    assert backend.cycles == 60
    assert backend.model.opt.timestep == pytest.approx(1e-3 / substeps)
    # Held by the controller model's gravity torque, the arm stays where it is: the sim's
    # gravity is the model's.
    assert np.abs(state.q - Q_HOME).max() < 1e-6


def test_submit_then_advance_is_write(robot: RobotModel, q_touch: np.ndarray) -> None:
    """The two halves of write, on two backends fed the same commands in contact (friction,
    the gate, clipping): the same states to the last bit, and submit alone changes no state."""
    split, whole = MujocoBackend(torque_limit="clip"), MujocoBackend(torque_limit="clip")
    states = split.reset(q_touch), whole.reset(q_touch)
    command = TorqueCommand()
    rng = np.random.default_rng(3)
    for k in range(300):
        q = states[1].q.copy()
        J = pin.computeFrameJacobian(
            robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        g = robot.gravity(q)
        push = np.array([4.0 * math.sin(0.02 * k), 3.0, -10.0, 0.0, 0.0, 0.0])
        tau = g + J.T @ push + rng.normal(0.0, 0.5, 7)
        if k == 150:
            tau[0] = 500.0  # clipped
        command.set_total(tau, g)
        before = (states[0].t, states[0].q.copy(), states[0].f_ext.copy())
        split.submit(command)
        assert states[0].t == before[0]
        np.testing.assert_array_equal(states[0].q, before[1])
        np.testing.assert_array_equal(states[0].f_ext, before[2])
        split.advance()
        whole.write(command)
        for name in ("q", "dq", "f_ext", "tau_J"):
            np.testing.assert_array_equal(getattr(states[0], name), getattr(states[1], name))
        assert states[0].t == states[1].t and states[0].coverage == states[1].coverage
    assert split.cycles == whole.cycles == 300
    assert split.clipped_cycles == whole.clipped_cycles == 1
    assert states[0].pad_normal_force_n > 5.0  # it was in contact


def test_advance_needs_a_submitted_command(backend: MujocoBackend) -> None:
    state = backend.reset()
    with pytest.raises(BackendError, match="no command submitted"):
        backend.advance()
    command = TorqueCommand()
    backend.submit(command)
    backend.advance()
    assert state.t == pytest.approx(1e-3)
    with pytest.raises(BackendError, match="no command submitted"):
        backend.advance()  # one step per command
    assert state.t == pytest.approx(1e-3) and backend.cycles == 1
    backend.submit(command)
    backend.reset()  # a reset drops the pending command
    with pytest.raises(BackendError, match="no command submitted"):
        backend.advance()


def test_a_second_submit_replaces_the_first_and_a_bad_one_changes_nothing(
    backend: MujocoBackend,
) -> None:
    backend.reset()
    first, second, bad = TorqueCommand(), TorqueCommand(), TorqueCommand()
    first.tau_total[:] = 1.0
    second.tau_total[:] = [2.0, 3.0, 0.0, 0.0, 1.0, 1.0, 0.5]
    bad.tau_total[:] = second.tau_total
    bad.tau_total[2] = float("nan")
    backend.submit(first)
    backend.submit(second)
    with pytest.raises(QpwipeValueError, match="tau_total"):
        backend.submit(bad)
    np.testing.assert_array_equal(backend.data.ctrl, second.tau_total)
    backend.advance()
    assert backend.cycles == 1


def test_torque_is_clipped_to_the_limits_and_counted() -> None:
    backend = MujocoBackend(torque_limit="clip")
    state = backend.reset()
    command = TorqueCommand()
    command.tau_total[:] = [200.0, -100.0, 0.0, 0.0, 30.0, -30.0, 5.0]
    backend.write(command)
    expected = np.clip(command.tau_total, -PANDA_LIMITS.tau_max, PANDA_LIMITS.tau_max)
    assert state.tau_J is not None
    np.testing.assert_allclose(state.tau_J, expected)
    np.testing.assert_allclose(backend.data.ctrl, expected)
    assert backend.clipped_cycles == 1 and state.torque_clipped
    command.tau_total[:] = [86.9, -86.9, 0.0, 0.0, 11.9, -11.9, 0.0]
    backend.write(command)
    np.testing.assert_allclose(state.tau_J, command.tau_total)
    assert backend.clipped_cycles == 1 and not state.torque_clipped


def test_a_torque_beyond_the_limits_is_refused_and_nothing_of_it_applied(
    backend: MujocoBackend,
) -> None:
    """Issue 17, row "MujocoBackend.write of 1e6 N m: applied; the arm reached 46 rad/s": the
    write raises naming the joint, the actuators keep the last command taken, time does not
    advance, and a run of such writes leaves the arm at rest."""
    state = backend.reset()
    safe = TorqueCommand()
    g = backend.data.qfrc_bias[:7].copy()  # at rest: gravity only
    safe.set_total(g, g)
    backend.write(safe)
    ctrl = backend.data.ctrl[:7].copy()
    t = state.t
    huge = TorqueCommand()
    huge.tau_total[:] = g
    huge.tau_total[3] = 1e6
    for _ in range(50):
        with pytest.raises(TorqueLimitError, match=r"joint 4 torque 1e\+06 N m is beyond its "
                           r"limit \+-87\.0 N m"):
            backend.write(huge)
    np.testing.assert_array_equal(backend.data.ctrl[:7], ctrl)
    assert state.t == t and backend.cycles == 1
    with pytest.raises(BackendError, match="no command submitted"):
        backend.advance()  # the refused command is not pending either
    backend.write(safe)
    assert float(np.abs(state.dq).max()) < 0.05
    # just inside the limit is taken as it is
    inside = TorqueCommand()
    inside.tau_total[:] = 0.999 * PANDA_LIMITS.tau_max
    backend.submit(inside)
    np.testing.assert_array_equal(backend.data.ctrl[:7], inside.tau_total)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_torque_is_rejected(backend: MujocoBackend, bad: float) -> None:
    state = backend.reset()
    command = TorqueCommand()
    command.tau_total[3] = bad
    with pytest.raises(QpwipeValueError, match="tau_total"):
        backend.write(command)
    assert state.t == 0.0 and backend.data.time == 0.0


def test_reset_restores_the_state(backend: MujocoBackend, robot: RobotModel) -> None:
    q0 = np.array([0.2, -0.3, 0.1, -2.0, 0.0, 1.9, 0.6])

    def run() -> np.ndarray:
        state = backend.reset(q0)
        command = TorqueCommand()
        trajectory = []
        for k in range(100):
            command.tau_total[:] = robot.gravity(state.q) + 3.0 * math.sin(0.05 * k)
            backend.write(command)
            trajectory.append(state.q.copy())
        return np.array(trajectory)

    first = run()
    assert np.abs(first[-1] - q0).max() > 1e-3  # it moved
    state = backend.reset(q0)
    assert state.t == 0.0 and backend.data.time == 0.0
    np.testing.assert_array_equal(state.q, q0)
    assert not state.dq.any()
    assert backend.cycles == 0 and backend.clipped_cycles == 0 and backend.coverage == 0.0
    # At rest the actuators hold the arm: tau_J is the (sim's) gravity torque.
    assert state.tau_J is not None
    np.testing.assert_allclose(state.tau_J, robot.gravity(q0), atol=1e-9)
    np.testing.assert_array_equal(run(), first)  # deterministic from a reset
    np.testing.assert_allclose(backend.reset().q, Q_HOME)


def test_reset_rejects_a_bad_configuration(backend: MujocoBackend) -> None:
    with pytest.raises(QpwipeValueError, match="q"):
        backend.reset(np.zeros(6))


# ------------------------------------------------------------------------------ f_ext


@pytest.mark.parametrize(
    ("collision", "force_tol", "moment_tol"),
    [("plane", FORCE_TOL_N, MOMENT_TOL_NM), ("box", 0.05, 0.01)],
)
@pytest.mark.slow
def test_f_ext_is_the_wrench_the_robot_applies(
    robot: RobotModel, q_touch: np.ndarray, collision: str, force_tol: float, moment_tol: float
) -> None:
    # The box collision's rim contacts jitter slightly (see SceneConfig.board_collision).
    backend = MujocoBackend(SceneConfig(board_collision=collision, robot_meshes=False))
    for wrench in (
        np.array([2.0, -1.0, -10.0, 0.0, 0.0, 0.0]),  # pushes down and sideways (below mu N)
        np.array([0.0, 0.0, -8.0, 0.05, -0.03, 0.0]),  # plus a tilting moment
    ):
        mean = press(backend, robot, q_touch, wrench, SETTLE_CYCLES)[-200:].mean(axis=0)
        np.testing.assert_allclose(mean[:3], wrench[:3], atol=force_tol)
        np.testing.assert_allclose(mean[3:5], wrench[3:5], atol=moment_tol)
        assert mean[2] < 0.0  # pressing down on a horizontal board reads f_ext[2] < 0
        assert backend.pad_contact_normal_force_n == pytest.approx(-wrench[2], abs=5 * force_tol)
        assert backend.read().pad_normal_force_n == backend.pad_contact_normal_force_n


@pytest.mark.slow
def test_f_ext_reads_an_external_push_through_the_pad(
    backend: MujocoBackend, robot: RobotModel, q_touch: np.ndarray
) -> None:
    # Only gravity compensation: a push from outside (environment -> robot, at the tool point)
    # presses the pad into the board, so the pad applies that same wrench to the board.
    for push in (
        np.array([1.5, -1.0, -12.0, 0.0, 0.0, 0.0]),
        np.array([0.0, 0.0, -12.0, 0.04, 0.02, 0.0]),
    ):
        samples = press(backend, robot, q_touch, np.zeros(6), SETTLE_CYCLES, push=push)
        mean = samples[-200:].mean(axis=0)
        np.testing.assert_allclose(mean[:3], push[:3], atol=FORCE_TOL_N)
        np.testing.assert_allclose(mean[3:5], push[3:5], atol=MOMENT_TOL_NM)
        assert backend.pad_contact_normal_force_n == pytest.approx(12.0, abs=FORCE_TOL_N)
    backend.apply_external_wrench()
    assert not backend.data.xfrc_applied.any()


def test_f_ext_on_a_tilted_board_is_in_the_base_frame(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    tilt = math.radians(20.0)
    normal = np.array([-math.sin(tilt), 0.0, math.cos(tilt)])
    R = np.array(board_rotation_from_normal(normal))
    centre = np.array([0.5, 0.0, 0.15])
    backend = MujocoBackend(
        SceneConfig(board_center=tuple(centre), board_rotation=R, robot_meshes=False)
    )
    np.testing.assert_allclose(backend.board_normal, normal, atol=1e-12)
    q = robot.inverse_kinematics(centre, R @ tool_rotation)
    wrench = np.r_[-10.0 * normal + np.array([0.0, 1.5, 0.0]), 0.0, 0.0, 0.0]
    mean = press(backend, robot, q, wrench, SETTLE_CYCLES)[-200:].mean(axis=0)
    np.testing.assert_allclose(mean[:3], wrench[:3], atol=FORCE_TOL_N)
    assert backend.pad_contact_normal_force_n == pytest.approx(10.0, abs=FORCE_TOL_N)


def test_contact_stiffness_is_the_documented_one(
    backend: MujocoBackend, robot: RobotModel, q_touch: np.ndarray
) -> None:
    press(backend, robot, q_touch, np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0]), 1000)
    depth = backend.board_surface_point[2] - backend.tool_position[2]
    assert backend.data.ncon == 3  # plane collision: three rim points on a flat face
    stiffness = backend.pad_contact_normal_force_n / depth
    expected = 3 * backend.info.contact_point_stiffness_n_per_m
    assert stiffness == pytest.approx(expected, rel=0.03)
    assert 2e4 < stiffness < 5e4  # a felt pad: 10 N sinks it 0.2-0.5 mm


def test_friction_sticks_below_mu_n_without_creeping(
    backend: MujocoBackend, robot: RobotModel, q_touch: np.ndarray
) -> None:
    wrench = np.array([3.0, 0.0, -10.0, 0.0, 0.0, 0.0])  # 3 N < mu N = 5 N
    press(backend, robot, q_touch, wrench, 300)
    start = backend.tool_position
    samples = press_more(backend, robot, wrench, 500)
    moved = np.linalg.norm(backend.tool_position[:2] - start[:2])
    assert moved < 2e-5  # no creep (MuJoCo's own soft friction creeps ~1 mm/s here)
    np.testing.assert_allclose(samples[-100:, :3].mean(axis=0), wrench[:3], atol=FORCE_TOL_N)
    # Stick-spring stretch at 3 N: 3 N / 3e4 N/m = 0.1 mm from where the pad first stuck.
    x_b, _, _ = backend.base_point_to_board(backend.tool_position)
    assert x_b == pytest.approx(3.0 / backend.config.tangential_stiffness_n_per_m, abs=5e-5)


def press_more(
    backend: MujocoBackend, robot: RobotModel, wrench: np.ndarray, cycles: int
) -> np.ndarray:
    """Continue :func:`press` without a reset."""
    state = backend.read()
    command = TorqueCommand()
    samples = np.zeros((cycles, 6))
    for k in range(cycles):
        q = state.q.copy()
        J = pin.computeFrameJacobian(
            robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        g = robot.gravity(q)
        command.set_total(g + J.T @ wrench, g)
        backend.write(command)
        samples[k] = state.f_ext
    return samples


def test_sliding_friction_is_mu_times_the_normal_force(
    backend: MujocoBackend, robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # Push 10 N down and drag the pad along +x at 0.1 m/s with a stiff in-plane impedance.
    start = np.array([0.45, 0.05, 0.02])
    state = backend.reset(robot.inverse_kinematics(start, tool_rotation))
    command = TorqueCommand()
    stiffness, damping, speed = 800.0, 80.0, 0.1
    normal, tangential, velocity, let_go = [], [], [], []
    for k in range(1200):
        q, dq = state.q.copy(), state.dq.copy()
        J = pin.computeFrameJacobian(
            robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        pose = robot.data.oMf[robot.tool_frame_id]
        twist = J @ dq
        target = start[:2] + np.array([speed * k * 1e-3, 0.0])
        f_xy = stiffness * (target - pose.translation[:2]) + damping * (
            np.array([speed, 0.0]) - twist[:2]
        )
        if k >= 700:  # then let go in the plane: only damping
            f_xy = -damping * twist[:2]
        rot = 30.0 * pin.log3(tool_rotation @ pose.rotation.T) - 2.0 * twist[3:]
        g = robot.gravity(q)
        command.set_total(g + J.T @ np.r_[f_xy, -10.0, rot], g)
        backend.write(command)
        if k in (700, 1199):
            let_go.append(backend.tool_position)
        if 300 <= k < 700:
            normal.append(backend.pad_contact_normal_force_n)
            tangential.append(state.f_ext[:2].copy())
            velocity.append(twist[0])
    normal_n, tangential_n = np.array(normal), np.array(tangential)
    assert np.mean(velocity) == pytest.approx(speed, rel=0.1)  # it slides
    # Kinetic friction: the pad drags the board along +x with mu times its normal force.
    ratio = np.linalg.norm(tangential_n, axis=1) / normal_n
    np.testing.assert_allclose(ratio, backend.config.board_friction, rtol=0.02)
    assert np.all(tangential_n[:, 0] > 0.95 * np.linalg.norm(tangential_n, axis=1))
    # A steady press while sliding: no lift-off, no rattle.
    assert normal_n.min() > 5.0 and normal_n.std() < 0.5
    # Let go, the pad stops and stays: nothing is left pulling it back to where it was.
    assert np.linalg.norm(let_go[1] - let_go[0]) < 2e-3


def test_torsional_friction_holds_then_slips(
    backend: MujocoBackend, robot: RobotModel, q_touch: np.ndarray
) -> None:
    radius, mu = backend.config.pad.radius_m, backend.config.board_friction
    limit = 2.0 / 3.0 * mu * radius * 10.0  # uniformly loaded disc under 10 N: 0.083 N m
    holding = press(backend, robot, q_touch, np.array([0, 0, -10.0, 0, 0, 0.5 * limit]), 800)
    assert holding[-200:, 5].mean() == pytest.approx(0.5 * limit, abs=MOMENT_TOL_NM)
    spinning = press(backend, robot, q_touch, np.array([0, 0, -10.0, 0, 0, 2.0 * limit]), 300)
    assert spinning[-100:, 5].mean() == pytest.approx(limit, rel=0.03)
    state = backend.read()
    J = pin.computeFrameJacobian(
        robot.model, robot.data, state.q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    )
    assert (J @ state.dq)[5] > 0.1  # the pad spins about base +z, the way it is pushed


@pytest.mark.parametrize("collision", ["plane", "box"])
def test_no_contact_off_the_board(robot: RobotModel, q_touch: np.ndarray, collision: str) -> None:
    # The pad is at the board's height but beside it (plane collision: the infinite plane must
    # not hold it up), so pushing down meets nothing.
    config = SceneConfig(
        board_center=(0.5, 0.3, 0.02),
        board_size=(0.2, 0.2, 0.02),
        ink_area=InkArea.rectangle(-0.05, 0.05, -0.05, 0.05),
        board_collision=collision,
        robot_meshes=False,
    )
    backend = MujocoBackend(config)
    samples = press(backend, robot, q_touch, np.array([0.0, 0.0, -5.0, 0.0, 0.0, 0.0]), 100)
    assert not samples.any()
    assert backend.pad_contact_normal_force_n == 0.0
    assert backend.tool_position[2] < 0.02 - 1e-3  # it sank below the board's height
    if collision == "plane":
        assert not backend.contact_enabled


def test_pad_sliding_off_the_edge_loses_the_board(robot: RobotModel, tool_rotation) -> None:
    # A 10 cm board; the pad starts 1 cm inside its +x edge and is pushed outwards harder than
    # friction holds it (4 N > 0.5 * 5 N): once its centre is past the edge nothing supports it.
    config = SceneConfig(
        board_size=(0.1, 0.1, 0.02),
        ink_area=InkArea.rectangle(-0.05, 0.05, -0.05, 0.05),
        robot_meshes=False,
    )
    backend = MujocoBackend(config)
    q0 = robot.inverse_kinematics(np.array([0.54, 0.0, 0.02]), tool_rotation)
    samples = press(backend, robot, q0, np.array([4.0, 0.0, -5.0, 0.0, 0.0, 0.0]), 600)
    # Pressing on the board at first (less than 5 N: pushing +x at this pose also lifts the pad,
    # through the arm's Cartesian inertia coupling: about 1.1 N are left on the Panda, 0.9 N on
    # the FR3) and dragging it with mu times that force.
    assert samples[10:60, 2].max() < -0.5
    np.testing.assert_allclose(samples[10:60, 0], -0.5 * samples[10:60, 2], rtol=0.03)
    assert not backend.contact_enabled
    assert not samples[-50:].any()
    assert backend.tool_position[2] < 0.02 - 1e-3


# ------------------------------------------------------------------------------ ink


def test_coverage_counts_only_when_pressing_at_least_one_newton(
    backend: MujocoBackend, robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # (0.6, 0, 0.02) is on the default inked annulus (radius 0.1 m around the board centre).
    q_ring = robot.inverse_kinematics(np.array([0.6, 0.0, 0.02]), tool_rotation)
    press(backend, robot, q_ring, np.array([0.0, 0.0, -0.6, 0.0, 0.0, 0.0]), 300)
    assert 0.4 < backend.pad_contact_normal_force_n < 1.0
    assert backend.coverage == 0.0 and backend.read().coverage == 0.0
    press(backend, robot, q_ring, np.array([0.0, 0.0, -3.0, 0.0, 0.0, 0.0]), 300)
    assert backend.pad_contact_normal_force_n > 2.5
    centres = backend.ink.cell_centers()
    x_b, y_b, _ = backend.base_point_to_board(backend.tool_position)
    under = np.hypot(centres[:, 0] - x_b, centres[:, 1] - y_b) <= backend.config.pad.radius_m
    assert backend.coverage > 0.0
    assert abs(backend.ink.n_wiped - int(under.sum())) <= 2  # the pad barely moved
    assert backend.read().coverage == backend.coverage
    backend.reset()
    assert backend.coverage == 0.0


def test_coverage_on_a_tilted_board_uses_the_board_frame(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    tilt = math.radians(25.0)
    R = np.array(board_rotation_from_normal((-math.sin(tilt), 0.0, math.cos(tilt))))
    centre = np.array([0.45, 0.05, 0.12])
    backend = MujocoBackend(SceneConfig(board_center=tuple(centre), board_rotation=R))
    target = backend.board_point_to_base(np.array([0.1, 0.03, 0.0]))  # on the default annulus
    q = robot.inverse_kinematics(target, R @ tool_rotation)
    press(backend, robot, q, np.r_[-4.0 * backend.board_normal, 0.0, 0.0, 0.0], 800)
    assert backend.pad_contact_normal_force_n == pytest.approx(4.0, abs=0.05)
    x_b, y_b, z_b = backend.base_point_to_board(backend.tool_position)
    assert (x_b, y_b) == pytest.approx((0.1, 0.03), abs=2e-4) and abs(z_b) < 3e-4
    centres = backend.ink.cell_centers()
    under = np.hypot(centres[:, 0] - x_b, centres[:, 1] - y_b) <= backend.config.pad.radius_m
    wiped = backend.ink.wiped[backend.ink.inked]
    assert under.sum() > 20
    assert np.count_nonzero(wiped != under) <= 2


# ------------------------------------------------------------------------------ sensor model


def _hold_in_free_space(backend: MujocoBackend, robot: RobotModel, cycles: int) -> np.ndarray:
    state = backend.reset(Q_HOME)
    command = TorqueCommand()
    samples = np.zeros((cycles, 6))
    for k in range(cycles):
        g = robot.gravity(state.q)
        command.set_total(g, g)
        backend.write(command)
        samples[k] = state.f_ext
    return samples


@pytest.mark.slow
def test_sensor_noise_and_low_pass_filter(robot: RobotModel) -> None:
    sensor = ForceSensorConfig(force_noise_std_n=0.5, torque_noise_std_nm=0.05, seed=3)
    backend = MujocoBackend(SceneConfig(robot_meshes=False), sensor=sensor)
    raw = _hold_in_free_space(backend, robot, 2000)  # no contact: the true wrench is zero
    np.testing.assert_allclose(raw.std(axis=0), [0.5] * 3 + [0.05] * 3, rtol=0.1)
    np.testing.assert_allclose(raw.mean(axis=0), 0.0, atol=0.05)
    np.testing.assert_array_equal(_hold_in_free_space(backend, robot, 2000), raw)  # seeded
    cutoff = 50.0
    filtered_backend = MujocoBackend(
        SceneConfig(robot_meshes=False),
        sensor=ForceSensorConfig(force_noise_std_n=0.5, torque_noise_std_nm=0.05, cutoff_hz=cutoff),
    )
    filtered = _hold_in_free_space(filtered_backend, robot, 2000)[100:]
    alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * 1e-3)
    ratio = math.sqrt(alpha / (2.0 - alpha))  # std ratio of a first-order filter on white noise
    np.testing.assert_allclose(filtered.std(axis=0), ratio * raw.std(axis=0), rtol=0.2)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("force_noise_std_n", {"force_noise_std_n": -0.1}),
        ("torque_noise_std_nm", {"torque_noise_std_nm": float("nan")}),
        ("cutoff_hz", {"cutoff_hz": 0.0}),
        ("seed", {"seed": 1.5}),
    ],
)
def test_bad_sensor_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(QpwipeValueError, match=rf"ForceSensorConfig\.{field}"):
        ForceSensorConfig(**kwargs)


# ------------------------------------------------------------------------------ extras


def test_external_wrench_pushes_the_tool(backend: MujocoBackend, robot: RobotModel) -> None:
    state = backend.reset(Q_HOME)
    start = backend.tool_position
    backend.apply_external_wrench(np.array([0.0, 8.0, 0.0]))
    command = TorqueCommand()
    for _ in range(80):
        g = robot.gravity(state.q)
        command.set_total(g, g)
        backend.write(command)
    moved = backend.tool_position - start
    assert moved[1] > 1e-3 and abs(moved[1]) > 5 * abs(moved[0])


def test_perturbed_flag_is_visible() -> None:
    backend = MujocoBackend(
        SceneConfig(perturbation=Perturbation(mass_scale=1.1), robot_meshes=False)
    )
    assert backend.perturbed and backend.read().perturbed and backend.info.perturbed
    assert backend.read().copy().perturbed


def test_board_accessors(backend: MujocoBackend) -> None:
    np.testing.assert_allclose(backend.board_surface_point, [0.5, 0.0, 0.02])
    np.testing.assert_allclose(backend.board_normal, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(backend.board_rotation, np.eye(3))
    np.testing.assert_allclose(
        backend.board_point_to_base(np.array([0.1, 0.2, 0.0])), [0.6, 0.2, 0.02]
    )
    np.testing.assert_allclose(
        backend.base_point_to_board(np.array([0.6, 0.2, 0.02])), [0.1, 0.2, 0.0]
    )


def test_close_is_idempotent() -> None:
    backend = MujocoBackend(SceneConfig(robot_meshes=False))
    with backend:
        backend.write(TorqueCommand())
    backend.close()
    with pytest.raises(BackendError):
        backend.read()
    with pytest.raises(BackendError):
        backend.write(TorqueCommand())
    with pytest.raises(BackendError, match="closed"):
        backend.submit(TorqueCommand())
    with pytest.raises(BackendError, match="closed"):
        backend.advance()
