"""The FR3 description against independent data: Franka's inertials table, the published limits,
the Panda's kinematics, and MuJoCo built from the same URDF text."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from qpwipe.errors import QpwipeValueError, RobotModelError
from qpwipe.robot.description import (
    HOME_MARGIN_RAD,
    ROBOT_NAMES,
    RobotDescription,
    robot_description,
)
from qpwipe.robot.limits import FR3_LIMITS, PANDA_LIMITS, JointLimits
from qpwipe.robot.model import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    FLANGE_FRAME,
    TOOL_FRAME,
    RobotModel,
)

GRAVITY_M_S2 = 9.81

# Franka's robots/fr3/inertials.yaml, as quoted in shared/reference/fr3-model.md: per link its
# name, centre of mass [m] in the link frame, mass [kg], then ixx ixy ixz iyy iyz izz [kg m^2]
# about the centre of mass (11 fields, wrapped). Copied here again so that a slip in the
# library's copy cannot hide behind itself.
FR3_TABLE = """
link0 -0.0172 0.0004 0.0745 2.3966 0.0090 0 0.0020 0.0115 0 0.0085
link1 0.0000004128 -0.0181251324 -0.0386035970 2.9274653454 0.023927316485107913
    1.3317903455714081e-05 -0.00011404774918616684 0.0224821613275756 -0.0019950320628240115
    0.006350098258530016
link2 0.0031828864 -0.0743221644 0.0088146084 2.9355370338 0.041938946257609425
    0.00020257331521090626 0.004077784227179924 0.02514514885014724 -0.0042252158006570156
    0.06170214472888839
link3 0.0407015686 -0.0048200565 -0.0289730823 2.2449013699 0.02410142547240885
    0.002404694559042109 -0.002856269270114313 0.01974053266708178 -0.002104212683891874
    0.019044494482244823
link4 -0.0459100965 0.0630492960 -0.0085187868 2.6155955791 0.03452998321913202
    0.01322552265982813 0.01015142998484113 0.028881621933049058 -0.0009762833870704552
    0.04125471171146641
link5 -0.0016039605 0.0292536262 -0.0972965990 2.3271207594 0.051610278463662895
    -0.005715173387783472 -0.0035673167625872135 0.04787729713371481 0.010673985108535986
    0.016423625579357254
link6 0.0597131221 -0.0410294666 -0.0101692726 1.8170376524 0.005412333594383447
    0.006193456360285834 0.0014219289306117652 0.014058329545509979 -0.0013140753741120031
    0.016080817924212554
link7 0.0045225817 0.0086261921 -0.0161633251 0.6271432862 0.00021092389150104718
    -2.433299114461931e-05 4.564480393778983e-05 0.00017718568002411474 8.744070223226438e-05
    5.993190599659971e-05
