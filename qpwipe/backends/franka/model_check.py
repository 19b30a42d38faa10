"""Is the robot on the other end the one qpwipe was told? Checks made before anything moves.

A Franka robot serves its own dynamics model (libfranka's ``Robot.load_model()``, built from the
URDF the robot serves and the end effector it reports in every state). :func:`check_robot_model`
compares that model's mass matrix and gravity at the robot's current configuration with those of
each robot qpwipe knows (:data:`~qpwipe.robot.description.ROBOT_NAMES`), each given the same end
effector the robot reports (``m_total``, ``F_x_Ctotal``, ``I_total``, mounted on the flange) and
the same gravity vector (``O_ddP_O``), so that only the arms are compared: the hand, a tool or a
load set with ``SetLoad`` count the same on both sides. The mass matrix tells the FR3 from the
Panda at any configuration (joint 7's inertia alone differs 3.5 times, the whole matrix by 3-6 %);
gravity is compared too where the robot reports one.

:func:`check_inside_limits` refuses a configuration outside the chosen model's joint position
limits (the FR3's joint 6 range starts at 0.5445 rad, the Panda's at -0.0175 rad).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe.backends.franka.stub.description import end_effector_inertia, franka_urdf
from qpwipe.errors import BackendError
from qpwipe.robot.description import ROBOT_NAMES
from qpwipe.robot.limits import JointLimits
from qpwipe.robot.model import RobotModel

MASS_TOLERANCE: Final = 0.02
"""Largest relative difference ``||M_robot - M_model||_F / ||M_robot||_F`` accepted between the
robot's mass matrix and the told model's (the FR3 and the Panda differ by 3-6 % typically, at
least 1 % anywhere in their common range; a told model that is not the closest is refused
whatever the tolerance)."""

GRAVITY_TOLERANCE_NM: Final = 0.5
"""Largest difference [N m] accepted on any joint between the robot's gravity torque and the told
model's (the FR3 and the Panda differ by up to 1.4 N m)."""


@dataclass(frozen=True, slots=True)
class ModelDifference:
    """How far one known robot's arm is from what the robot reports, at one configuration.

    Attributes:
        robot: The known robot's name (``"fr3"``, ``"panda"``).
        mass_error: ``||M_robot - M||_F / ||M_robot||_F`` [-].
        gravity_error_nm: ``max_j |g_robot - g|_j`` [N m].
    """

    robot: str
    mass_error: float
    gravity_error_nm: float

    @property
    def score(self) -> float:
        """Both differences against their tolerances (the larger; below 1 means accepted)."""
        return max(self.mass_error / MASS_TOLERANCE, self.gravity_error_nm / GRAVITY_TOLERANCE_NM)


@dataclass(frozen=True, slots=True)
class ModelCheck:
    """The outcome of :func:`check_robot_model`.

    Attributes:
        told: The robot qpwipe was told (the controller model's name).
        q: The configuration compared at [rad].
        differences: One :class:`ModelDifference` per known robot, closest first.
        end_effector_mass_kg: ``m_total`` the robot reports (hand, tool and load) [kg].
        model_end_effector_mass_kg: What the controller's model carries beyond the flange [kg].
    """

    told: str
    q: NDArray[np.float64]
    differences: tuple[ModelDifference, ...]
    end_effector_mass_kg: float
    model_end_effector_mass_kg: float

    @property
    def closest(self) -> ModelDifference:
        """The known robot closest to what the robot reports."""
        return self.differences[0]

    @property
    def matches(self) -> bool:
        """True when the told robot is the closest and within both tolerances."""
        return self.closest.robot == self.told and self.closest.score <= 1.0

    def describe(self) -> str:
        """One line per known robot: its differences."""
        return "; ".join(
            f"{d.robot}: mass matrix {100 * d.mass_error:.2f} %, gravity "
            f"{d.gravity_error_nm:.3f} N m" for d in self.differences
        )


def _flange_inertia(m: float, com: Any, inertia: Any) -> pin.Inertia:
    """``pin.Inertia`` of a reported end effector: mass [kg], centre of mass in the flange frame
    [m], inertia about it (Franka's column-major 3x3) [kg m^2]."""
    rotational = np.array(inertia, dtype=float).reshape(3, 3, order="F")
    return pin.Inertia(float(m), np.array(com, dtype=float), 0.5 * (rotational + rotational.T))


