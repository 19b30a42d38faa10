"""What a behaviour is to the control loop, and what a guard is to a behaviour.

A *behaviour* is a state machine that sets a controller's references every cycle and returns
the controller's torque: to :class:`~qpwipe.realtime.loop.ControlLoop` it is the
:class:`~qpwipe.control.protocol.TorqueController` it runs (``step``, ``hold``, ``command``,
``warm_up`` before the first tick), and to whoever drives the loop it says when the task is
over (``done``), why it stopped short (``fault_reason``), where it is (``phase``) and what
happened (``events``).

A *guard* is one condition a behaviour checks every cycle before it moves (a joint beyond its
limit, ...): a reason to fault, or None.
"""

from __future__ import annotations

import enum
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from qpwipe.robot.state import RobotState, TorqueCommand

__all__ = ["Behaviour", "Guard"]


@runtime_checkable
class Behaviour(Protocol):
    """A task the 1 kHz loop runs as its controller.

    ``step`` and ``hold`` overwrite :attr:`command` in place and return its ``tau_total``
    [N m] (gravity included), as every :class:`~qpwipe.control.protocol.TorqueController`
    does. Once :attr:`fault_reason` is set the behaviour only holds (``step`` returns the safe
    hold torque); once :attr:`done` is True it keeps holding its final pose. A loop stops on
    either (``should_stop=lambda: b.done or b.fault_reason is not None``).

    Attributes:
        command: The torque command of the last cycle (hand it to ``Backend.write``).
        events: ``(t [s], text)`` of what happened, in order (phase changes, contact, faults).
    """

    command: TorqueCommand
    events: list[tuple[float, str]]

    @property
    def done(self) -> bool:
        """True once the task has completed (it holds from then on)."""
        ...

    @property
    def fault_reason(self) -> str | None:
        """Why the task stopped short (None while it has not); set once, never cleared."""
        ...

    @property
    def phase(self) -> enum.IntEnum:
        """The current phase: its ``name`` for messages, its value for an int8 log column."""
        ...

    def step(self, state: RobotState) -> NDArray[np.float64]:
        """Advance the task to ``state`` (time ``state.t`` [s]) and compute this cycle's
        torque [N m]."""
        ...

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        """The safe hold torque [N m] (every joint braked to rest, then gravity, within the
        rate limits)."""
        ...

    def warm_up(self, state: RobotState, steps: int = 3) -> None:
        """Pay the first cycle's one-off costs on ``state`` before the first tick, changing
        nothing the task does."""
        ...


@runtime_checkable
class Guard(Protocol):
    """One condition checked on every cycle before the behaviour moves: ``check`` returns why
    the task must stop (the fault reason) or None. Checks allocate nothing and cost a few µs
    at most: they run at 1 kHz."""

    def check(self, state: RobotState) -> str | None:
        """The fault reason for ``state``, or None when the state is fine."""
        ...
