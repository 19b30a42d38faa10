"""The robot's own description as the stub serves it: the arm's URDF answered to GetRobotModel
(:func:`franka_urdf`) and the mass of everything beyond the flange (:func:`end_effector_inertia`),
which the RobotState reports as ``m_ee``/``F_x_Cee``/``I_ee``, as a real robot does."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import ARM_JOINT_NAMES, RobotModel

_VELOCITY_OFFSET = 0.0


def franka_urdf(model: RobotModel) -> str:
    """The arm's URDF as the robot serves it: links ``link0``..``link8``, joints
    ``joint1``..``joint7`` (+ fixed ``joint8``), each revolute joint with ``<limit>`` from
    ``model.limits`` and ``<position_based_velocity_limits velocity_offset deceleration_limit>``
    (libfranka requires both). The links' inertials are the model's robot's
    (:meth:`~qpwipe.robot.model.RobotModel.urdf_text`: the FR3's or the Panda's) and the
    ``<robot name>`` is the model's name (``"fr3"`` or ``"panda"``). The hand, fingers and tool
    are not in it: their mass is in the RobotState's ``m_ee``/``F_x_Cee``/``I_ee``, as on the
    real robot.
    """
    src = ET.fromstring(model.urdf_text())
    links = {f"panda_link{i}": f"link{i}" for i in range(9)}
    joints = {f"panda_joint{i}": f"joint{i}" for i in range(1, 9)}
    robot = ET.Element("robot", {"name": model.name})
    limits = model.limits
    for element in src:
        name = element.get("name", "")
        if element.tag == "link" and name in links:
            link = ET.SubElement(robot, "link", {"name": links[name]})
            inertial = element.find("inertial")
            if inertial is not None:
                link.append(inertial)
        elif element.tag == "joint" and name in joints:
            joint = ET.SubElement(
                robot, "joint", {"name": joints[name], "type": element.get("type", "fixed")}
            )
            for child in element:
                if child.tag in ("origin", "axis"):
                    joint.append(child)
                elif child.tag == "parent":
                    ET.SubElement(joint, "parent", {"link": links[child.get("link", "")]})
                elif child.tag == "child":
                    ET.SubElement(joint, "child", {"link": links[child.get("link", "")]})
            if element.get("type") == "revolute":
                i = int(name.removeprefix("panda_joint")) - 1
                ET.SubElement(
                    joint,
                    "limit",
                    {
                        "effort": f"{limits.tau_max[i]:.6g}",
                        "lower": f"{limits.q_min[i]:.6g}",
                        "upper": f"{limits.q_max[i]:.6g}",
                        "velocity": f"{limits.dq_max[i]:.6g}",
                    },
                )
                ET.SubElement(
                    joint,
                    "position_based_velocity_limits",
                    {
                        "velocity_offset": f"{_VELOCITY_OFFSET:.6g}",
                        "deceleration_limit": f"{limits.ddq_max[i]:.6g}",
                    },
                )
    found = [j.get("name") for j in robot.iter("joint")]
    if found != [f"joint{i}" for i in range(1, 9)] or len(list(robot.iter("link"))) != 9:
        raise QpwipeValueError(
            f"the {model.name} URDF (from {model.urdf_path}): expected panda_link0..8 and "
            "panda_joint1..8"
        )
    ET.indent(robot)
    return '<?xml version="1.0" ?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


@dataclass(frozen=True, slots=True)
class EndEffectorInertia:
    """Mass properties of everything beyond the flange, in the flange frame F.

    Attributes:
        mass: [kg].
        com: Centre of mass in F [m], shape (3,).
        inertia: Rotational inertia about the centre of mass, F axes [kg m^2], shape (3, 3).
    """

    mass: float
    com: NDArray[np.float64]
    inertia: NDArray[np.float64]


def end_effector_inertia(model: RobotModel, urdf: str | None = None) -> EndEffectorInertia:
    """What the reduced model carries on joint 7 beyond link 7 itself (hand, fingers, pad)."""
    arm = pin.buildModelFromXML(franka_urdf(model) if urdf is None else urdf)
    j7 = arm.getJointId("joint7")
    total = model.model.inertias[model.model.getJointId(ARM_JOINT_NAMES[6])]
    extra = total - arm.inertias[j7]
    flange = arm.frames[arm.getFrameId("link8")].placement
    local = flange.actInv(extra)
    return EndEffectorInertia(
        mass=float(local.mass), com=np.array(local.lever), inertia=np.array(local.inertia)
    )


__all__ = ["EndEffectorInertia", "end_effector_inertia", "franka_urdf"]
