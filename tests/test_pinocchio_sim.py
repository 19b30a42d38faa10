"""PinocchioBackend's torque limits: a torque beyond the robot's is refused naming the joint,
nothing of it applied; in the control loop the robot then gets the hold."""

from __future__ import annotations

import numpy as np
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.controller import Controller
from qpwipe.errors import BackendError, TorqueLimitError
from qpwipe.realtime.config import LoopConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.realtime.report import report_from
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel()


def test_a_torque_beyond_the_limits_is_refused_and_nothing_of_it_applied(robot) -> None:
    """Issue 17, row "MujocoBackend.write of 1e6 N m ... (PinocchioBackend too)": the write
    raises a BackendError naming the joint and the limit; the applied torque stays the last
    one taken and time does not advance."""
    plant = PinocchioBackend(robot)
    state = plant.reset()
    safe = TorqueCommand()
    g = robot.gravity(state.q)
    safe.set_total(g, g)
    plant.write(safe)
    applied = state.tau_J.copy()
    t = state.t
    huge = TorqueCommand()
    huge.set_total(g, g)
    huge.tau_total[6] = -1e6
    with pytest.raises(BackendError, match=r"joint 7 torque -1e\+06 N m is beyond its limit "
                       r"\+-12\.0 N m") as info:
        plant.write(huge)
    assert isinstance(info.value, TorqueLimitError)
    assert state.t == t
    np.testing.assert_array_equal(state.tau_J, applied)
    with pytest.raises(BackendError, match="no command submitted"):
        plant.advance()
    clipping = PinocchioBackend(robot, torque_limit="clip")
    clipped = clipping.reset()
    clipping.write(huge)
    assert clipped.tau_J[6] == -12.0


class _Spiking:
    """The QP controller's hold (the arm kept at rest), whose command gets 1e6 N m on joint 4
    from cycle ``at`` (a bug)."""

    def __init__(self, controller: Controller, at: int) -> None:
        self.controller = controller
        self.command = controller.command
        self.at = at
        self.cycles = 0

    def step(self, state: RobotState) -> np.ndarray:
        tau = self.controller.hold(state)
        self.command.safe = False
        self.cycles += 1
        if self.cycles >= self.at:
            self.command.tau_total[3] = 1e6
        return tau

    def hold(self, state: RobotState) -> np.ndarray:
        return self.controller.hold(state)


@pytest.mark.slow
def test_in_the_loop_the_refused_command_is_followed_by_the_hold(robot) -> None:
    """The refusal ends the run as an error does: the loop sends one hold command (gravity and
    damping), which the backend applies, and the arm never moves fast."""
    plant = PinocchioBackend(robot, joint_damping=0.5)
    plant.reset()
    controller = Controller(robot)
    spiking = _Spiking(controller, at=50)
    seen: list[float] = []

    def hook(cycle: int, state: RobotState, command: TorqueCommand) -> None:
        seen.append(float(np.abs(state.dq).max()))

    loop = ControlLoop(spiking, plant, LoopConfig(handle_signals=False), on_cycle=hook)
    with pytest.raises(TorqueLimitError, match="joint 4") as info:
        loop.run(max_cycles=200)
    report = report_from(info.value)
    assert report is not None and report.hold_cycles == 1 and report.cycles == 49
    state = plant.read()
    np.testing.assert_allclose(state.tau_J, controller.command.tau_total)
    assert controller.command.safe
    assert max(seen) < 0.05 and float(np.abs(state.dq).max()) < 0.05