"""



def _fr3_table() -> dict[str, tuple[np.ndarray, float, np.ndarray]]:
    """link -> (centre of mass [m], mass [kg], (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2])."""
    tokens = FR3_TABLE.split()
    rows = [tokens[i:i + 11] for i in range(0, len(tokens), 11)]
    assert len(rows) == 8 and all(len(row) == 11 for row in rows)
    return {
        row[0]: (np.array(row[1:4], dtype=float), float(row[4]), np.array(row[5:], dtype=float))
        for row in rows
    }


# Franka's published limits (shared/reference/control-anchors.md), rows q_max, q_min, dq_max,
# ddq_max, jerk_max, tau_max, dtau_max.
ANCHOR_LIMITS = {
    "panda": (
        (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973),
        (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973),
        (2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100),
        (15, 7.5, 10, 12.5, 15, 20, 20),
        (7500, 3750, 5000, 6250, 7500, 10000, 10000),
        (87, 87, 87, 87, 12, 12, 12),
        (1000,) * 7,
    ),
    "fr3": (
        (2.7437, 1.7837, 2.9007, -0.1518, 2.8065, 4.5169, 3.0159),
        (-2.7437, -1.7837, -2.9007, -3.0421, -2.8065, 0.5445, -3.0159),
        (2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26),
        (10,) * 7,
        (5000,) * 7,
        (87, 87, 87, 87, 12, 12, 12),
        (1000,) * 7,
    ),
}

# What example-robot-data's panda.urdf puts beyond link 7 (hand and fingers), in the frame of
# joint 7: flange 0.107 m along z, hand turned -45 deg about z, fingers 0.0584 m beyond the hand.
FLANGE_Z_M = 0.107
HAND_YAW_RAD = -np.pi / 4
HAND_COM_M = np.array([-0.01, 0.0, 0.03])
HAND_MASS_KG = 0.73
FINGER_Z_M = 0.0584
FINGER_MASS_KG = 0.015


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def model(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel(robot=request.param)


@pytest.fixture(scope="module")
def panda() -> RobotModel:
    return RobotModel(robot="panda")


@pytest.fixture(scope="module")
def fr3() -> RobotModel:
    return RobotModel(robot="fr3")


def _random_q(limits: JointLimits, rng: np.random.Generator, margin: float = 0.1) -> np.ndarray:
    return rng.uniform(limits.q_min + margin, limits.q_max - margin)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _link_table(robot: RobotModel) -> list[tuple[np.ndarray, float]]:
    """(centre of mass in the link frame [m], mass [kg]) of links 1..7."""
    if robot.name == "fr3":
        table = _fr3_table()
        return [(table[f"link{i}"][0], table[f"link{i}"][1]) for i in range(1, 8)]
    root = ET.parse(robot.urdf_path).getroot()  # the Panda's own values, read from the file
    out = []
    for i in range(1, 8):
        link = root.find(f"link[@name='panda_link{i}']")
        assert link is not None
        origin, mass = link.find("inertial/origin"), link.find("inertial/mass")
        assert origin is not None and mass is not None
        out.append((np.array([float(v) for v in origin.get("xyz", "").split()]),
                    float(mass.get("value", "nan"))))
    return out


def _independent_gravity(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """g(q) [N m] = sum_b J_b(q)^T m_b g_up, by hand: forward kinematics from Pinocchio's joint
    placements (rotations about local z), point masses at each body's centre of mass."""
    placements = robot.model.jointPlacements
    R, p = np.eye(3), np.zeros(3)
    axes, origins, frames = [], [], []
    for i in range(7):
        X = placements[i + 1]
        p = p + R @ X.translation
        R = R @ X.rotation @ _rot_z(float(q[i]))
        axes.append(R[:, 2].copy())
        origins.append(p.copy())
        frames.append((R.copy(), p.copy()))
    bodies: list[tuple[int, np.ndarray, float]] = []  # (joint index, com in base [m], mass)
    for i, (com, mass) in enumerate(_link_table(robot)):
        R_i, p_i = frames[i]
        bodies.append((i, p_i + R_i @ com, mass))
    R7, p7 = frames[6]
    R_hand = R7 @ _rot_z(HAND_YAW_RAD)
    p_hand = p7 + R7 @ np.array([0.0, 0.0, FLANGE_Z_M])
    bodies.append((6, p_hand + R_hand @ HAND_COM_M, HAND_MASS_KG))
    finger = p_hand + R_hand @ np.array([0.0, 0.0, FINGER_Z_M])  # fingers closed at 0 m
    bodies += [(6, finger, FINGER_MASS_KG), (6, finger, FINGER_MASS_KG)]
    pad_com = p7 + R7 @ np.array([0.0, 0.0, FLANGE_Z_M + robot.pad.center_offset_m])
    bodies.append((6, pad_com, robot.pad.mass_kg))
    g = np.zeros(7)
    up = np.array([0.0, 0.0, GRAVITY_M_S2])
    for last, com, mass in bodies:
        for j in range(last + 1):
            g[j] += mass * up @ np.cross(axes[j], com - origins[j])
    return g


def test_limits_match_the_published_tables() -> None:
    for limits in (PANDA_LIMITS, FR3_LIMITS):
        rows = ANCHOR_LIMITS[limits.name]
        got = (limits.q_max, limits.q_min, limits.dq_max, limits.ddq_max, limits.jerk_max,
               limits.tau_max, limits.dtau_max)
        for expected, actual in zip(rows, got, strict=True):
            np.testing.assert_array_equal(actual, np.array(expected, dtype=float))


def test_each_robot_has_its_limits_in_the_model_and_the_urdf(model: RobotModel) -> None:
    expected = FR3_LIMITS if model.name == "fr3" else PANDA_LIMITS
    assert model.limits is expected
    lower, upper, velocity, effort = model.urdf_limits
    np.testing.assert_array_equal(lower, expected.q_min)
    np.testing.assert_array_equal(upper, expected.q_max)
    np.testing.assert_array_equal(velocity, expected.dq_max)
    np.testing.assert_array_equal(effort, expected.tau_max)


def test_gravity_matches_an_independent_computation(model: RobotModel) -> None:
    rng = np.random.default_rng(16)
    worst = 0.0
    for _ in range(25):
        q = _random_q(model.limits, rng)
        diff = np.abs(model.gravity(q) - _independent_gravity(model, q)).max()
        worst = max(worst, float(diff))
    assert worst < 1e-6, f"{model.name}: gravity differs by {worst:.3g} N m"


