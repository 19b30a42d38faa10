"""The contact switch: one prepared write that does what the tasks' own setters do."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.control.contact import scatter
from qpwipe.control.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.state import RobotState


def test_scatter_writes_the_given_slots_only() -> None:
    buffer = np.arange(10.0)
    scatter(buffer, np.array([7, 2, 9]), np.array([-1.0, -2.0, -3.0]))
    np.testing.assert_array_equal(buffer, [0, 1, -2, 3, 4, 5, 6, -1, 8, -3])
    with pytest.raises(IndexError, match="outside the buffer"):
        scatter(buffer, np.array([10]), np.array([1.0]))
    with pytest.raises(IndexError, match="outside the buffer"):
        scatter(buffer, np.array([0, -1]), np.array([1.0, 1.0]))
    np.testing.assert_array_equal(buffer, [0, 1, -2, 3, 4, 5, 6, -1, 8, -3])  # none written
    with pytest.raises(ValueError, match="as many indices as values"):
        scatter(buffer, np.array([1, 2]), np.array([1.0]))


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
                           ("force", "normal")):
            np.testing.assert_array_equal(getattr(getattr(by_switch, task), name),
                                          getattr(getattr(by_setters, task), name), name)
        assert by_switch.in_contact == by_setters.in_contact
        assert by_switch.force.desired_force_n == by_setters.force.desired_force_n
        np.testing.assert_allclose(by_switch.parts_buffer, by_setters.parts_buffer, rtol=0,
                                   atol=1e-8)

    run(20)
    for force in (8.0, 11.5):
        by_setters.tracking.set_selection(board, weights)
        by_setters.force.set_desired_force(force)
        by_setters.force.activate(board[:, 2])
        switch.enter(force)
        same()
        assert by_switch.in_contact and by_switch.force.desired_force_n == force
        np.testing.assert_array_equal(by_switch.tracking.axis_weights, weights)
        run(30)
        by_setters.tracking.set_selection(board, np.ones(6))
        by_setters.force.deactivate()
        switch.leave()
        same()
        assert not by_switch.in_contact and by_switch.force.integral == 0.0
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
    params = ctrl.parts_buffer.copy()
    with pytest.raises(QpwipeValueError, match="exceeds the task's max_force_n"):
        switch.enter(ctrl.force.max_force_n + 1.0)
    with pytest.raises(QpwipeValueError, match="desired force must be >= 0"):
        switch.enter(-1.0)
    with pytest.raises(QpwipeValueError, match="desired force must be finite"):
        ctrl.enter_contact(np.eye(3), math.nan)
    np.testing.assert_array_equal(ctrl.parts_buffer, params)
    assert not ctrl.in_contact


def test_the_contact_switch_is_a_read_only_snapshot(robot) -> None:
    switch = Controller(robot).contact_switch(np.eye(3))
    for array in (switch.rotation, switch.contact_weights, switch.normal):
        with pytest.raises(ValueError, match="read-only"):
            array[0] = 2.0
