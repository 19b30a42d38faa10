"""How a behaviour talks to a controller: the QP controller or the impedance baseline.

A :class:`ReferenceSink` is everything a behaviour uses of its controller: the pose reference
it writes every cycle (:class:`ReferenceArrays`, base frame), pressing on the board and
releasing it, the step and the safe hold, the state check, the tool pose of a state, the robot
model, and whether the last step fell back to the safe hold. Nothing else in
:mod:`qpwipe.behaviours` touches a controller, so another controller needs only another sink.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from qpwipe.control.config import DEFAULTS
from qpwipe.control.controller import Controller
from qpwipe.control.reference import PoseReference, hold_reference
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.rotations import check_rotation
from qpwipe.robot.state import RobotState, TorqueCommand

__all__ = [
    "DrivenController", "EquilibriumController", "ImpedanceSink", "QPSink", "ReferenceArrays",
    "ReferenceSink", "make_sink",
]


class ReferenceArrays(NamedTuple):
    """The tool's pose reference of one cycle, base frame: preallocated arrays written in place.

    Attributes:
        p: Position [m], (3,).
        v: Linear velocity [m/s], (3,).
        a: Linear acceleration [m/s^2], (3,).
        R: Orientation (tool axes in the base frame), (3, 3).
        w: Angular velocity [rad/s], (3,).
        dw: Angular acceleration [rad/s^2], (3,).
    """

    p: NDArray[np.float64]
    v: NDArray[np.float64]
    a: NDArray[np.float64]
    R: NDArray[np.float64]
    w: NDArray[np.float64]
    dw: NDArray[np.float64]

    @classmethod
    def zeros(cls) -> ReferenceArrays:
        """New arrays: at the base origin, at rest, identity orientation."""
        return cls(np.zeros(3), np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros(3))

    def hold(self, point: NDArray[np.float64], rotation: NDArray[np.float64]) -> None:
        """At rest at ``point`` [m] with orientation ``rotation`` (base frame): one compiled
        call, where six numpy calls cost 3-20 µs each when their code has not run for
        seconds."""
        hold_reference(point, rotation, self.p, self.v, self.a, self.R, self.w, self.dw)


class ReferenceSink(Protocol):
    """What a behaviour uses of a controller (QP or impedance)."""

    command: TorqueCommand
    robot: RobotModel
    reference: ReferenceArrays
    """The arrays the behaviour writes the reference into; :meth:`step` tracks them."""
    tool_position: NDArray[np.float64]
    """The tool's position [m], base frame, at the state of the last :meth:`step` or
    :meth:`hold`: a view the next one overwrites (reading it costs nothing)."""
    tracking_error: NDArray[np.float64]
    """The tool's position error ``p_ref - p`` [m], base frame, of the last :meth:`step`
    (its state against its reference), written in place by each step; zero before the
    first. The first three entries are the position error (the QP's array also holds the
    orientation error [rad] after them)."""
    tracks_reference: bool
    """True when the controller drives the tool onto :attr:`reference`, so that a large
    tracking error means something is wrong (the QP: ``tracking_max_mm`` 0.12 mm in the
    ``metrics.json`` of ``qpwipe wipe``); False when the reference is an equilibrium the tool
    lags by design (the impedance law: 80.9 mm with ``qpwipe wipe --controller impedance``)."""
    max_force_n: float
    """The largest pressing force [N] the controller asks for."""

    def press(self, force_n: float) -> None:
        """Press on the board with ``force_n`` [N] (the first call after a release enters
        contact)."""

    def release(self) -> None:
        """Leave contact: every axis tracks the reference again (nothing when not pressing)."""

    def use_board(self, board_rotation: NDArray[np.float64]) -> None:
        """Press on a board of frame ``board_rotation`` (columns: in-plane x, in-plane y,
        normal; base frame) from the next contact on: checked and prepared here, a cost that
        belongs off a transition's cycle.

        Raises:
            QpwipeValueError: ``board_rotation`` is not a rotation, or the sink is pressing.
        """

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """The controller's torque [N m] for ``state``, tracking :attr:`reference`."""
        ...

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """The controller's safe hold torque [N m]."""
        ...

    def warm_up(self, state: RobotState, steps: int, reference: tuple[NDArray[np.float64], ...]
                ) -> None:
        """The controller's warm-up on ``state``, tracking ``reference`` ``(p, v, a, R, w,
        dw)``."""

    def check_state(self, state: RobotState) -> None:
        """Raise :class:`~qpwipe.errors.InvalidStateError` naming the field if ``state`` is
        unusable."""

    def tool_pose(self, state: RobotState) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The tool's position [m] and rotation at ``state``, base frame (new arrays)."""
        ...

    def solver_failed(self) -> bool:
        """True when the last :meth:`step` fell back to the safe hold."""
        ...

    def failure_status(self) -> str:
        """The solver's status of the last step (for a fault message)."""
        ...


