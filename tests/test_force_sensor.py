"""The estimated external wrench (ForceSensorConfig.mode = "estimated"): the momentum observer
against Pinocchio's forward dynamics, the estimate against MuJoCo's contact wrench, the bias of
a wrong model against its gravity torque, the noise against its closed form, the joint losses
the torque sensor does (not) see, and the ideal mode left as it was."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.backends.mujoco.config import ForceSensorConfig, Perturbation, SceneConfig
from qpwipe.backends.mujoco.sensor import MomentumObserver
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import Q_HOME, PadGeometry, RobotModel
from qpwipe.robot.state import TorqueCommand

GAIN_PER_S = 200.0  # the default observer bandwidth
DECAY = math.exp(-GAIN_PER_S * 1e-3)  # its discrete pole at 1 kHz


ROBOT = "panda"
"""The robot of this module's tests, whose test motions and bounds were set on the Panda. On the
FR3: the observer test's PD (kd = 5 N m s/rad on every joint) is unstable on the bare FR3 wrist
(M_77 = 0.0019 kg m^2, kd T / M_77 > 2 at 1 kHz) and diverges; the free-space moves leave joint
7 at 0.13 rad/s where the tests ask > 0.2; the pressing estimate misses its 5 mN bound by 0.3 mN.
The observer itself is robot-agnostic (it takes the model it is given)."""


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(robot=ROBOT)


@pytest.fixture(scope="module")
def tool_rotation(robot: RobotModel) -> np.ndarray:
    """Tool orientation at home: flange z straight down."""
    return robot.tool_pose(Q_HOME).rotation


def jacobian(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """Tool Jacobian (6, 7), base-frame axes, at the tool point."""
    return pin.computeFrameJacobian(
        robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    )


def estimated(**kwargs: object) -> ForceSensorConfig:
    return ForceSensorConfig(mode="estimated", **kwargs)  # type: ignore[arg-type]


def scene(**kwargs: object) -> SceneConfig:
    return SceneConfig(robot_meshes=False, robot=ROBOT, **kwargs)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ the observer


def test_observer_is_a_first_order_filter_of_the_external_torque(robot: RobotModel) -> None:
    # Pinocchio's own forward dynamics (ABA, 0.1 ms semi-implicit Euler steps) of the model the
    # observer uses, moving on a PD to a sinusoid (so C^T dq and dM/dt matter), with a constant
    # external joint torque switched on at 0.1 s: the observer must follow it as
    # r_k = DECAY r_{k-1} + (1 - DECAY) tau_ext, while the measured torque is the command only.
    model, data = robot.model, robot.model.createData()
    observer = MomentumObserver(robot, GAIN_PER_S, 1e-3)
    tau_ext = np.array([1.5, -2.0, 1.0, 2.5, -0.4, 0.3, 0.2])
    q, dq = Q_HOME.copy(), np.zeros(7)
    command = pin.computeGeneralizedGravity(model, data, q).copy()
    observer.reset(q, dq, command)
    np.testing.assert_allclose(observer.tau_ext, 0.0, atol=1e-9)  # at rest, held: no contact
    expected = np.zeros(7)
    worst = 0.0
    amplitude = np.array([0.3, 0.2, 0.3, 0.3, 0.5, 0.5, 0.6])
    for k in range(1, 601):
        t0 = (k - 1) * 1e-3
        q_d = Q_HOME + amplitude * math.sin(2.0 * math.pi * t0)
        command = (pin.computeGeneralizedGravity(model, data, q).copy()
                   + 60.0 * (q_d - q) - 5.0 * dq)
        applied = tau_ext if t0 >= 0.1 else np.zeros(7)
        for _ in range(10):
            ddq = pin.aba(model, data, q, dq, command + applied)
            dq = dq + 1e-4 * ddq
            q = q + 1e-4 * dq
        observer.update(q, dq, command)
        expected = DECAY * expected + (1.0 - DECAY) * applied
        worst = max(worst, float(np.abs(observer.tau_ext - expected).max()))
        # the wrench is -pinv(J^T) r (numpy's SVD pseudo-inverse)
        if k % 50 == 0:
            wrench = -np.linalg.pinv(jacobian(robot, q).T) @ observer.tau_ext
            np.testing.assert_allclose(observer.wrench, wrench, atol=1e-8)
    assert np.abs(dq).max() > 1.0  # it moved fast: the Coriolis terms were not negligible
    # The integration's O(T) error, at joint speeds above 1 rad/s, against the 2.5 N m step.
    assert worst < 0.02
    np.testing.assert_allclose(observer.tau_ext, tau_ext, atol=0.02)


# ------------------------------------------------------------------------------ against MuJoCo


def press_and_slide(
    backend: MujocoBackend,
    robot: RobotModel,
    rotation: np.ndarray,
    start: np.ndarray,
    cycles: int,
    slide_after_s: float,
) -> dict[str, np.ndarray]:
    """Press the pad on the board with 10 N at ``start`` [m] (Cartesian PD in the board plane
    and in orientation, J^T of the model), then from ``slide_after_s`` move it round a circle of
    5 cm radius at 0.1 m/s. Returns the per-cycle f_ext, contact_wrench and tool speed."""
    state = backend.reset(robot.inverse_kinematics(start, rotation))
    command = TorqueCommand()
    out = {"f_ext": np.zeros((cycles, 6)), "true": np.zeros((cycles, 6)), "speed": np.zeros(cycles)}
    for k in range(cycles):
        s = max(0.0, k * 1e-3 - slide_after_s)
        q, dq = state.q.copy(), state.dq.copy()
        J = jacobian(robot, q)
        pose = robot.tool_pose(q)
        v = J @ dq
        ramp = min(1.0, s / 0.3)
        target = start + 0.05 * ramp * np.array([math.sin(2.0 * s), 1.0 - math.cos(2.0 * s), 0.0])
        F = np.zeros(6)
        F[:2] = 3000.0 * (target[:2] - pose.translation[:2]) - 100.0 * v[:2]
        F[2] = -10.0
        F[3:] = 40.0 * pin.log3(rotation @ pose.rotation.T) - 2.0 * v[3:]
        g = robot.gravity(q)
        command.set_total(g + J.T @ F - 1.0 * dq, g)
        backend.write(command)
        out["f_ext"][k] = state.f_ext
        out["true"][k] = state.contact_wrench
        out["speed"][k] = float(np.linalg.norm(v[:2]))
    return out


def first_order(samples: np.ndarray, decay: float) -> np.ndarray:
    """The samples through y_k = decay y_{k-1} + (1 - decay) x_k, from y = 0."""
    out = np.empty_like(samples)
    y = np.zeros(samples.shape[1:])
    for k, x in enumerate(samples):
        y = decay * y + (1.0 - decay) * x
        out[k] = y
    return out


@pytest.mark.slow
def test_estimate_agrees_with_the_contact_wrench_pressing_and_sliding(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # Perfect model, no noise. Pressing still, after the touch-down's transient (0.6-1.0 s),
    # the estimate is the contact wrench to 5 mN. Sliding at 0.1 m/s round a circle (the 5 N
    # friction turning at 2 rad/s, the normal force varying by 2 N), it lags the contact wrench
    # by the observer's time constant 1/K_O = 5 ms (5 N * 2 rad/s * 5 ms = 0.05 N from the
    # friction alone; 0.09 N measured) and agrees with it through the observer's own
    # first-order filter to 0.015 N (the rest: the contact force is a sample at the cycle's
    # last substep, the observer integrates the cycle's mean).
    backend = MujocoBackend(scene(), estimated())
    run = press_and_slide(backend, robot, tool_rotation, np.array([0.45, -0.05, 0.02]), 3000, 1.0)
    f_ext, true = run["f_ext"], run["true"]
    still = slice(600, 1000)
    assert true[still, 2].max() < -9.0
    np.testing.assert_allclose(f_ext[still, :3], true[still, :3], atol=5e-3)
    np.testing.assert_allclose(f_ext[still, 3:], true[still, 3:], atol=5e-4)
    sliding = slice(1400, 3000)
    assert run["speed"][sliding].min() > 0.09
    assert true[sliding, 2].max() < -9.0
    assert np.abs(true[sliding, :2]).max() > 4.5  # the friction, mu N = 5 N, turning
    np.testing.assert_allclose(f_ext[sliding, :3], true[sliding, :3], atol=0.12)
    np.testing.assert_allclose(f_ext[sliding, 3:], true[sliding, 3:], atol=0.01)
    filtered = first_order(true, DECAY)
    np.testing.assert_allclose(f_ext[sliding, :3], filtered[sliding, :3], atol=0.03)
    np.testing.assert_allclose(f_ext[sliding, 3:], filtered[sliding, 3:], atol=0.01)


def hold(backend: MujocoBackend, gravity: object, q0: np.ndarray, cycles: int) -> np.ndarray:
    """Hold the arm at ``q0`` in free space with ``gravity(q)`` [N m] (the simulated robot's,
    so that it stays at rest) and return the f_ext samples."""
    state = backend.reset(q0)
    command = TorqueCommand()
    samples = np.zeros((cycles, 6))
    for k in range(cycles):
        g = gravity(state.q)  # type: ignore[operator]
        command.set_total(g, g)
        backend.write(command)
        samples[k] = state.f_ext
    return samples


def wiping_configurations(robot: RobotModel, rotation: np.ndarray) -> list[np.ndarray]:
    """Four configurations over the board, the pad 5 cm above it, flange down or tilted."""
    tilt = pin.exp3(np.array([0.0, 0.3, 0.0]))
    poses = [
        (np.array([0.5, 0.0, 0.07]), rotation),
        (np.array([0.4, 0.2, 0.07]), rotation),
        (np.array([0.6, -0.15, 0.1]), rotation),
        (np.array([0.45, -0.1, 0.12]), tilt @ rotation),
    ]
    return [robot.inverse_kinematics(p, R) for p, R in poses]


def test_a_link_mass_error_biases_the_estimate_by_its_gravity_torque(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # The simulated links are 10 % heavier than the observer's model. g_sim, computed here with
    # Pinocchio: gravity is linear in the masses, so scaling every link but the pad (which the
    # perturbation leaves alone) is g_model + 0.1 * g_without_pad.
    bare = RobotModel(pad=PadGeometry(mass_kg=0.0), robot=ROBOT)

    def g_sim(q: np.ndarray) -> np.ndarray:
        return robot.gravity(q) + 0.1 * bare.gravity(q)

    # Held at rest, the estimate is the bias to 1 µN (1e-8 N measured), from its first sample.
    backend = MujocoBackend(scene(perturbation=Perturbation(mass_scale=1.1)), estimated())
    biases = []
    for q in wiping_configurations(robot, tool_rotation):
        samples = hold(backend, g_sim, q, 300)
        q_end = backend.read().q
        assert np.abs(q_end - q).max() < 1e-6  # held at rest
        bias = np.linalg.pinv(jacobian(robot, q_end).T) @ (g_sim(q_end) - robot.gravity(q_end))
        np.testing.assert_allclose(samples[-50:].mean(axis=0), bias, atol=1e-6)
        np.testing.assert_allclose(samples[0], bias, atol=1e-6)  # primed at the reset
        biases.append(bias)
    spread = np.ptp(np.array(biases)[:, :3], axis=0)
    assert min(b[2] for b in biases) > 6.0  # 7 N along z: what a 10 % error costs here
    assert spread.max() > 1.0  # and it depends on the configuration


def test_a_tool_mass_error_biases_the_estimate_by_the_missing_weight(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # The controller believes the pad weighs 0.25 kg, the simulated one 0.05 kg: at rest the
    # estimate reads pinv(J^T) (g_sim - g_model), the robot pressing down with the 0.2 kg it
    # believes it holds up (1.96 N, plus the moment of the pad's centre 1 cm above the tool
    # point when tilted).
    believed = RobotModel(pad=PadGeometry(mass_kg=0.25), robot=ROBOT)
    backend = MujocoBackend(scene(), estimated(), model=believed)
    for q in wiping_configurations(robot, tool_rotation):
        samples = hold(backend, robot.gravity, q, 200)
        q_end = backend.read().q
        bias = np.linalg.pinv(jacobian(robot, q_end).T) @ (
            robot.gravity(q_end) - believed.gravity(q_end)
        )
        np.testing.assert_allclose(samples[-50:].mean(axis=0), bias, atol=1e-6)
        assert bias[2] == pytest.approx(-0.2 * 9.81, abs=1e-6)


# ------------------------------------------------------------------------------ noise


@pytest.mark.slow
def test_wrench_noise_has_the_configured_deviation(robot: RobotModel) -> None:
    config = estimated(force_noise_std_n=0.8, torque_noise_std_nm=0.06, seed=5)
    backend = MujocoBackend(scene(), config)
    samples = hold(backend, robot.gravity, Q_HOME, 3000)
    np.testing.assert_allclose(samples.std(axis=0), [0.8] * 3 + [0.06] * 3, rtol=0.06)
    np.testing.assert_allclose(samples[:, :3].mean(axis=0), 0.0, atol=0.05)
    np.testing.assert_array_equal(hold(backend, robot.gravity, Q_HOME, 3000), samples)  # seeded


@pytest.mark.slow
def test_joint_torque_noise_goes_through_the_observer_and_the_jacobian(
    robot: RobotModel,
) -> None:
    # White noise of sigma on tau_J reaches r through n_k = DECAY n_{k-1} - (1 - DECAY) nu_k
    # (std sigma sqrt(a / (2 - a)), a = 1 - DECAY), then the wrench through pinv(J^T).
    sigma = 0.5
    backend = MujocoBackend(scene(), estimated(joint_torque_noise_std_nm=sigma, seed=2))
    samples = hold(backend, robot.gravity, Q_HOME, 6000)[200:]
    a = 1.0 - DECAY
    P = np.linalg.pinv(jacobian(robot, Q_HOME).T)
    expected = sigma * math.sqrt(a / (2.0 - a)) * np.sqrt(np.diag(P @ P.T))
    np.testing.assert_allclose(samples.std(axis=0), expected, rtol=0.12)
    assert backend.read().tau_J is not None
    # the state's tau_J is the noisy sensor reading, not the actuator torque
    assert np.abs(backend.read().tau_J - backend.data.actuator_force[:7]).max() > 0.1 * sigma


# ------------------------------------------------------------------------------ joint losses


def move_in_free_space(
    backend: MujocoBackend, robot: RobotModel, cycles: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive every joint at a steady 0.3 rad/s (after a 0.2 s ramp) in free space, on a
    velocity loop of the model's inertia; returns the observer's tau_ext, the joint velocities
    and accelerations per cycle."""
    state = backend.reset(Q_HOME)
    estimator = backend._estimator
    assert estimator is not None
    command = TorqueCommand()
    tau_ext, dqs = np.zeros((cycles, 7)), np.zeros((cycles, 7))
    for k in range(cycles):
        speed = 0.3 * min(1.0, k * 1e-3 / 0.2)
        g = robot.gravity(state.q)
        gains = 50.0 * np.diag(robot.mass_matrix(state.q))  # 50 rad/s on every joint
        command.set_total(g + gains * (speed - state.dq) + 0.5, g)  # 0.5: the dry friction
        backend.write(command)
        tau_ext[k] = estimator.observer.tau_ext
        dqs[k] = state.dq
    return tau_ext, dqs, np.gradient(dqs, 1e-3, axis=0)


