"""FrankaBackend (pylibfranka) against the robot stub running in its own process.

pylibfranka holds the GIL while it waits for the robot, so the stub cannot run in a thread of
this process: :class:`StubProcess` starts it on a free 127.x.y.z address, port 1337, and its
counters are read over SIGUSR1. A watchdog ends the run if pylibfranka ever hangs.
"""

from __future__ import annotations

import faulthandler
import gc
import importlib.util
import os
import signal
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest

from qpwipe.apps.stub_process import StubProcess, free_loopback_host
from qpwipe.backends.base import TorqueConvention
from qpwipe.backends.franka.backend import FrankaBackend
from qpwipe.backends.franka.stub import StubConfig
from qpwipe.errors import BackendError, CommunicationError, QpwipeValueError
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

pytest.importorskip("pylibfranka", reason="FrankaBackend needs pylibfranka")

Q_START = (0.05, -0.6, -0.05, -2.3, 0.1, 1.8, 0.6)


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


@pytest.fixture(scope="module")
def stub_proc() -> Iterator[StubProcess]:
    """The stub for the functional tests: 1000 lost commands in a row allowed instead of the
    robot's 20, so that load on the shared 2-core machine does not fail them with a reflex they
    do not test (the silence test uses its own stub with 20)."""
    config = StubConfig(plant="pinocchio", q_start=Q_START, lost_command_limit=1000)
    with StubProcess(config) as proc:
        yield proc


@pytest.fixture
def strict_stub_proc() -> Iterator[StubProcess]:
    """A stub with the robot's rule: 20 lost commands in a row stop the motion."""
    with StubProcess(StubConfig(plant="pinocchio", q_start=Q_START)) as proc:
        yield proc


@pytest.fixture
def backend(stub_proc: StubProcess, model: RobotModel) -> Iterator[FrankaBackend]:
    faulthandler.dump_traceback_later(120, exit=True)
    franka = FrankaBackend(stub_proc.host, model=model)
    franka.recover()  # a previous test may have left a reflex
    yield franka
    franka.close()
    del franka
    gc.collect()  # disconnect before the next test (the stub serves one client at a time)
    faulthandler.cancel_dump_traceback_later()


def hold(backend: FrankaBackend, model: RobotModel, command: TorqueCommand) -> RobotState:
    """One cycle of "zero torque above gravity", computed like a controller does."""
    state = backend.read()
    gravity = model.gravity(state.q)
    command.set_total(gravity, gravity)
    backend.write(command)
    return state


@pytest.mark.slow
def test_backend_attributes(backend: FrankaBackend) -> None:
    assert backend.torque_convention is TorqueConvention.WITHOUT_GRAVITY
    assert backend.paces_itself is True
    assert backend.period_s == 1e-3
    assert not backend.motion_running


@pytest.mark.slow
def test_read_write_cycle(
    backend: FrankaBackend, model: RobotModel, stub_proc: StubProcess
) -> None:
    before = stub_proc.stats()
    state = backend.reset()
    assert not backend.motion_running, "reset does not start the motion"
    assert backend.reset(state.q.copy()).q is state.q  # where the arm is: fine
    peeked = backend.peek()
    assert not backend.motion_running, "peek does not start the motion"
    np.testing.assert_allclose(peeked.q, state.q, atol=1e-6)
    command = TorqueCommand()
    times = []
    for _ in range(500):
        times.append(hold(backend, model, command).t)
    assert backend.motion_running and backend.cycle == 500
    assert backend.peek() is None  # during the motion only read() takes states
    assert backend.cycle == 500
    steps = np.diff(times) * 1000  # t is the robot's clock [s]: whole ms, one per state
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert np.all(np.round(steps) >= 1) and np.median(np.round(steps)) == 1
    state = backend.read()
    assert state.tau_J is not None
    np.testing.assert_array_equal(state.f_ext, 0.0)
    np.testing.assert_allclose(state.dq, 0.0, atol=1e-4)
    backend.finish()
    assert not backend.motion_running
    stats = stub_proc.stats()
    assert stats["motions_finished"] == before["motions_finished"] + 1
    assert stats["motions_aborted"] == before["motions_aborted"]