class QPSink:
    """Drives :class:`~qpwipe.control.controller.Controller`: the reference arrays are the
    tracking task's own (written in place, no copy per cycle); pressing is the force task
    through the contact switch on ``board_rotation``, checked here, once
    (:meth:`~qpwipe.control.controller.Controller.contact_switch`)."""

    def __init__(self, controller: Controller, board_rotation: NDArray[np.float64]) -> None:
        self.controller = controller
        self.command = controller.command
        self.robot = controller.robot
        self._switch = controller.contact_switch(board_rotation)
        self._force = controller.force
        self._pressing = False
        r = controller.tracking.reference  # the behaviour owns the reference from now on
        self.reference = ReferenceArrays(r.position, r.velocity, r.acceleration, r.rotation,
                                         r.angular_velocity, r.angular_acceleration)
        self._first = PoseReference()  # the warm-up's reference, allocated once
        self.tool_position = controller.terms.position
        # the tracking task's error, computed in each step's assembly (position, orientation)
        self.tracking_error = controller.diagnostics.tracking_error
        self.tracks_reference = True
        self.max_force_n = float(controller.force.max_force_n)

    def track(self, p: NDArray[np.float64], v: NDArray[np.float64], a: NDArray[np.float64],
              R: NDArray[np.float64], w: NDArray[np.float64], dw: NDArray[np.float64]) -> None:
        """Copy a pose reference (base frame: m, m/s, m/s^2, rad/s, rad/s^2) into the tracking
        task."""
        self.controller.tracking.reference.copy_from(p, v, a, R, w, dw)

    def press(self, force_n: float) -> None:
        if not self._pressing:
            self._switch.enter(force_n)
            self._pressing = True
        else:
            self._force.desired_force_n = force_n

    def release(self) -> None:
        if self._pressing:
            self._switch.leave()
            self._pressing = False

    def use_board(self, board_rotation: NDArray[np.float64]) -> None:
        if self._pressing:
            raise QpwipeValueError("use_board: the sink is pressing; release the board first")
        self._switch = self.controller.contact_switch(board_rotation)

    def step(self, state: RobotState) -> NDArray[np.float64]:
        return self.controller.step(state)

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        return self.controller.hold(state)

    def warm_up(self, state: RobotState, steps: int, reference: tuple[NDArray[np.float64], ...]
                ) -> None:
        self._first.copy_from(*reference)
        self.controller.warm_up(state, steps, self._first)

    def check_state(self, state: RobotState) -> None:
        self.controller.check_state(state)

    def tool_pose(self, state: RobotState) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        terms = self.controller.terms
        terms.update(state.q, state.dq)
        return terms.position.copy(), terms.rotation.copy()

    def solver_failed(self) -> bool:
        return self.controller.diagnostics.safe_fallback

    def failure_status(self) -> str:
        return str(self.controller.diagnostics.status.value)