@pytest.mark.slow
def test_the_link_side_sensor_does_not_see_the_joint_losses(robot: RobotModel) -> None:
    # Damping, armature (the model has none) and 0.5 N m of dry friction, all before the
    # sensor: accelerating and moving, the estimate stays at zero.
    config = scene(perturbation=Perturbation(frictionloss=(0.5,) * 7))
    tau_ext, dq, ddq = move_in_free_space(MujocoBackend(config, estimated()), robot, 500)
    assert np.abs(ddq[20:150]).max() > 1.0 and dq[-1].min() > 0.2
    assert np.abs(tau_ext).max() < 0.01


def test_a_motor_side_reading_sees_the_joint_losses_as_external_torque(
    robot: RobotModel,
) -> None:
    # link_side_loss_fraction = 1: tau_J is the actuator's torque, so the estimate carries the
    # joint's losses: -(A ddq + D dq) - 0.5 sign(dq) (MuJoCo's friction loss opposes the motion).
    config = scene(perturbation=Perturbation(frictionloss=(0.5,) * 7))
    backend = MujocoBackend(config, estimated(link_side_loss_fraction=1.0))
    tau_ext, dq, ddq = move_in_free_space(backend, robot, 500)
    info = backend.info
    losses = info.joint_armature * ddq + info.joint_damping * dq + 0.5 * np.sign(dq)
    steady = slice(350, 500)
    assert dq[steady].min() > 0.2
    np.testing.assert_allclose(tau_ext[steady], -first_order(losses, DECAY)[steady], atol=0.01)


