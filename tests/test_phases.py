"""The pieces of a contact behaviour: the force ramp against its closed form, the contact
watch's counts, and the pieces composed into another behaviour (a touch probe) on a
Pinocchio plant with a spring board."""

from __future__ import annotations

import enum

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.behaviours.base import Behaviour, Guard
from qpwipe.behaviours.board import Board
from qpwipe.behaviours.guards import LimitGuard
from qpwipe.behaviours.phases import (
    ContactRamp,
    ContactWatch,
    Descent,
    ForceProfile,
    LiftOff,
    PoseSegment,
    lap_time_law,
    wipe_orientation,
)
from qpwipe.behaviours.sinks import make_sink
from qpwipe.control.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import CircularPath, RectilinearPath
from qpwipe.robot.state import RobotState

BOARD_Z = 0.02


def test_the_contact_ramp_is_the_smoothstep_from_the_contact_force() -> None:
    ramp = ContactRamp(10.0, 0.5)
    assert isinstance(ramp, ForceProfile)
    f0 = 5.3
    for t_s in (-0.1, 0.0):
        assert ramp(t_s, 0.0, f0) == f0
    for t_s in (0.5, 0.7, 30.0):
        assert ramp(t_s, 0.0, f0) == 10.0  # exact: 10 - f0 is exact for f0 in [5, 20]
    for x in (0.1, 0.25, 0.5, 0.9):
        expected = f0 + (10.0 - f0) * (3 * x**2 - 2 * x**3)
        assert ramp(0.5 * x, 0.123, f0) == pytest.approx(expected, rel=1e-15)
    assert ramp(0.25, 0.0, f0) == pytest.approx(0.5 * (f0 + 10.0), rel=1e-15)
    with pytest.raises(QpwipeValueError, match="ramp_s"):
        ContactRamp(10.0, 0.0)


def test_the_seed_time_law_covers_the_laps_and_refuses_laps_on_an_open_path() -> None:
    circle = CircularPath((0.5, 0.0, 0.02), 0.1)
    law = lap_time_law(circle, 3, 2.0)
    assert (law.q_i, law.q_f, law.t_f) == (0.0, 3 * circle.length, 6.0)
    line = RectilinearPath((0.4, 0.0, 0.02), (0.6, 0.0, 0.02))
    assert lap_time_law(line, 1, 2.0).q_f == line.length
    with pytest.raises(QpwipeValueError, match="laps = 2: a path that is not periodic"):
        lap_time_law(line, 2, 2.0)


def test_the_contact_watch_counts_lost_cycles_and_separate_losses() -> None:
    events: list[tuple[float, str]] = []
    watch = ContactWatch(1.0, events)
    forces = [0.5, 5.0, 0.2, 0.3, 5.0, 5.0, 0.1]
    expected = [True, True, True, True, True, False, True]
    for k, (force, should_hold) in enumerate(zip(forces, expected, strict=True)):
        watch.update(k * 1e-3, force, should_hold)
    # cycle 5 is not expected to hold: the regained contact there is still recorded
    assert watch.lost_cycles == 4 and watch.losses == 3
    assert [text for _, text in events] == [
        "contact lost (0.50 N)", "contact regained", "contact lost (0.20 N)",
        "contact regained", "contact lost (0.10 N)",
    ]


def test_a_pose_segment_slerps_the_orientation_under_the_position_profile(robot) -> None:
    R0 = robot.tool_pose(robot.q_home).rotation
    R1 = pin.exp3(np.array([0.3, -0.2, 0.5])) @ R0
    start, end = np.array([0.3, 0.0, 0.4]), np.array([0.5, 0.1, 0.1])
    seg = PoseSegment(start, end, R0, R1, 0.2, 0.5, 1.0)
    p, v, a, R, w, dw = (np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3),
                         np.zeros(3))
    half = 0.5 * (seg.t_start + seg.t_end)
    seg.sample(half, p, v, a, R, w, dw)
    np.testing.assert_allclose(p, 0.5 * (start + end), atol=1e-12)
    np.testing.assert_allclose(R, R0 @ pin.exp3(0.5 * pin.log3(R0.T @ R1)), atol=1e-12)
    # w is the derivative of R (finite differences of the sampled rotations)
    h = 1e-6
    Rm, Rp = np.eye(3), np.eye(3)
    seg.sample(half - h, p, v, a, Rm, w, dw)
    seg.sample(half + h, p, v, a, Rp, w, dw)
    seg.sample(half, p, v, a, R, w, dw)
    np.testing.assert_allclose(w, pin.log3(Rp @ Rm.T) / (2 * h), atol=1e-6)
    seg.sample(seg.t_end + 1.0, p, v, a, R, w, dw)
    np.testing.assert_allclose(R, R1, atol=1e-12)
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(w, 0.0)
    assert np.linalg.norm(p - end) < 1e-12