@runtime_checkable
class EquilibriumController(Protocol):
    """A controller that pulls the tool toward an equilibrium pose with a stiffness, as
    :class:`~qpwipe.baselines.impedance.ImpedanceController` does (named by its members, so
    that this layer does not import the baselines above it)."""

    command: TorqueCommand
    robot: RobotModel
    terms: DynamicsTerms
    stiffness_target: NDArray[np.float64]

    def set_target(self, position: NDArray[np.float64],
                   rotation: NDArray[np.float64] | None = None) -> None: ...

    def step(self, state: RobotState) -> NDArray[np.float64]: ...

    def hold(self, state: RobotState) -> NDArray[np.float64]: ...

    def check_state(self, state: RobotState) -> None: ...


class ImpedanceSink:
    """Drives :class:`~qpwipe.baselines.impedance.ImpedanceController` the seed's way: the
    equilibrium pose follows the reference, and pressing puts it ``force / K`` below the board
    surface (``K`` the normal stiffness)."""

    def __init__(self, controller: EquilibriumController,
                 board_rotation: NDArray[np.float64]) -> None:
        self.controller = controller
        self.command = controller.command
        self.robot = controller.robot
        self.reference = ReferenceArrays.zeros()
        self.tool_position = controller.terms.position
        self.tracking_error = np.zeros(3)
        self.tracks_reference = False
        # the law has no force bound of its own: the QP's default stands for it
        self.max_force_n = float(DEFAULTS.max_force_n)
        self._depth = 0.0
        self._normal = check_rotation("board_rotation", board_rotation)[:, 2].copy()
        self._target = np.zeros(3)

    def press(self, force_n: float) -> None:
        stiffness = float(self.controller.stiffness_target[2])
        self._depth = force_n / stiffness if stiffness > 0.0 else 0.0

    def release(self) -> None:
        self._depth = 0.0

    def use_board(self, board_rotation: NDArray[np.float64]) -> None:
        if self._depth > 0.0:
            raise QpwipeValueError("use_board: the sink is pressing; release the board first")
        self._normal = check_rotation("board_rotation", board_rotation)[:, 2].copy()

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """The equilibrium pose from this cycle's reference, then the impedance law."""
        ref = self.reference
        np.copyto(self._target, ref.p)
        if self._depth > 0.0:
            self._target -= self._depth * self._normal
        self.controller.set_target(self._target, ref.R)
        tau = self.controller.step(state)
        np.subtract(ref.p, self.controller.terms.position, out=self.tracking_error)
        return tau

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        return self.controller.hold(state)

    def warm_up(self, state: RobotState, steps: int, reference: tuple[NDArray[np.float64], ...]
                ) -> None:
        """Nothing: the impedance law's one compiled call is compiled at import (explicit
        signature), and the extra cost of its first call is a fraction of a period."""

    def check_state(self, state: RobotState) -> None:
        self.controller.check_state(state)

    def tool_pose(self, state: RobotState) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        terms = self.controller.terms
        terms.update(state.q, state.dq)
        return terms.position.copy(), terms.rotation.copy()

    def solver_failed(self) -> bool:
        return False

    def failure_status(self) -> str:
        return "none"


DrivenController = Controller | EquilibriumController
"""The controllers a behaviour drives: the QP controller or an :class:`EquilibriumController`."""


def make_sink(controller: DrivenController,
              board_rotation: NDArray[np.float64]) -> QPSink | ImpedanceSink:
    """The :class:`ReferenceSink` for a QP controller or an :class:`EquilibriumController`
    (the impedance baseline) on a board whose frame in the base frame is ``board_rotation``
    (columns: in-plane x, in-plane y, normal).

    Raises:
        QpwipeValueError: another kind of controller, or a ``board_rotation`` that is not a
            rotation matrix.
    """
    if isinstance(controller, Controller):
        return QPSink(controller, board_rotation)
    if isinstance(controller, EquilibriumController):
        return ImpedanceSink(controller, board_rotation)
    raise QpwipeValueError(
        f"unsupported controller type {type(controller).__name__}: a behaviour drives a "
        "qpwipe.control.controller.Controller or a controller with an equilibrium pose "
        "(set_target, stiffness_target: qpwipe.baselines.impedance.ImpedanceController)"
    )