# ------------------------------------------------------------------------------ the ideal mode


@pytest.mark.slow
def test_the_ideal_mode_is_the_exact_contact_wrench_bit_for_bit(
    robot: RobotModel, tool_rotation: np.ndarray
) -> None:
    # The default and an "ideal" configuration with every estimated-mode key changed run the
    # same trajectory, bit for bit, and f_ext is the contact wrench itself.
    start = np.array([0.45, -0.05, 0.02])
    runs = [
        press_and_slide(MujocoBackend(scene(), sensor), robot, tool_rotation, start, 700, 0.3)
        for sensor in (
            None,
            ForceSensorConfig(
                mode="ideal", observer_gain_per_s=50.0, joint_torque_noise_std_nm=1.0,
                link_side_loss_fraction=1.0,
            ),
        )
    ]
    for run in runs:
        np.testing.assert_array_equal(run["f_ext"], run["true"])
        assert run["true"][300:, 2].max() < -5.0  # in contact, sliding from 0.3 s
    np.testing.assert_array_equal(runs[0]["f_ext"], runs[1]["f_ext"])
    np.testing.assert_array_equal(runs[0]["speed"], runs[1]["speed"])
    assert MujocoBackend(scene())._estimator is None


def test_contact_wrench_is_on_the_state_and_copied(robot: RobotModel) -> None:
    backend = MujocoBackend(scene(), estimated())
    state = backend.read()
    copy = state.copy()
    assert copy.contact_wrench is not state.contact_wrench
    np.testing.assert_array_equal(copy.contact_wrench, state.contact_wrench)
    np.testing.assert_array_equal(backend.contact_wrench, state.contact_wrench)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("mode", {"mode": "exact"}),
        ("observer_gain_per_s", {"observer_gain_per_s": 0.0}),
        ("joint_torque_noise_std_nm", {"joint_torque_noise_std_nm": -1.0}),
        ("link_side_loss_fraction", {"link_side_loss_fraction": 1.5}),
    ],
)
def test_bad_estimated_mode_settings_name_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(QpwipeValueError, match=rf"ForceSensorConfig\.{field}"):
        ForceSensorConfig(**kwargs)


