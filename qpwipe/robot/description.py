"""Robot descriptions: the one URDF text per robot that both Pinocchio and MuJoCo load.

Two robots share one kinematic chain (joint origins and axes, Franka's published DH
parameters): the Franka Emika Robot (FER, "Panda"), which libfranka < 0.10 drives, and the
Franka Research 3 (FR3), which libfranka >= 0.10 (so pylibfranka) drives. Both descriptions are
generated in code from example-robot-data's ``panda.urdf``; nothing is a hand-edited copy:

* **panda**: ``panda.urdf`` with the arm joints' ``<limit>`` tags written from
  :data:`~qpwipe.robot.limits.PANDA_LIMITS` (the numbers the file already carries).
* **fr3**: the same file with the ``<inertial>`` of ``panda_link0``..``panda_link7`` replaced by
  :data:`FR3_INERTIALS` (Franka's ``franka_description/robots/fr3/inertials.yaml``) and the
  ``<limit>`` tags written from :data:`~qpwipe.robot.limits.FR3_LIMITS`. Link and joint names
  stay ``panda_*`` (the chain is the same, so every frame name of the Panda is valid) and the
  Panda meshes give the geometry. The hand keeps example-robot-data's inertials (a 0.73 kg hand
  plus two 0.015 kg fingers): the FR3 carries the same 0.73 kg-class Franka Hand (franky-sim's
  FR3 reports ``m_ee = 0.73 kg``).

:meth:`RobotDescription.urdf_text` is what the controller's Pinocchio model loads and what a
robot stub serves; :meth:`RobotDescription.mujoco_urdf_text` is the same text edited for
MuJoCo's URDF importer (the wiping scene builds on it).
"""

from __future__ import annotations

import site
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import finite_vector
from qpwipe.errors import QpwipeValueError, RobotModelError
from qpwipe.robot.limits import FR3_LIMITS, PANDA_LIMITS, JointLimits

ROBOT_NAMES: Final = ("panda", "fr3")
"""Names accepted by :func:`robot_description` (and ``RobotModel(robot=...)``)."""

DEFAULT_ROBOT: Final = "fr3"
"""The robot every part uses unless told otherwise (the model, the MuJoCo scene, the stub, the
scenario's ``[robot] model``): the FR3, the only Franka arm pylibfranka (libfranka >= 0.10) can
drive. The Panda stays fully supported (``"panda"``) and is what the seed's stiffness study runs
(``qpwipe study`` defaults to it)."""

ARM_JOINT_NAMES: Final = tuple(f"panda_joint{i}" for i in range(1, 8))

Q_HOME_PANDA = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
"""Franka's usual ready configuration [rad]: the flange points straight down."""

Q_HOME_FR3 = Q_HOME_PANDA.copy()
"""The FR3's home [rad]: the same ready pose, inside the FR3's limits with margin on the two
joints whose ranges shrank (joint 4: 0.69 rad above its lower limit; joint 6: 1.03 rad above
its lower limit), and the default wiping circle stays at least 0.3 rad inside every limit when
reached from it (``tests/test_fr3.py``)."""

HOME_MARGIN_RAD: Final = 0.1
"""Least distance [rad] a description's home must keep from every joint position limit."""

_DESCRIPTION_SUBPATH = Path("share") / "example-robot-data" / "robots" / "panda_description"


def _candidate_prefixes() -> list[Path]:
    roots: list[Path] = []
    for entry in [*site.getsitepackages(), site.getusersitepackages(), *sys.path]:
        if entry:
            roots.append(Path(entry) / "cmeel.prefix")
    roots.append(Path(sys.prefix))
    return roots


def find_panda_description() -> Path:
    """Return the ``panda_description`` directory of example-robot-data.

    example-robot-data is a data-only package since version 6, installed under
    ``<site-packages>/cmeel.prefix/share/example-robot-data/``.

    Raises:
        RobotModelError: the package is not installed (the message lists the places searched).
    """
    searched = []
    for prefix in _candidate_prefixes():
        candidate = prefix / _DESCRIPTION_SUBPATH
        searched.append(str(candidate))
        if (candidate / "urdf" / "panda.urdf").is_file():
            return candidate
    raise RobotModelError(
        "example-robot-data's panda_description was not found; install it with "
        "`pip install example-robot-data`. Searched: " + ", ".join(dict.fromkeys(searched))
    )


