"""qpwipe's exception tree.

Every error a user can trigger with bad input derives from :class:`QpwipeError`; the ones about
argument values also derive from :class:`ValueError` so that generic handlers still catch them.
"""

from __future__ import annotations


class QpwipeError(Exception):
    """Base class of every error raised by qpwipe."""


class QpwipeValueError(QpwipeError, ValueError):
    """An argument has a wrong value, shape or type; the message names it and the rule."""


class InvalidStateError(QpwipeValueError):
    """A :class:`~qpwipe.robot.state.RobotState` field is non-finite, misshapen or out of limits.

    Attributes:
        field: Name of the offending field (for example ``"q"``).
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"RobotState.{field}: {message}")
        self.field = field


class RobotModelError(QpwipeError):
    """The robot description could not be found or loaded."""


class TaskNotFound(QpwipeValueError):
    """A task name is unknown; the message lists the valid names."""


class BackendError(QpwipeError):
    """A backend failed to read the robot state or to deliver a torque command."""


class CommunicationError(BackendError):
    """The robot stopped the motion because commands did not arrive in time."""


class TorqueLimitError(BackendError, QpwipeValueError):
    """A backend refused a torque command beyond the robot's limits (nothing of it applied);
    the message names the joint, the torque and the limit."""


class OutputError(QpwipeValueError):
    """The output folder cannot be created or written; the message names the path and why."""


class ConfigError(QpwipeValueError):
    """A scenario configuration value is invalid; the message names the key.

    Args:
        message: The whole message (for several problems, one line per key).
        problems: Each problem as one line that starts with the key it is about
            (``"task.radius_m: ..."``); empty when the error is about one thing only.

    Attributes:
        problems: See ``problems``.
    """

    def __init__(self, message: str, problems: list[str] | tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.problems: tuple[str, ...] = tuple(problems)