def test_the_sensor_section_round_trips_through_the_scenario_file() -> None:
    import tomllib

    from qpwipe.apps.scenario import scenario_from_dict, scenario_to_toml
    from qpwipe.errors import ConfigError

    values = {
        "mode": "estimated", "observer_gain_per_s": 150.0, "joint_torque_noise_std_nm": 0.2,
        "link_side_loss_fraction": 0.25, "force_noise_std_n": 0.5, "cutoff_hz": 80.0, "seed": 4,
    }
    scenario = scenario_from_dict({"sensor": values})
    assert scenario.sensor == ForceSensorConfig(**values)  # type: ignore[arg-type]
    text = scenario_to_toml(scenario)
    assert 'mode = "estimated"' in text and "link_side_loss_fraction = 0.25" in text
    assert scenario_from_dict(tomllib.loads(text)) == scenario
    assert scenario_from_dict({}).sensor.mode == "ideal"
    with pytest.raises(ConfigError, match=r"sensor\.mode"):
        scenario_from_dict({"sensor": {"mode": "exact"}})


@pytest.mark.slow
def test_the_cost_benchmark_runs(tmp_path) -> None:
    import json
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "force_sensor.py"
    out = tmp_path / "f.json"
    done = subprocess.run(
        [sys.executable, str(script), "--cycles", "20", "--block", "10", "--json", str(out)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert done.returncode == 0, done.stderr
    figures = json.loads(out.read_text())["figures"]
    assert set(figures) == {
        "backend_ideal", "backend_estimated", "estimate", "dynamics_terms", "coriolis",
        "observer_kernel", "joint_sensor",
    }
    assert all(0.0 < f["p50_us"] <= f["p99_us"] for f in figures.values())