@dataclass(frozen=True, slots=True)
class LinkInertial:
    """Mass properties of one link, in the link's frame.

    Attributes:
        link: URDF link name.
        com_m: Centre of mass [m], link frame.
        mass_kg: Mass [kg].
        inertia_kgm2: ``(ixx, ixy, ixz, iyy, iyz, izz)`` [kg m^2] about the centre of mass,
            link axes.
    """

    link: str
    com_m: tuple[float, float, float]
    mass_kg: float
    inertia_kgm2: tuple[float, float, float, float, float, float]

    def element(self) -> ET.Element:
        """The URDF ``<inertial>`` element (origin at the centre of mass, link axes)."""
        inertial = ET.Element("inertial")
        ET.SubElement(inertial, "origin", {"rpy": "0 0 0", "xyz": " ".join(map(repr, self.com_m))})
        ET.SubElement(inertial, "mass", {"value": repr(self.mass_kg)})
        names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        values = map(repr, self.inertia_kgm2)
        ET.SubElement(inertial, "inertia", dict(zip(names, values, strict=True)))
        return inertial


FR3_INERTIALS: Final = (
    LinkInertial(
        "panda_link0", (-0.0172, 0.0004, 0.0745), 2.3966,
        (0.0090, 0.0, 0.0020, 0.0115, 0.0, 0.0085),
    ),
    LinkInertial(
        "panda_link1", (0.0000004128, -0.0181251324, -0.0386035970), 2.9274653454,
        (0.023927316485107913, 1.3317903455714081e-05, -0.00011404774918616684,
         0.0224821613275756, -0.0019950320628240115, 0.006350098258530016),
    ),
    LinkInertial(
        "panda_link2", (0.0031828864, -0.0743221644, 0.0088146084), 2.9355370338,
        (0.041938946257609425, 0.00020257331521090626, 0.004077784227179924,
         0.02514514885014724, -0.0042252158006570156, 0.06170214472888839),
    ),
    LinkInertial(
        "panda_link3", (0.0407015686, -0.0048200565, -0.0289730823), 2.2449013699,
        (0.02410142547240885, 0.002404694559042109, -0.002856269270114313,
         0.01974053266708178, -0.002104212683891874, 0.019044494482244823),
    ),
    LinkInertial(
        "panda_link4", (-0.0459100965, 0.0630492960, -0.0085187868), 2.6155955791,
        (0.03452998321913202, 0.01322552265982813, 0.01015142998484113,
         0.028881621933049058, -0.0009762833870704552, 0.04125471171146641),
    ),
    LinkInertial(
        "panda_link5", (-0.0016039605, 0.0292536262, -0.0972965990), 2.3271207594,
        (0.051610278463662895, -0.005715173387783472, -0.0035673167625872135,
         0.04787729713371481, 0.010673985108535986, 0.016423625579357254),
    ),
    LinkInertial(
        "panda_link6", (0.0597131221, -0.0410294666, -0.0101692726), 1.8170376524,
        (0.005412333594383447, 0.006193456360285834, 0.0014219289306117652,
         0.014058329545509979, -0.0013140753741120031, 0.016080817924212554),
    ),
    LinkInertial(
        "panda_link7", (0.0045225817, 0.0086261921, -0.0161633251), 0.6271432862,
        (0.00021092389150104718, -2.433299114461931e-05, 4.564480393778983e-05,
         0.00017718568002411474, 8.744070223226438e-05, 5.993190599659971e-05),
    ),
)
"""FR3 arm links (Franka's ``franka_description``, ``robots/fr3/inertials.yaml``; the first
FR3 hardware revision, not the "v2" one). ``panda_link7`` is the bare flange link."""