def arm_dynamics(
    model: RobotModel,
    q: NDArray[np.float64],
    end_effector: pin.Inertia,
    gravity_m_s2: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(M(q), g(q))`` [kg m^2, N m] of ``model``'s bare arm (links 0-7, as the robot serves it,
    :func:`~qpwipe.backends.franka.stub.description.franka_urdf`) carrying ``end_effector`` on the
    flange, under ``gravity_m_s2`` (base frame)."""
    arm = pin.buildModelFromXML(franka_urdf(model))
    joint7 = arm.getJointId("joint7")
    flange = arm.frames[arm.getFrameId("link8")].placement
    arm.inertias[joint7] = arm.inertias[joint7] + flange.act(end_effector)
    arm.gravity.linear = np.asarray(gravity_m_s2, dtype=float)
    data = arm.createData()
    M = pin.crba(arm, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    g = np.array(pin.computeGeneralizedGravity(arm, data, q))
    return M, g


def check_robot_model(
    told: RobotModel, franka_state: Any, franka_model: Any
) -> ModelCheck:
    """Compare the robot's own model with every known robot at the reported configuration.

    Args:
        told: The controller's model (its ``name`` is the robot qpwipe was told).
        franka_state: A ``pylibfranka.RobotState`` (``q``, ``m_total``, ``F_x_Ctotal``,
            ``I_total``, ``O_ddP_O``).
        franka_model: ``pylibfranka.Robot.load_model()``'s model (``mass(state)``,
            ``gravity(state)``).
    """
    q = np.array(franka_state.q, dtype=float)
    M_robot = np.array(franka_model.mass(franka_state), dtype=float).reshape(7, 7)
    g_robot = np.array(franka_model.gravity(franka_state), dtype=float)
    end_effector = _flange_inertia(
        franka_state.m_total, franka_state.F_x_Ctotal, franka_state.I_total
    )
    gravity = np.array(franka_state.O_ddP_O, dtype=float)
    differences = []
    for name in ROBOT_NAMES:
        candidate = told if name == told.name else RobotModel(robot=name, pad=told.pad)
        M, g = arm_dynamics(candidate, q, end_effector, gravity)
        scale = max(float(np.linalg.norm(M_robot)), 1e-12)
        mass_error = float(np.linalg.norm(M_robot - M)) / scale
        differences.append(ModelDifference(name, mass_error, float(np.abs(g_robot - g).max())))
    differences.sort(key=lambda d: d.score)
    return ModelCheck(
        told=told.name,
        q=q,
        differences=tuple(differences),
        end_effector_mass_kg=float(franka_state.m_total),
        model_end_effector_mass_kg=end_effector_inertia(told).mass,
    )


def require_robot_model(check: ModelCheck, robot_ip: str) -> None:
    """Raise :class:`~qpwipe.errors.BackendError` unless ``check`` matches, naming the robot the
    robot looks like."""
    if check.matches:
        return
    closest = check.closest
    if closest.robot != check.told:
        raise BackendError(
            f"Franka robot {robot_ip}: told it is a {check.told!r} but its own model is that of "
            f"a {closest.robot!r} ({check.describe()}; at q = {check.q.round(4).tolist()} rad); "
            f"choose the robot with --robot {closest.robot} (scenario [robot] model)"
        )
    raise BackendError(
        f"Franka robot {robot_ip}: its own model matches no robot qpwipe knows within "
        f"{100 * MASS_TOLERANCE:g} % of the mass matrix and {GRAVITY_TOLERANCE_NM} N m of gravity "
        f"({check.describe()}; at q = {check.q.round(4).tolist()} rad): another hardware "
        "revision? qpwipe's model would be wrong for it"
    )


def check_inside_limits(limits: JointLimits, q: NDArray[np.float64], robot_ip: str) -> None:
    """Raise :class:`~qpwipe.errors.BackendError` when ``q`` [rad] is outside ``limits``' joint
    position range, naming the joint, its position and the range."""
    q = np.asarray(q, dtype=float)
    below = limits.q_min - q
    above = q - limits.q_max
    outside = np.maximum(below, above)
    if np.all(outside <= 0.0):
        return
    j = int(np.argmax(outside))
    raise BackendError(
        f"Franka robot {robot_ip}: joint {j + 1} is at {q[j]:.4f} rad, outside the "
        f"{limits.name}'s limits [{limits.q_min[j]}, {limits.q_max[j]}] rad; refusing to start "
        "(is the robot the one qpwipe was told? move the joint inside its range first)"
    )


__all__ = [
    "GRAVITY_TOLERANCE_NM",
    "MASS_TOLERANCE",
    "ModelCheck",
    "ModelDifference",
    "arm_dynamics",
    "check_inside_limits",
    "check_robot_model",
    "require_robot_model",
]
