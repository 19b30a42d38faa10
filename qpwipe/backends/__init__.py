"""Backends carry qpwipe's torques to a simulator or a robot (see :mod:`qpwipe.backends.base`)."""

from qpwipe.backends.base import Backend, TorqueConvention, select_torque

__all__ = ["Backend", "TorqueConvention", "select_torque"]
