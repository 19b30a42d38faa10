"""The QP's hard limits: joint position and velocity (bounds on ``ddq``), the torque box and rate
(bounds on the torque rows), and limits of your own (:class:`Limit`)."""

from qpwipe.control.limits.joints import JointAccelerationBounds
from qpwipe.control.limits.limit import LIMIT_ROWS_SIGNATURE, Inequalities, Limit
from qpwipe.control.limits.torque import TorqueBounds

__all__ = [
    "LIMIT_ROWS_SIGNATURE",
    "Inequalities",
    "JointAccelerationBounds",
    "Limit",
    "TorqueBounds",
]
