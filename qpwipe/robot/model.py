"""The robot model: Pinocchio dynamics with the fingers locked and a wiping pad as tool.

The robot is a Franka arm with the Franka hand, described by :mod:`qpwipe.robot.description`
(``"panda"``, the Franka Emika Robot, or ``"fr3"``, the Franka Research 3: one kinematic chain,
their own inertials and limits). The two finger joints are locked, so the model has the arm's 7
revolute joints. A wiping pad (a felt disc) is mounted on the hand; the *tool frame* sits at the
centre of the pad's contact face with the orientation of the flange frame (``panda_link8``): its
z axis points out of the flange, into the board while wiping.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._validation import finite_vector, nonnegative_float, positive_float
from qpwipe.errors import QpwipeValueError, RobotModelError
from qpwipe.robot.description import (
    ARM_JOINT_NAMES,
    DEFAULT_ROBOT,
    Q_HOME_PANDA,
    RobotDescription,
    find_panda_description,
    robot_description,
)
from qpwipe.robot.limits import JointLimits

__all__ = [
    "ARM_JOINT_NAMES",
    "FINGER_JOINT_NAMES",
    "FINGER_POSITION_M",
    "FLANGE_FRAME",
    "Q_HOME",
    "TOOL_FRAME",
    "PadGeometry",
    "RobotModel",
    "find_panda_description",
]

FINGER_JOINT_NAMES = ("panda_finger_joint1", "panda_finger_joint2")
FLANGE_FRAME = "panda_link8"
TOOL_FRAME = "wiping_pad"
FINGER_POSITION_M = 0.0
"""Position [m] at which both finger joints are locked (closed on the pad's holder)."""

Q_HOME = Q_HOME_PANDA
"""The Panda's home [rad] (Franka's usual ready configuration: the flange points straight
down); a model's own home is ``RobotModel.q_home``."""


@dataclass(frozen=True, slots=True)
class PadGeometry:
    """The wiping pad: a felt disc mounted on the hand, coaxial with the flange.

    Attributes:
        radius_m: Radius of the contact face [m].
        thickness_m: Thickness of the pad along the flange z axis [m].
        mass_kg: Mass of the pad [kg] (added to link 7 in both the controller and the sim).
        offset_m: Distance from the flange origin (``panda_link8``) to the centre of the contact
            face, along the flange z axis [m]. The default puts the face 2 cm beyond the
            fingertips of the Franka hand (its TCP is 0.1034 m from the flange).
    """

    radius_m: float = 0.025
    thickness_m: float = 0.02
    mass_kg: float = 0.05
    offset_m: float = 0.1234

    def __post_init__(self) -> None:
        positive_float("PadGeometry.radius_m", self.radius_m)
        positive_float("PadGeometry.thickness_m", self.thickness_m)
        nonnegative_float("PadGeometry.mass_kg", self.mass_kg)
        positive_float("PadGeometry.offset_m", self.offset_m)
        if self.thickness_m > self.offset_m:
            raise QpwipeValueError(
                f"PadGeometry.thickness_m ({self.thickness_m}) must not exceed offset_m "
                f"({self.offset_m}): the pad would reach behind the flange"
            )

    @property
    def center_offset_m(self) -> float:
        """Distance from the flange origin to the pad's centre of mass along flange z [m]."""
        return self.offset_m - 0.5 * self.thickness_m

    def inertia_about_center(self) -> NDArray[np.float64]:
        """Rotational inertia [kg m^2] of the solid disc about its centre, flange axes."""
        m, r, h = self.mass_kg, self.radius_m, self.thickness_m
        i_xy = m * (3.0 * r * r + h * h) / 12.0
        return np.diag([i_xy, i_xy, 0.5 * m * r * r])


class RobotModel:
    """Pinocchio model of a Franka arm with locked fingers and the wiping pad's tool frame.

    Args:
        pad: The pad's geometry; the tool frame is at the centre of its contact face.
        limits: Joint limits the controller enforces (default: the robot's, ``description.limits``).
        urdf_path: Another source URDF with the Panda's link and joint names (defaults to
            example-robot-data's ``panda.urdf``); not allowed with a ``RobotDescription``.
        robot: ``"fr3"`` (the default, :data:`~qpwipe.robot.description.DEFAULT_ROBOT`),
            ``"panda"`` or a :class:`~qpwipe.robot.description.RobotDescription`.
        armature: Rotor inertia per joint [kg m^2] added to the diagonal of ``M(q)``
            (Pinocchio's ``model.armature``); none by default: on a real arm Franka's joint
            torque loop hides most of it (see
            :data:`qpwipe.backends.mujoco.config.DEFAULT_JOINT_ARMATURE`). A plant that
            simulates it in full, such as franky-sim's FR3, is only modelled with it.

    Attributes:
        description: The :class:`~qpwipe.robot.description.RobotDescription` loaded.
        model: The reduced 7-DoF ``pinocchio.Model`` (pad inertia included in link 7).
        data: A ``pinocchio.Data`` for ``model``.
        tool_frame_id: Index of the tool frame in ``model.frames``.
        flange_frame_id: Index of ``panda_link8``.
        limits: The :class:`JointLimits` in force.
        urdf_limits: ``(q_min, q_max, dq_max, tau_max)`` as the loaded URDF's ``<limit>`` tags
            give them [rad, rad/s, N m].
        urdf_path: The source file the URDF text is generated from; for the FR3 it is the
            Panda's file, so read the robot's own URDF from :meth:`urdf_text`.
        q_home: Home configuration [rad].
    """

    def __init__(
        self,
        pad: PadGeometry | None = None,
        limits: JointLimits | None = None,
        urdf_path: str | Path | None = None,
        *,
        robot: str | RobotDescription = DEFAULT_ROBOT,
        armature: NDArray[np.float64] | tuple[float, ...] | None = None,
    ) -> None:
        self.pad = pad if pad is not None else PadGeometry()
        if isinstance(robot, RobotDescription):
            if urdf_path is not None:
                raise QpwipeValueError(
                    "RobotModel: give either a RobotDescription or urdf_path, not both"
                )
            self.description = robot
        else:
            self.description = robot_description(robot, urdf_path)
        self.name: str = self.description.name
        self.limits = limits if limits is not None else self.description.limits
        self.urdf_path = self.description.source_urdf_path
        urdf = self.description.urdf_text()
        try:
            full = pin.buildModelFromXML(urdf)
        except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError
            raise RobotModelError(
                f"cannot load the {self.name} URDF from {self.urdf_path}: {exc}"
            ) from exc
        missing = [n for n in (*ARM_JOINT_NAMES, *FINGER_JOINT_NAMES) if not full.existJointName(n)]
        if missing:
            raise RobotModelError(f"{self.urdf_path} has no joints named {missing}")
        q_lock = pin.neutral(full)
        for name in FINGER_JOINT_NAMES:
            q_lock[full.idx_qs[full.getJointId(name)]] = FINGER_POSITION_M
        lock_ids = [full.getJointId(n) for n in FINGER_JOINT_NAMES]
        self.model = pin.buildReducedModel(full, lock_ids, q_lock)
        self.urdf_limits = (
            self.model.lowerPositionLimit.copy(),
            self.model.upperPositionLimit.copy(),
            self.model.velocityLimit.copy(),
            self.model.effortLimit.copy(),
        )
        self._add_pad()
        if armature is not None:
            rotor = finite_vector("RobotModel.armature", armature, int(self.model.nv))
            if np.any(rotor < 0.0):
                raise QpwipeValueError(f"RobotModel.armature must be >= 0, got {rotor.tolist()}")
            self.model.armature[:] = rotor
        self.data = self.model.createData()
        self.q_home = self.description.q_home.copy()

    def urdf_text(self) -> str:
        """The robot's URDF as Pinocchio loaded it (before the fingers are locked and the pad
        added); see :meth:`RobotDescription.urdf_text`."""
        return self.description.urdf_text()

    def _add_pad(self) -> None:
        model = self.model
        flange_id = model.getFrameId(FLANGE_FRAME)
        flange = model.frames[flange_id]
        joint7 = flange.parentJoint
        center = flange.placement * pin.SE3(np.eye(3), np.array([0, 0, self.pad.center_offset_m]))
        if self.pad.mass_kg > 0.0:
            rotation = center.rotation
            inertia = pin.Inertia(
                self.pad.mass_kg,
                center.translation,
                rotation @ self.pad.inertia_about_center() @ rotation.T,
            )
            model.inertias[joint7] = model.inertias[joint7] + inertia
        tool_placement = flange.placement * pin.SE3(np.eye(3), np.array([0, 0, self.pad.offset_m]))
        frame = pin.Frame(TOOL_FRAME, joint7, flange_id, tool_placement, pin.FrameType.OP_FRAME)
        self.tool_frame_id = model.addFrame(frame)
        self.flange_frame_id = flange_id

    @property
    def nv(self) -> int:
        """Number of joints (7)."""
        return int(self.model.nv)

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the 7 arm joints in model order."""
        return tuple(self.model.names[1:])

    def tool_pose(self, q: NDArray[np.float64]) -> pin.SE3:
        """Pose of the tool frame in the base frame at configuration ``q`` [rad] (uses ``data``)."""
        q = finite_vector("q", q, self.nv)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.tool_frame_id].copy()

    def gravity(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Gravity torque g(q) [N m] at configuration ``q`` [rad]."""
        q = finite_vector("q", q, self.nv)
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, q))

    def mass_matrix(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Joint-space mass matrix M(q) [kg m^2], symmetric."""
        q = finite_vector("q", q, self.nv)
        upper = pin.crba(self.model, self.data, q)
        return np.triu(upper) + np.triu(upper, 1).T

    def inverse_kinematics(
        self,
        position: NDArray[np.float64],
        rotation: NDArray[np.float64],
        q_start: NDArray[np.float64] | None = None,
        tolerance: float = 1e-10,
        max_iterations: int = 500,
        within_limits: bool = True,
    ) -> NDArray[np.float64]:
        """Configuration [rad] that puts the tool frame at ``position`` [m] with ``rotation``.

        Damped least squares from ``q_start`` (home by default), kept inside the joint limits
        (``within_limits=False``: not, to see which joint a pose would take past its limit).
        Used to set up scenes, checks and tests, not on the 1 kHz path.

        Raises:
            QpwipeValueError: the pose is not reached within ``max_iterations``.
        """
        target = pin.SE3(np.asarray(rotation, dtype=float), np.asarray(position, dtype=float))
        q = self.q_home.copy() if q_start is None else finite_vector("q_start", q_start, self.nv)
        err = np.zeros(6)
        for _ in range(max_iterations):
            pin.framesForwardKinematics(self.model, self.data, q)
            current = self.data.oMf[self.tool_frame_id]
            err = pin.log6(current.actInv(target)).vector
            if float(np.linalg.norm(err)) < tolerance:
                return q
            J = pin.computeFrameJacobian(self.model, self.data, q, self.tool_frame_id, pin.LOCAL)
            step = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), err)
            q = q + step
            if within_limits:
                np.clip(q, self.limits.q_min + 1e-3, self.limits.q_max - 1e-3, out=q)
        raise QpwipeValueError(
            f"inverse_kinematics: pose not reached (residual {np.linalg.norm(err):.3g}) for "
            f"position {np.asarray(position).tolist()}"
        )