@pytest.mark.slow
def test_torque_convention_plant_gets_command_plus_its_gravity(
    backend: FrankaBackend, model: RobotModel
) -> None:
    command = TorqueCommand()
    q0 = backend.read().q.copy()
    for _ in range(1000):  # 1 s of "zero torque above gravity": the arm holds still
        hold(backend, model, command)
    state = backend.read()
    assert np.abs(state.q - q0).max() < 1e-4
    # The robot applied tau_without_gravity + its own g(q): tau_J - tau_J_d = g(q).
    franka_state = backend.last_franka_state
    np.testing.assert_allclose(franka_state.tau_J_d, 0.0, atol=1e-6)
    assert state.tau_J is not None
    np.testing.assert_allclose(state.tau_J, model.gravity(state.q), atol=1e-3)
    # A torque above gravity on joint 7 (ramped under the rate limit) that would accelerate it
    # alone at 20 rad/s^2 (0.13 N m on the Panda, 0.05 N m on the FR3's lighter wrist): it turns
    # positive, and stays inside its limits (checked when the next test connects).
    push = 20.0 * float(model.mass_matrix(q0)[6, 6])
    for i in range(300):
        state = backend.read()
        gravity = model.gravity(state.q)
        extra = np.zeros(7)
        extra[6] = min(push, 0.05 * (i + 1))
        command.set_total(gravity + extra, gravity)
        backend.write(command)
    state = backend.read()
    franka_state = backend.last_franka_state
    assert franka_state.tau_J_d[6] == pytest.approx(push, abs=1e-6)
    assert state.dq[6] > 0.1 and state.q[6] > q0[6] + 0.01
    # tau_J = tau_J_d + g(q) at the q of the state before (1 ms earlier: q - dq dt).
    np.testing.assert_allclose(
        np.array(franka_state.tau_J) - np.array(franka_state.tau_J_d),
        model.gravity(state.q - 1e-3 * state.dq),
        atol=2e-3,
    )
    moved = np.abs(state.q - q0)
    assert moved[6] == moved.max(), "mostly joint 7 turns (the others only react)"


@pytest.mark.slow
def test_silence_raises_communication_error_then_recovery_works(
    strict_stub_proc: StubProcess, model: RobotModel
) -> None:
    faulthandler.dump_traceback_later(120, exit=True)
    backend = FrankaBackend(strict_stub_proc.host, model=model)
    try:
        _silence_then_recover(backend, model, strict_stub_proc)
    finally:
        backend.close()
        del backend
        gc.collect()
        faulthandler.cancel_dump_traceback_later()


def _silence_then_recover(backend: FrankaBackend, model: RobotModel, proc: StubProcess) -> None:
    command = TorqueCommand()
    for _ in range(100):
        hold(backend, model, command)
    backend.read()
    time.sleep(0.030)  # the controller goes silent for 30 ms
    t0 = time.monotonic()
    with pytest.raises(CommunicationError) as info:
        while time.monotonic() - t0 < 0.5:  # still silent: only reads
            backend.read()
    message = str(info.value)
    assert "communication_constraints_violation" in message
    assert backend.cycle >= 101 and f"cycle {backend.cycle} " in message
    assert "recover()" in message
    assert not backend.motion_running
    with pytest.raises(BackendError, match="recover"):
        backend.read()  # the robot is in reflex: no new motion
    backend.recover()
    for _ in range(10):  # kept short: this stub has the robot's 20 ms rule
        hold(backend, model, command)
    backend.read()
    backend.finish()
    stats = proc.stats()
    assert stats["communication_violations"] == 1 and stats["motions_finished"] == 1


