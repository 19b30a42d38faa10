"""The QP's tasks, one a module (see :mod:`qpwipe.tasks.task` for the common base)."""

from qpwipe.tasks.force import NormalForceTask
from qpwipe.tasks.posture import PostureTask
from qpwipe.tasks.regularization import RegularizationTask
from qpwipe.tasks.task import FORCE_INDEX, N_DDQ, N_VARIABLES, Objective, Task
from qpwipe.tasks.tracking import CartesianTrackingTask

__all__ = [
    "FORCE_INDEX",
    "N_DDQ",
    "N_VARIABLES",
    "CartesianTrackingTask",
    "NormalForceTask",
    "Objective",
    "PostureTask",
    "RegularizationTask",
    "Task",
]