@dataclass(frozen=True, slots=True, eq=False)
class RobotDescription:
    """One robot: its name, URDF (generated from a source file), limits and home.

    Attributes:
        name: ``"panda"`` or ``"fr3"``; also the URDF's ``<robot name>``.
        limits: The robot's joint limits; written into the URDF's ``<limit>`` tags.
        q_home: Home configuration [rad], at least :data:`HOME_MARGIN_RAD` inside ``limits``.
        source_urdf_path: The URDF the text is generated from (example-robot-data's
            ``panda.urdf`` for both robots unless told otherwise).
        inertials: Links whose ``<inertial>`` is replaced (empty: the source's are kept).
    """

    name: str
    limits: JointLimits
    q_home: NDArray[np.float64]
    source_urdf_path: Path
    inertials: tuple[LinkInertial, ...] = ()

    def __post_init__(self) -> None:
        q = finite_vector("RobotDescription.q_home", self.q_home, 7).copy()
        q.setflags(write=False)
        object.__setattr__(self, "q_home", q)
        margin = np.minimum(q - self.limits.q_min, self.limits.q_max - q)
        if np.any(margin < HOME_MARGIN_RAD):
            j = int(np.argmin(margin))
            raise QpwipeValueError(
                f"RobotDescription {self.name!r}: q_home[{j}] = {q[j]:.4f} rad is "
                f"{margin[j]:.4f} rad from the limits [{self.limits.q_min[j]}, "
                f"{self.limits.q_max[j]}] rad of joint {j + 1} (at least {HOME_MARGIN_RAD} needed)"
            )
        if not self.source_urdf_path.is_file():
            raise RobotModelError(
                f"RobotDescription {self.name!r}: source URDF "
                f"{str(self.source_urdf_path)!r} is not a file"
            )

    @property
    def mesh_dir(self) -> Path:
        """Directory of the STL collision meshes the URDF names (example-robot-data layout)."""
        return self.source_urdf_path.parent.parent / "meshes" / "collision"

    def urdf_text(self) -> str:
        """The robot's URDF: the source with this robot's inertials and joint limits.

        Raises:
            RobotModelError: the source cannot be read or lacks a link or joint to edit.
        """
        return _serialise(self._tree())

    def mujoco_urdf_text(self, robot_meshes: bool = True) -> str:
        """:meth:`urdf_text` edited for MuJoCo's URDF importer.

        Visual (DAE) meshes are dropped (MuJoCo cannot read them); the STL collision meshes
        are kept under bare file names, resolved in :attr:`mesh_dir` (named as the compiler's
        ``meshdir``), or dropped with ``robot_meshes=False``; a ``<mujoco><compiler>`` element
        keeps every URDF body (``fusestatic`` off, so ``panda_link8`` stays addressable) and
        the inertias as written (``balanceinertia`` off).
        """
        root = self._tree()
        for link in root.findall("link"):
            for visual in link.findall("visual"):
                link.remove(visual)
            for collision in link.findall("collision"):
                geometry = collision.find("geometry")
                mesh = None if geometry is None else geometry.find("mesh")
                if mesh is None:
                    continue
                if robot_meshes:
                    # "package://.../meshes/collision/link0.stl" -> "link0.stl" (under meshdir)
                    mesh.set("filename", mesh.get("filename", "").rsplit("/", 1)[-1])
                else:
                    link.remove(collision)
        for old in root.findall("mujoco"):
            root.remove(old)
        extension = ET.SubElement(root, "mujoco")
        ET.SubElement(
            extension,
            "compiler",
            {
                "meshdir": str(self.mesh_dir),
                "fusestatic": "false",
                "discardvisual": "false",
                "balanceinertia": "false",
            },
        )
        return _serialise(root)

    def _tree(self) -> ET.Element:
        path = self.source_urdf_path
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as exc:
            raise RobotModelError(f"cannot read {path}: {exc}") from exc
        root.set("name", self.name)
        links = {link.get("name"): link for link in root.findall("link")}
        for inertial in self.inertials:
            link = links.get(inertial.link)
            if link is None:
                raise RobotModelError(f"{path} has no link named {inertial.link!r}")
            old = link.find("inertial")
            index = len(link) if old is None else list(link).index(old)
            if old is not None:
                link.remove(old)
            link.insert(index, inertial.element())
        joints = {joint.get("name"): joint for joint in root.findall("joint")}
        lim = self.limits
        for i, name in enumerate(ARM_JOINT_NAMES):
            joint = joints.get(name)
            if joint is None:
                raise RobotModelError(f"{path} has no joint named {name!r}")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit")
            limit.set("effort", repr(float(lim.tau_max[i])))
            limit.set("lower", repr(float(lim.q_min[i])))
            limit.set("upper", repr(float(lim.q_max[i])))
            limit.set("velocity", repr(float(lim.dq_max[i])))
            safety = joint.find("safety_controller")
            if safety is not None:
                safety.set("soft_lower_limit", repr(float(lim.q_min[i])))
                safety.set("soft_upper_limit", repr(float(lim.q_max[i])))
        return root


def _serialise(root: ET.Element) -> str:
    return '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode")


def robot_description(
    robot: str = DEFAULT_ROBOT, urdf_path: str | Path | None = None
) -> RobotDescription:
    """The description of ``robot`` (one of :data:`ROBOT_NAMES`).

    Args:
        robot: ``"panda"`` (Franka Emika Robot) or ``"fr3"`` (Franka Research 3, the
            default: :data:`DEFAULT_ROBOT`).
        urdf_path: The source URDF (default: example-robot-data's ``panda.urdf``); it must
            have the Panda's link and joint names.

    Raises:
        QpwipeValueError: ``robot`` is not a known name.
        RobotModelError: the source URDF is missing.
    """
    if robot not in ROBOT_NAMES:
        raise QpwipeValueError(f"robot must be one of {list(ROBOT_NAMES)}, got {robot!r}")
    if urdf_path is None:
        source = find_panda_description() / "urdf" / "panda.urdf"
    else:
        source = Path(urdf_path)
        if not source.is_file():
            raise RobotModelError(f"urdf_path {str(source)!r} is not a file")
    if robot == "fr3":
        return RobotDescription("fr3", FR3_LIMITS, Q_HOME_FR3, source, FR3_INERTIALS)
    return RobotDescription("panda", PANDA_LIMITS, Q_HOME_PANDA, source)