def test_independent_gravity_sees_a_wrong_mass(fr3: RobotModel) -> None:
    # The oracle is sensitive: 10 g more on link 4 moves gravity by far more than 1e-6 N m.
    heavier = fr3.model.copy()
    heavier.inertias[4] = heavier.inertias[4] + pin.Inertia(0.01, np.zeros(3), np.zeros((3, 3)))
    q = fr3.q_home + 0.2
    g_heavy = pin.computeGeneralizedGravity(heavier, heavier.createData(), q)
    assert np.abs(g_heavy - _independent_gravity(fr3, q)).max() > 1e-4


def test_fr3_and_panda_share_their_kinematics(panda: RobotModel, fr3: RobotModel) -> None:
    rng = np.random.default_rng(3)
    for _ in range(25):
        q = rng.uniform(np.maximum(panda.limits.q_min, fr3.limits.q_min),
                        np.minimum(panda.limits.q_max, fr3.limits.q_max))
        for robot in (panda, fr3):
            pin.framesForwardKinematics(robot.model, robot.data, q)
        for frame in (FLANGE_FRAME, TOOL_FRAME):
            a = panda.data.oMf[panda.model.getFrameId(frame)].homogeneous
            b = fr3.data.oMf[fr3.model.getFrameId(frame)].homogeneous
            np.testing.assert_allclose(a, b, atol=1e-9, rtol=0.0)


def test_fr3_dynamics_differ_from_the_panda_as_measured(panda: RobotModel, fr3: RobotModel) -> None:
    """The FR3 differs by a few percent in M(q), ~3.5x in joint 7's inertia, ~1 N m in g(q)."""
    rng = np.random.default_rng(4)
    lo = np.maximum(panda.limits.q_min, fr3.limits.q_min) + 0.1
    hi = np.minimum(panda.limits.q_max, fr3.limits.q_max) - 0.1
    relative, gravity, ratio = [], [], []
    for _ in range(100):
        q = rng.uniform(lo, hi)
        M_p, M_f = panda.mass_matrix(q), fr3.mass_matrix(q)
        relative.append(np.linalg.norm(M_f - M_p) / np.linalg.norm(M_p))
        gravity.append(np.abs(fr3.gravity(q) - panda.gravity(q)).max())
        ratio.append(M_p[6, 6] / M_f[6, 6])
    assert 0.03 < float(np.median(relative)) < 0.06
    assert min(relative) > 0.01
    assert 0.8 < max(gravity) < 2.0
    assert min(ratio) > 3.3 and max(ratio) < 3.7


def test_fr3_urdf_carries_the_table_and_otherwise_the_panda_file() -> None:
    panda_root = ET.fromstring(robot_description("panda").urdf_text())
    fr3_root = ET.fromstring(robot_description("fr3").urdf_text())
    assert fr3_root.get("name") == "fr3"
    for name, (com, mass, inertia) in _fr3_table().items():
        link = fr3_root.find(f"link[@name='panda_{name}']")
        assert link is not None and len(link.findall("inertial")) == 1
        origin = link.find("inertial/origin")
        mass_tag = link.find("inertial/mass")
        inertia_tag = link.find("inertial/inertia")
        assert origin is not None and mass_tag is not None and inertia_tag is not None
        assert origin.get("rpy") == "0 0 0"
        np.testing.assert_array_equal([float(v) for v in origin.get("xyz", "").split()], com)
        assert float(mass_tag.get("value", "nan")) == mass
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        np.testing.assert_array_equal([float(inertia_tag.get(k, "nan")) for k in keys], inertia)
    # Everything but the inertials of links 0-7, the arm's limits and the name is the Panda's.
    changed_links = {f"panda_link{i}" for i in range(8)}

    def strip(root: ET.Element) -> str:
        root = ET.fromstring(ET.tostring(root))
        root.set("name", "")
        for link in root.findall("link"):
            if link.get("name") in changed_links:
                for inertial in link.findall("inertial"):
                    link.remove(inertial)
        for joint in root.findall("joint"):
            if joint.get("name") in ARM_JOINT_NAMES:
                for tag in ("limit", "safety_controller"):
                    for element in joint.findall(tag):
                        joint.remove(element)
        return ET.canonicalize(ET.tostring(root, encoding="unicode"), strip_text=True)

    assert strip(fr3_root) == strip(panda_root)
    hand = fr3_root.find("link[@name='panda_hand']/inertial/mass")
    assert hand is not None and float(hand.get("value", "nan")) == HAND_MASS_KG


def test_panda_text_is_the_source_file() -> None:
    description = robot_description("panda")

    def canonical(root: ET.Element) -> str:
        return ET.canonicalize(ET.tostring(root, encoding="unicode"))

    source = ET.parse(description.source_urdf_path).getroot()
    assert canonical(ET.fromstring(description.urdf_text())) == canonical(source)


