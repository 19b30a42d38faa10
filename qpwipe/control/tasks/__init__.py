"""The QP's tasks, one a module (see :mod:`qpwipe.control.tasks.task` for the common base and
how a task of your own plugs in)."""

from qpwipe.control.tasks.force import NormalForceTask
from qpwipe.control.tasks.posture import PostureTask
from qpwipe.control.tasks.regularization import RegularizationTask
from qpwipe.control.tasks.task import (
    FORCE_INDEX,
    N_DDQ,
    N_VARIABLES,
    ROWS_SIGNATURE,
    TASK_FIELDS,
    Objective,
    Task,
)
from qpwipe.control.tasks.tracking import CartesianTrackingTask

__all__ = [
    "FORCE_INDEX",
    "N_DDQ",
    "N_VARIABLES",
    "ROWS_SIGNATURE",
    "TASK_FIELDS",
    "CartesianTrackingTask",
    "NormalForceTask",
    "Objective",
    "PostureTask",
    "RegularizationTask",
    "Task",
]