def test_limits_are_checked_before_sending(backend: FrankaBackend, model: RobotModel) -> None:
    command = TorqueCommand()
    hold(backend, model, command)
    state = backend.read()
    gravity = model.gravity(state.q)
    jump = np.zeros(7)
    jump[0] = 3.0
    command.set_total(gravity + jump, gravity)
    with pytest.raises(QpwipeValueError, match="controller_torque_discontinuity"):
        backend.write(command)
    command.set_total(gravity, gravity)
    backend.write(command)  # the motion still runs: nothing was sent
    for _ in range(50):
        hold(backend, model, command)
    nan = TorqueCommand()
    nan.tau_without_gravity[:] = np.nan
    backend.read()
    with pytest.raises(QpwipeValueError, match="finite"):
        backend.write(nan)
    backend.write(command)
    backend.read()
    backend.finish()


@pytest.mark.slow
def test_unchecked_torque_jump_is_a_reflex(
    stub_proc: StubProcess, model: RobotModel, backend: FrankaBackend
) -> None:
    backend.close()
    franka = FrankaBackend(stub_proc.host, model=model, check_limits=False)
    try:
        command = TorqueCommand()
        for _ in range(20):
            hold(franka, model, command)
        # +-5 N m every cycle (a single jump would be legal after enough lost commands).
        with pytest.raises(BackendError, match="controller_torque_discontinuity") as info:
            for i in range(200):
                state = franka.read()
                gravity = model.gravity(state.q)
                jump = np.zeros(7)
                jump[1] = 5.0 if i % 2 == 0 else -5.0
                command.set_total(gravity + jump, gravity)
                franka.write(command)
        assert not isinstance(info.value, CommunicationError)
        assert f"cycle {franka.cycle} " in str(info.value)
        franka.recover()
    finally:
        franka.close()
        del franka
        gc.collect()


def test_reset_cannot_teleport(backend: FrankaBackend) -> None:
    state = backend.reset()
    here = state.q.copy()
    backend.reset(here + 0.01)
    far = here.copy()
    far[3] += 0.5
    with pytest.raises(QpwipeValueError, match=r"cannot be teleported.*joint 4"):
        backend.reset(far)
    with pytest.raises(QpwipeValueError, match="7 finite"):
        backend.reset(np.zeros(6))


def test_write_without_read_and_use_after_close(backend: FrankaBackend) -> None:
    with pytest.raises(BackendError, match="read\\(\\) first"):
        backend.write(TorqueCommand())
    backend.close()
    backend.close()  # idempotent
    with pytest.raises(BackendError, match="closed"):
        backend.read()


def test_close_finishes_a_running_motion(
    backend: FrankaBackend, model: RobotModel, stub_proc: StubProcess
) -> None:
    before = stub_proc.stats()
    command = TorqueCommand()
    for _ in range(100):
        hold(backend, model, command)
    backend.read()
    backend.close()
    stats = stub_proc.stats()
    assert stats["motions_finished"] == before["motions_finished"] + 1
    assert stats["motions_aborted"] == before["motions_aborted"]


@pytest.mark.slow
def test_the_stub_child_outlives_a_sigint() -> None:
    """A Ctrl-C in the terminal goes to the whole process group: the stub child ignores it
    and keeps serving, so the client can stop its motion; SIGTERM (stop) still ends it."""
    with StubProcess(StubConfig(plant="pinocchio")) as other:
        assert other.running
        os.kill(other.pid, signal.SIGINT)
        time.sleep(0.5)
        assert other.running  # still serving
        assert other.stats()
        franka = FrankaBackend(other.host, model=RobotModel())  # and still answering a client
        try:
            assert franka.read().q.shape == (7,)
        finally:
            franka.close()
    assert not other.running and other.returncode == 0  # SIGTERM: a clean stop