class Phase(enum.IntEnum):
    APPROACH = 0
    DESCEND = 1
    LIFT = 2
    DONE = 3
    FAULT = 4


class TouchProbe:
    """Another behaviour from the same pieces: approach above ``point``, descend to contact,
    unload and lift off from wherever the board was touched; ``contact_point`` is the tool's
    position when contact was declared."""

    def __init__(self, controller: Controller, board: Board, point: np.ndarray) -> None:
        self.sink = make_sink(controller, board.R)
        self.command = self.sink.command
        self.events: list[tuple[float, str]] = []
        self.phase = Phase.APPROACH
        self.done = False
        self.fault_reason: str | None = None
        self.contact_point: np.ndarray | None = None
        n = board.normal
        home = self.sink.robot.tool_pose(self.sink.robot.q_home)
        self.rotation = wipe_orientation(home.rotation, n)
        self.hover = point + 0.03 * n
        self.descent = Descent(self.sink.reference, self.hover, n, self.rotation, 0.06, 0.02, 5.0)
        self.lift = LiftOff(self.sink, point, n, self.rotation, 0.03, 0.05, 0.2, 1.0, self.events)
        self.guard = LimitGuard(self.sink.robot.limits)
        self.approach: PoseSegment | None = None

    def warm_up(self, state: RobotState, steps: int = 3) -> None:
        """Nothing to pay in advance here."""

    def hold(self, state: RobotState) -> np.ndarray:
        return self.sink.hold(state)

    def step(self, state: RobotState) -> np.ndarray:
        t, force = state.t, -float(state.f_ext[2])
        reason = self.guard.check(state)
        if reason is not None:
            self.fault_reason, self.phase = reason, Phase.FAULT
        if self.phase is Phase.FAULT:
            return self.sink.hold(state)
        if self.approach is None:
            position, rotation = self.sink.tool_pose(state)
            self.approach = PoseSegment(position, self.hover, rotation, self.rotation, 0.3, 1.0,
                                        t)
        if self.phase is Phase.APPROACH:
            self.approach.sample(t, *self.sink.reference)
            if t >= self.approach.t_end:
                self.phase = Phase.DESCEND
                self.descent.start_at(t)
        elif self.phase is Phase.DESCEND:
            status = self.descent.step(t, force)
            if status == Descent.CONTACT:
                self.contact_point = self.sink.tool_pose(state)[0]
                self.lift.start_at(t, force, at=self.contact_point)
                self.phase = Phase.LIFT
            elif status == Descent.MISSED:
                self.fault_reason, self.phase = "no contact", Phase.FAULT
                return self.sink.hold(state)
        if self.phase is Phase.LIFT and self.lift.step(t, force) == LiftOff.FREE:
            self.phase, self.done = Phase.DONE, True
        return self.sink.step(state)


def _board_env(z: float):
    def wrench(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
        w = np.zeros(6)
        depth = z - tool.translation[2]
        if depth > 0.0:
            w[2] = max(20_000.0 * depth - 80.0 * twist[2], 0.0)
        return w

    return wrench


@pytest.mark.slow
@pytest.mark.parametrize("actual_z", [BOARD_Z, BOARD_Z - 0.012])
def test_the_pieces_make_a_touch_probe_that_finds_the_board(robot, actual_z) -> None:
    """Descent and lift-off composed anew: the contact is found at the board's true height
    (not the told one), the unloading holds there, the lift starts from there."""
    plant = PinocchioBackend(robot, environment=_board_env(actual_z), substeps=4)
    controller = Controller(robot)
    told = np.array([0.5, 0.05, BOARD_Z])
    probe = TouchProbe(controller, Board(tuple(told)), told)
    assert isinstance(probe, Behaviour)
    assert isinstance(probe.guard, Guard)
    state = plant.read()
    heights, forces = [], []
    for _ in range(15_000):
        probe.step(state)
        plant.write(probe.command)
        state = plant.read()
        heights.append(float(probe.sink.reference.p[2]))
        forces.append(-float(state.f_ext[2]))
        if probe.done or probe.fault_reason is not None:
            break
    assert probe.done, probe.fault_reason
    assert probe.contact_point is not None
    # 5 N on a 20 kN/m spring is 0.25 mm deep; the descent goes 2 cm/s
    assert probe.contact_point[2] == pytest.approx(actual_z, abs=1.5e-3)
    np.testing.assert_allclose(probe.contact_point[:2], told[:2], atol=1e-3)
    assert [text for _, text in probe.events] == ["unloaded: lifting off"]
    lift_start = probe.lift.end_point - 0.03 * np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(lift_start, probe.contact_point, atol=1e-12)
    assert heights[-1] == pytest.approx(probe.contact_point[2] + 0.03, abs=1e-9)
    assert forces[-1] < 1.0 and not controller.in_contact
    assert max(forces) < 15.0
