"""Guards: conditions a behaviour checks on every cycle before it moves, each a
:class:`~qpwipe.behaviours.base.Guard` whose ``check(state)`` returns a fault reason or None.

* :class:`LimitGuard`: a joint beyond its position or velocity limit.
"""

from __future__ import annotations

import numpy as np

from qpwipe.robot.limits import JointLimits
from qpwipe.robot.state import RobotState
from qpwipe.robot.state_check import LIMIT_POSITION, LIMIT_VELOCITY, limit_breach

__all__ = ["LimitGuard"]


class LimitGuard:
    """A joint beyond its position or velocity limit (``limits``) is a fault.

    A state the compiled check cannot read (wrong dtype or shape) passes here: the
    controller's state check rejects it, naming the field.
    """

    def __init__(self, limits: JointLimits) -> None:
        self.limits = limits

    def check(self, state: RobotState) -> str | None:
        lim = self.limits
        try:
            code = limit_breach(state.q, state.dq, lim.q_min, lim.q_max, lim.dq_max)
        except TypeError:
            return None
        if code == LIMIT_POSITION:
            j = int(np.argmax(np.maximum(state.q - lim.q_max, lim.q_min - state.q)))
            return f"limit breach: joint {j + 1} position {state.q[j]:.4f} rad beyond its limit"
        if code == LIMIT_VELOCITY:
            j = int(np.argmax(np.abs(state.dq) - lim.dq_max))
            return (f"limit breach: joint {j + 1} velocity {state.dq[j]:.4f} rad/s beyond its "
                    "limit")
        return None
