"""The RobotState the stub reports each tick, filled from the arm, the motion and the settings
and packed into one preallocated datagram buffer.

``q``, ``dq``, ``tau_J`` (the applied torque: ``g(q)`` at rest) come from the plant; ``tau_J_d``
is the commanded torque above gravity (zero while idle); ``O_T_EE``, ``elbow`` from the stub's
own kinematics. ``O_F_ext_hat_K`` / ``K_F_ext_hat_K`` come from the plant's ``f_ext`` (Franka's
sign: the wrench the robot applies to the environment) shifted to K; ``tau_ext_hat_filtered`` is
``J^T O_F_ext_hat_K`` at the tool. All three are zero when the stub's force reading is off
(``StubConfig.force_reading``). ``m_ee``/``F_x_Cee``/``I_ee`` carry the mass of everything
beyond the flange, so libfranka's own model (URDF + end effector) has the stub's gravity; the
load set by SetLoad is reported back. Idle states report ``kIdle`` and joint impedance, never
``kExternalController`` (libfranka requires it).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from qpwipe.backends.franka.protocol.enums import ControllerMode, MotionGeneratorMode
from qpwipe.backends.franka.protocol.robot_state import ROBOT_STATE_SIZE, RobotStateMessage
from qpwipe.backends.franka.stub.arm import Arm
from qpwipe.backends.franka.stub.description import EndEffectorInertia
from qpwipe.backends.franka.stub.motion import TorqueMotion
from qpwipe.backends.franka.stub.settings import RobotSettings
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState

GRAVITY_BASE = (0.0, 0.0, -9.81)
"""Gravity in the base frame O [m/s^2] (``O_ddP_O``)."""


class RobotStateEncoder:
    """Fills a :class:`~qpwipe.backends.franka.protocol.robot_state.RobotStateMessage` and packs
    it into :attr:`buffer` (allocated once). The kinematic fields are recomputed only when the
    arm moved or a frame changed.

    Args:
        model: The stub's robot model (flange and tool frames).
        ee: Mass properties beyond the flange, reported in every state.
        force_reading: Report the plant's contact wrench (False: zeros, a broken estimate).

    Attributes:
        message: The state being reported.
        buffer: Its 1377 wire bytes, rewritten by :meth:`encode`.
    """

    def __init__(self, model: RobotModel, ee: EndEffectorInertia,
                 force_reading: bool = True) -> None:
        self._force_reading = bool(force_reading)
        self._model = model.model
        self._data = self._model.createData()
        self._flange = model.flange_frame_id
        self._tool = model.tool_frame_id
        self._tau_J_prev = np.zeros(7)
        # The arm and settings revisions the kinematic fields and the frames were written at.
        self._kinematics_arm = self._kinematics_settings = self._frames_settings = -1
        self.message = RobotStateMessage()
        self.buffer = bytearray(ROBOT_STATE_SIZE)
        msg = self.message
        msg.m_ee[0] = ee.mass
        msg.F_x_Cee[:] = ee.com
        msg.I_ee[:] = ee.inertia.ravel(order="F")
        msg.O_ddP_O[:] = GRAVITY_BASE

    def reset(self, arm: Arm) -> None:
        """Start from the arm as attached (``dtau_J`` of the first state is zero)."""
        np.copyto(self._tau_J_prev, arm.tau_total)

    def encode(
        self, message_id: int, arm: Arm, motion: TorqueMotion, settings: RobotSettings
    ) -> bytearray:
        """Fill state ``message_id`` and pack it into :attr:`buffer` (returned)."""
        msg = self.message
        state = arm.state
        msg.message_id = message_id
        if self._frames_settings != settings.revision:
            self._write_frames(settings)
        if (
            self._kinematics_arm != arm.revision
            or self._kinematics_settings != settings.revision
        ):
            self._fill_kinematics(state, settings)
            self._kinematics_arm = arm.revision
            self._kinematics_settings = settings.revision
        msg.dq[:] = state.dq
        msg.dq_d[:] = state.dq
        msg.dtheta[:] = state.dq
        np.subtract(arm.tau_total, self._tau_J_prev, out=msg.dtau_J)
        msg.dtau_J *= 1e3
        msg.tau_J[:] = arm.tau_total
        self._tau_J_prev[:] = arm.tau_total
        msg.tau_J_d[:] = motion.tau_d
        if motion.moving:
            msg.motion_generator_mode = MotionGeneratorMode.NONE
            msg.controller_mode = ControllerMode.EXTERNAL_CONTROLLER
            msg.control_command_success_rate = motion.success_rate
        else:
            msg.motion_generator_mode = MotionGeneratorMode.IDLE
            msg.controller_mode = ControllerMode.JOINT_IMPEDANCE
            msg.control_command_success_rate = 0.0
        msg.robot_mode = motion.mode
        msg.errors = motion.errors
        msg.reflex_reason = motion.reflex_reason
        msg.pack_into(self.buffer)
        return self.buffer

    def _write_frames(self, settings: RobotSettings) -> None:
        msg = self.message
        msg.F_T_NE[:] = settings.F_T_NE.ravel(order="F")
        msg.NE_T_EE[:] = settings.NE_T_EE.ravel(order="F")
        msg.F_T_EE[:] = settings.F_T_EE.ravel(order="F")
        msg.EE_T_K[:] = settings.EE_T_K.ravel(order="F")
        msg.m_load[0] = settings.m_load
        msg.F_x_Cload[:] = settings.F_x_Cload
        msg.I_load[:] = settings.I_load
        self._frames_settings = settings.revision

    def _fill_kinematics(self, state: RobotState, settings: RobotSettings) -> None:
        msg = self.message
        q = state.q
        msg.q[:] = q
        msg.q_d[:] = q
        msg.theta[:] = q
        model, data = self._model, self._data
        pin.forwardKinematics(model, data, q)
        O_T_F = pin.updateFramePlacement(model, data, self._flange).homogeneous
        O_T_EE = O_T_F @ settings.F_T_EE
        O_T_K = O_T_EE @ settings.EE_T_K
        column_major = O_T_EE.T.ravel()
        msg.O_T_EE[:] = column_major
        msg.O_T_EE_d[:] = column_major
        msg.O_T_EE_c[:] = column_major
        msg.elbow[:] = (q[2], -1.0 if q[3] < 0 else 1.0)
        msg.elbow_d[:] = msg.elbow
        msg.elbow_c[:] = msg.elbow
        f_ext = state.f_ext
        if self._force_reading and np.any(f_ext != 0.0):
            tool = O_T_F @ settings.F_T_NE
            force = f_ext[:3]
            moment = f_ext[3:] + np.cross(tool[:3, 3] - O_T_K[:3, 3], force)
            msg.O_F_ext_hat_K[:3] = force
            msg.O_F_ext_hat_K[3:] = moment
            rotation_t = O_T_K[:3, :3].T
            msg.K_F_ext_hat_K[:3] = rotation_t @ force
            msg.K_F_ext_hat_K[3:] = rotation_t @ moment
            jacobian = pin.computeFrameJacobian(model, data, q, self._tool, pin.LOCAL_WORLD_ALIGNED)
            msg.tau_ext_hat_filtered[:] = jacobian.T @ f_ext
        else:
            msg.O_F_ext_hat_K[:] = 0.0
            msg.K_F_ext_hat_K[:] = 0.0
            msg.tau_ext_hat_filtered[:] = 0.0


__all__ = ["GRAVITY_BASE", "RobotStateEncoder"]
