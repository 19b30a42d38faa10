"""The model terms one control cycle needs, computed once per cycle into preallocated arrays."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe import _kernels
from qpwipe.errors import QpwipeValueError
from qpwipe.model import RobotModel


class DynamicsTerms:
    """Rigid-body terms of the arm at ``(q, dq)``, all in the base frame.

    Attributes (overwritten by :meth:`update`):
        M: Joint-space mass matrix [kg m^2] (7, 7), symmetric.
        h: Nonlinear effects C(q, dq) dq + g(q) [N m] (7,).
        g: Gravity torque g(q) [N m] (7,).
        J: Tool-frame Jacobian (6, 7), rows [linear; angular], base-frame axes, linear part for
            the tool origin (Pinocchio's LOCAL_WORLD_ALIGNED).
        drift: dJ/dt dq (6,): the tool's classical acceleration at zero joint acceleration
            [m/s^2; rad/s^2], base frame.
        position: Tool origin in the base frame [m] (3,).
        rotation: Tool orientation, base frame (3, 3).
        twist: Tool velocity [m/s; rad/s] (6,), base frame.

    Constant attributes: ``frame_rotation`` (3, 3) and ``frame_translation`` [m] (3,), the
    tool frame's placement in its parent joint's frame.
    """

    M: NDArray[np.float64]
    h: NDArray[np.float64]
    g: NDArray[np.float64]
    J: NDArray[np.float64]
    drift: NDArray[np.float64]
    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    twist: NDArray[np.float64]
    frame_rotation: NDArray[np.float64]
    frame_translation: NDArray[np.float64]

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        """Pinocchio's model these terms are computed with."""
        self.data = robot.model.createData()
        """Pinocchio's data: :meth:`update` runs ``computeAllTerms`` on it."""
        self._tool = robot.tool_frame_id
        if robot.nv != _kernels.N:
            raise QpwipeValueError(
                f"DynamicsTerms needs a {_kernels.N}-DoF arm, got nv={robot.nv}"
            )
        # All the arrays are views of one buffer (the compiled functions take the buffer); the
        # last two, the tool frame's placement in its parent joint, are constant.
        self.buffer = np.zeros(_kernels.TERMS.size)
        for name, view in _kernels.TERMS.views(self.buffer).items():
            setattr(self, name, view)
        self.rotation[:] = np.eye(3)
        frame = robot.model.frames[self._tool]
        self.frame_rotation[:] = frame.placement.rotation
        self.frame_translation[:] = frame.placement.translation
        # Views of Pinocchio's own arrays (they keep their memory for the data's lifetime), so
        # that one compiled call computes the tool terms from them each cycle.
        data = self.data
        joint = frame.parentJoint
        self.pinocchio_views: tuple[NDArray[np.float64], ...] = (
            data.M, data.nle, data.g, data.J, data.oMi[joint].rotation,
            data.oMi[joint].translation, data.v[joint].vector, data.a[joint].vector,
        )
        """Pinocchio's arrays the tool terms are computed from: M (upper triangle), nle, g,
        the joint Jacobians (WORLD), the tool's parent joint's rotation and translation in
        the base frame, and its local spatial velocity and acceleration
        (see :func:`qpwipe._kernels.frame_terms`)."""
        if any(view.flags.owndata for view in self.pinocchio_views):
            raise RuntimeError(  # pragma: no cover - a Pinocchio binding that copies
                "this Pinocchio build returns copies of its data arrays (data.M, data.oMi[i], "
                "data.v[i]...); qpwipe needs the views that Pinocchio >= 3 returns"
            )

    def update(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> None:
        """Recompute every term at joint positions ``q`` [rad] and velocities ``dq`` [rad/s]."""
        # One pass: M (upper triangle), nle, g, joint Jacobians, kinematics at (q, dq) with zero
        # acceleration (so the tool's acceleration is the drift dJ dq); then the tool terms.
        pin.computeAllTerms(self.model, self.data, q, dq)
        _kernels.frame_terms(*self.pinocchio_views, dq, self.buffer)