def test_connection_failure_is_a_backend_error() -> None:
    host = free_loopback_host()  # nothing listens there
    t0 = time.monotonic()
    with pytest.raises(BackendError, match=f"cannot connect to the Franka robot at {host}"):
        FrankaBackend(host)
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(QpwipeValueError, match="realtime"):
        FrankaBackend(host, realtime="sometimes")  # type: ignore[arg-type]


def test_missing_pylibfranka_is_explained(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pylibfranka", None)
    with pytest.raises(BackendError, match=r"pip install qpwipe\[franka\]"):
        FrankaBackend("127.0.0.1")


def _mujoco_backend_available() -> bool:
    try:
        return importlib.util.find_spec("qpwipe.backends.mujoco.backend") is not None
    except ImportError:
        return False


@pytest.mark.slow
def test_default_mujoco_plant_holds_the_arm(model: RobotModel) -> None:
    if not _mujoco_backend_available():
        pytest.skip("qpwipe.backends.mujoco.backend (the default plant) is not written yet")
    faulthandler.dump_traceback_later(180, exit=True)
    try:
        with StubProcess(StubConfig(plant="mujoco"), startup_timeout=120) as proc:
            franka = FrankaBackend(proc.host, model=model)
            try:
                command = TorqueCommand()
                q0 = franka.read().q.copy()
                for _ in range(500):
                    hold(franka, model, command)
                state = franka.read()
                franka.finish()
            finally:
                franka.close()
                del franka
                gc.collect()
            assert "falling back" not in proc.log_text()
            # MuJoCo's model is not the controller's: allow a slow drift, not a fall.
            assert np.abs(state.q - q0).max() < 0.05
            assert proc.stats()["motions_finished"] == 1
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.mark.slow
def test_a_robot_that_is_not_the_told_one_is_refused() -> None:
    """A Panda stub, an FR3 model: refused on connecting, naming what the robot is."""
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        config = StubConfig(robot="panda", plant="pinocchio", q_start=Q_START)
        with StubProcess(config) as proc:
            with pytest.raises(BackendError) as info:
                FrankaBackend(proc.host, model=RobotModel(robot="fr3"))
            gc.collect()
            message = str(info.value)
            assert "told it is a 'fr3'" in message and "that of a 'panda'" in message
            assert "--robot panda" in message
            # the check measured a real difference (the FR3 and the Panda differ by 3-6 %)
            assert "fr3: mass matrix 5." in message or "fr3: mass matrix 4." in message, message
            # the told robot passes, with the differences it measured
            backend = FrankaBackend(proc.host, model=RobotModel(robot="panda"))
            try:
                check = backend.model_check
                assert check is not None and check.matches and check.closest.robot == "panda"
                assert check.closest.mass_error < 1e-6 and check.closest.gravity_error_nm < 1e-4
                assert check.end_effector_mass_kg == pytest.approx(
                    check.model_end_effector_mass_kg, abs=1e-6)
            finally:
                backend.close()
                del backend
                gc.collect()
    finally:
        faulthandler.cancel_dump_traceback_later()


@pytest.mark.slow
def test_a_configuration_outside_the_models_limits_is_refused() -> None:
    """An FR3 whose joint 6 is at 0.3 rad (inside the Panda's range, below the FR3's 0.5445)."""
    faulthandler.dump_traceback_later(120, exit=True)
    try:
        q_start = (0.0, -0.6, 0.0, -2.3, 0.0, 0.3, 0.6)
        config = StubConfig(robot="fr3", plant="pinocchio", q_start=q_start)
        with StubProcess(config) as proc:
            with pytest.raises(BackendError, match=(
                r"joint 6 is at 0\.3000 rad, outside the fr3's limits \[0\.5445, 4\.5169\] rad; "
                r"refusing to start"
            )):
                FrankaBackend(proc.host, model=RobotModel(robot="fr3"))
            gc.collect()
            assert proc.stats()["motions_started"] == 0
    finally:
        faulthandler.cancel_dump_traceback_later()
