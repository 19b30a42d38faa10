"""A wrench pushed on the tool from outside the scene (a test's or a study's disturbance).

MuJoCo applies ``MjData.xfrc_applied`` at a body's centre of mass; :class:`ToolPush` keeps a
wrench given at the tool point and re-expresses it about the pad body's centre of mass each
time it is applied, since that point moves relative to the tool point's frame as the arm turns.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


class ToolPush:
    """The environment's wrench on the robot at the tool point, base frame.

    Args:
        tool_pos: View of the tool site's position [m] (MuJoCo's ``site_xpos`` row).
        body_com: View of the pad body's centre of mass [m] (``xipos`` row).
        xfrc: View of the pad body's applied wrench (``xfrc_applied`` row), written here.
    """

    def __init__(self, tool_pos: NDArray[np.float64], body_com: NDArray[np.float64],
                 xfrc: NDArray[np.float64]) -> None:
        self._tool_pos = tool_pos
        self._body_com = body_com
        self._xfrc = xfrc
        self.force = np.zeros(3)
        """The force [N] at the tool point, base frame."""
        self.torque = np.zeros(3)
        """The torque [N m], base frame."""
        self.active = False
        """Whether a non-zero wrench is set."""

    def set(self, force: NDArray[np.float64], torque: NDArray[np.float64]) -> None:
        """Set the wrench (checked, finite (3,) arrays) and apply it now; zeros remove it."""
        self.force[:] = force
        self.torque[:] = torque
        self.active = bool(np.any(self.force) or np.any(self.torque))
        if self.active:
            self.apply()
        else:
            self._xfrc[:] = 0.0

    def clear(self) -> None:
        """Remove the wrench (the caller clears ``xfrc_applied`` with the data's reset)."""
        self.force[:] = 0.0
        self.torque[:] = 0.0
        self.active = False

    def apply(self) -> None:
        """Write the wrench about the body's centre of mass into ``xfrc_applied``."""
        f, m, x = self.force, self.torque, self._xfrc
        r = self._tool_pos - self._body_com
        x[:3] = f
        x[3] = m[0] + r[1] * f[2] - r[2] * f[1]
        x[4] = m[1] + r[2] * f[0] - r[0] * f[2]
        x[5] = m[2] + r[0] * f[1] - r[1] * f[0]


__all__ = ["ToolPush"]
