"""The robot stub's safety options: no force reading (``StubConfig.force_reading``,
``qpwipe stub --no-force``) and loopback only unless ``--allow-remote``."""

from __future__ import annotations

import time

import numpy as np
import pytest

from qpwipe.backends.franka.stub import RobotStub, StubConfig
from qpwipe.cli.stub import is_loopback_host, main
from qpwipe.robot.model import RobotModel

PRESS_DEPTH_M = 0.004
"""How far below the board's surface the pad's face is put [m]: the board pushes back."""


def _pressing_start() -> tuple[float, ...]:
    """Joint positions [rad] with the pad's face 4 mm into the default board at its centre."""
    robot = RobotModel()
    rotation = robot.tool_pose(robot.q_home).rotation
    q = robot.inverse_kinematics(np.array([0.5, 0.0, 0.02 - PRESS_DEPTH_M]), rotation)
    return tuple(float(v) for v in q)


def _settled_state(config: StubConfig) -> tuple[np.ndarray, float]:
    """The stub's reported ``O_F_ext_hat_K`` and its plant's true pad force [N] once the arm,
    held by the idle hold while pressing into the board, has settled (at most 10 s)."""
    with RobotStub("127.0.0.1", 0, config=config) as stub:
        deadline = time.monotonic() + 10.0
        while not stub.at_rest:
            if time.monotonic() > deadline:
                raise AssertionError("the stub's arm did not settle within 10 s")
            time.sleep(0.01)
        time.sleep(0.05)  # a few states after the plant froze
        state = stub.last_state()
        assert state is not None
        force = float(stub.plant.pad_contact_normal_force_n)  # type: ignore[attr-defined]
        return np.array(state.O_F_ext_hat_K, dtype=float), force


@pytest.fixture(scope="module")
def q_pressing() -> tuple[float, ...]:
    return _pressing_start()


def test_without_force_reading_the_wrench_is_zero_while_the_pad_presses(q_pressing) -> None:
    """Issue 17, row "a force reading that stays at 0 (a broken estimate, or a simulator
    without contact forces) while the pad pushes on a board": the stub can now play that
    robot. With the reading on, the reported wrench is the plant's contact force (Franka's sign:
    what the robot applies, -z on a horizontal board); with it off it is exactly 0 while the
    plant still presses."""
    reported, pressing = _settled_state(StubConfig(q_start=q_pressing))
    assert pressing > 2.0
    assert reported[2] == pytest.approx(-pressing, rel=0.05, abs=0.2)
    silent, pressing_silent = _settled_state(StubConfig(q_start=q_pressing, force_reading=False))
    assert pressing_silent > 2.0
    np.testing.assert_array_equal(silent, np.zeros(6))


def test_force_reading_round_trips_through_toml_and_the_command_line(tmp_path) -> None:
    config = StubConfig(force_reading=False)
    path = tmp_path / "stub.toml"
    path.write_text(config.to_toml())
    assert StubConfig.from_toml(path) == config
    from qpwipe.cli.stub import _build_parser

    assert _build_parser().parse_args(["--no-force"]).no_force


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.168.1.20", "10.0.0.1", "robot.lab"])
def test_a_non_loopback_address_is_refused_without_allow_remote(host, capsys) -> None:
    """Issue 17, row "qpwipe stub --host 0.0.0.0 binds a robot simulator on every interface,
    no warning": refused (exit status 2, nothing bound) with the reason and the way round it."""
    assert main(["--host", host]) == 2
    err = capsys.readouterr().err
    assert "not a loopback address" in err and "--allow-remote" in err
    assert "without authentication" in err


def test_loopback_addresses_are_accepted() -> None:
    for host in ("127.0.0.1", "127.0.0.5", "localhost", "::1"):
        assert is_loopback_host(host)
    for host in ("0.0.0.0", "::", "172.16.0.2", "example.org"):
        assert not is_loopback_host(host)