def _bare_mujoco(robot: RobotModel, robot_meshes: bool = False) -> mujoco.MjModel:
    """MuJoCo from the description's text; fingers welded (closed) and the pad added, as the
    Pinocchio model has them."""
    spec = mujoco.MjSpec.from_string(robot.description.mujoco_urdf_text(robot_meshes))
    for equality in list(spec.equalities):
        spec.delete(equality)
    for name in FINGER_JOINT_NAMES:
        spec.delete(spec.joint(name))
    pad = robot.pad
    body = spec.body(FLANGE_FRAME).add_body()
    body.name = "pad"
    body.pos = np.array([0.0, 0.0, pad.center_offset_m])
    body.explicitinertial = True
    body.mass = pad.mass_kg
    body.ipos = np.zeros(3)
    body.inertia = np.diag(pad.inertia_about_center()).copy()
    return spec.compile()


def test_pinocchio_and_mujoco_agree_from_one_description(model: RobotModel) -> None:
    mj = _bare_mujoco(model, robot_meshes=True)
    assert mj.nv == 7
    data = mujoco.MjData(mj)
    flange = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, FLANGE_FRAME)
    np.testing.assert_array_equal(mj.jnt_range[:, 0], model.limits.q_min)
    np.testing.assert_array_equal(mj.jnt_range[:, 1], model.limits.q_max)
    rng = np.random.default_rng(5)
    M = np.zeros((7, 7))
    for _ in range(20):
        q = _random_q(model.limits, rng)
        data.qpos[:] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(mj, data)
        mujoco.mj_fullM(mj, data, M)
        np.testing.assert_allclose(M, model.mass_matrix(q), atol=1e-9, rtol=0.0)
        np.testing.assert_allclose(data.qfrc_bias, model.gravity(q), atol=1e-9, rtol=0.0)
        pin.framesForwardKinematics(model.model, model.data, q)
        pose = model.data.oMf[model.flange_frame_id]
        np.testing.assert_allclose(data.xpos[flange], pose.translation, atol=1e-12, rtol=0.0)
        np.testing.assert_allclose(
            data.xmat[flange].reshape(3, 3), pose.rotation, atol=1e-12, rtol=0.0
        )


def test_home_is_inside_the_limits_with_margin(model: RobotModel) -> None:
    margin = np.minimum(model.q_home - model.limits.q_min, model.limits.q_max - model.q_home)
    assert margin.min() >= HOME_MARGIN_RAD
    assert margin.min() > 0.6  # joint 4 is the closest, 0.69 rad (FR3) and 0.72 rad (Panda)


def test_default_circle_is_reachable_with_margin(model: RobotModel) -> None:
    """The default task: circle of radius 0.1 m about (0.5, 0, 0.02) m, pad face down."""
    R = model.tool_pose(model.q_home).rotation  # the home already holds the pad face down
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-12)
    worst = np.inf
    for angle in np.linspace(0.0, 2 * np.pi, 12, endpoint=False):
        point = np.array([0.5 + 0.1 * np.cos(angle), 0.1 * np.sin(angle), 0.02])
        q = model.inverse_kinematics(point, R)
        np.testing.assert_allclose(model.tool_pose(q).translation, point, atol=1e-8)
        margin = np.minimum(q - model.limits.q_min, model.limits.q_max - q)
        worst = min(worst, float(margin.min()))
    assert worst > 0.3, f"{model.name}: the circle comes {worst:.3f} rad from a joint limit"


def test_robot_choice_errors_name_the_problem(tmp_path) -> None:
    with pytest.raises(QpwipeValueError, match=r"robot must be one of \['panda', 'fr3'\]"):
        RobotModel(robot="fer")
    description = robot_description("fr3")
    with pytest.raises(QpwipeValueError, match="not both"):
        RobotModel(robot=description, urdf_path=description.source_urdf_path)
    with pytest.raises(RobotModelError, match="not a file"):
        robot_description("fr3", tmp_path / "missing.urdf")
    bad_home = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 0.3, 0.785])  # joint 6 below 0.5445
    with pytest.raises(QpwipeValueError, match=r"q_home\[5\] = 0.3000 rad .* joint 6"):
        RobotDescription("fr3", FR3_LIMITS, bad_home, description.source_urdf_path)
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='panda_link0'/></robot>")
    with pytest.raises(RobotModelError, match="no link named 'panda_link1'"):
        RobotModel(robot="fr3", urdf_path=broken)


def test_a_description_object_builds_the_same_model(fr3: RobotModel) -> None:
    again = RobotModel(robot=robot_description("fr3"))
    q = fr3.q_home + 0.1
    np.testing.assert_array_equal(again.gravity(q), fr3.gravity(q))
    assert "<robot name=\"fr3\"" in again.urdf_text()
