from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.errors import QpwipeValueError, RobotModelError
from qpwipe.robot.limits import FR3_LIMITS, PANDA_LIMITS
from qpwipe.robot.model import (
    ARM_JOINT_NAMES,
    FLANGE_FRAME,
    PadGeometry,
    RobotModel,
    find_panda_description,
)


@pytest.fixture(scope="module", params=["panda", "fr3"])
def any_robot(request: pytest.FixtureRequest) -> RobotModel:
    return RobotModel(robot=request.param)


def test_description_found_and_model_has_seven_joints(any_robot: RobotModel) -> None:
    assert (find_panda_description() / "urdf" / "panda.urdf").is_file()
    assert any_robot.model.nq == 7 and any_robot.model.nv == 7
    assert any_robot.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))


def test_default_robot_is_the_fr3(robot: RobotModel) -> None:
    assert robot.name == "fr3" and robot.limits is FR3_LIMITS
    assert RobotModel(robot="panda").limits is PANDA_LIMITS


def test_published_limits_match_the_source_urdf() -> None:
    """example-robot-data's file itself carries Franka's published Panda limits."""
    root = ET.parse(find_panda_description() / "urdf" / "panda.urdf").getroot()
    for i, name in enumerate(ARM_JOINT_NAMES):
        limit = root.find(f"joint[@name='{name}']/limit")
        assert limit is not None
        got = [float(limit.get(k, "nan")) for k in ("lower", "upper", "velocity", "effort")]
        expected = [PANDA_LIMITS.q_min[i], PANDA_LIMITS.q_max[i], PANDA_LIMITS.dq_max[i],
                    PANDA_LIMITS.tau_max[i]]
        np.testing.assert_allclose(got, expected)


def test_tool_frame_is_at_the_pad_face_along_flange_z(any_robot: RobotModel) -> None:
    robot = any_robot
    q = robot.q_home + 0.2
    pin.framesForwardKinematics(robot.model, robot.data, q)
    flange = robot.data.oMf[robot.model.getFrameId(FLANGE_FRAME)]
    tool = robot.tool_pose(q)
    expected = flange.translation + flange.rotation[:, 2] * robot.pad.offset_m
    np.testing.assert_allclose(tool.translation, expected, atol=1e-12)
    np.testing.assert_allclose(tool.rotation, flange.rotation, atol=1e-12)


@pytest.mark.parametrize("name", ["panda", "fr3"])
def test_pad_mass_is_added_to_the_last_link(name: str) -> None:
    light = RobotModel(pad=PadGeometry(mass_kg=0.0), robot=name)
    heavy = RobotModel(pad=PadGeometry(mass_kg=0.5), robot=name)
    extra = heavy.model.inertias[7].mass - light.model.inertias[7].mass
    assert extra == pytest.approx(0.5)
    # The extra gravity torque equals the pad's weight acting at its centre, which sits half
    # a thickness behind the tool point along the tool z axis.
    q = light.q_home + 0.3
    dg = heavy.gravity(q) - light.gravity(q)
    tool = heavy.model.frames[heavy.tool_frame_id]
    centre = pin.Frame(
        "pad_centre", tool.parentJoint, 0,
        tool.placement * pin.SE3(np.eye(3), np.array([0, 0, -0.5 * heavy.pad.thickness_m])),
        pin.FrameType.OP_FRAME,
    )
    model = light.model.copy()
    fid = model.addFrame(centre)
    Jc = pin.computeFrameJacobian(model, model.createData(), q, fid, pin.LOCAL_WORLD_ALIGNED)
    expected = Jc[:3].T @ np.array([0.0, 0.0, 0.5 * 9.81])
    np.testing.assert_allclose(dg, expected, atol=1e-9)


def test_bad_pad_and_urdf_raise_clearly(tmp_path) -> None:
    with pytest.raises(QpwipeValueError, match="radius_m"):
        PadGeometry(radius_m=-1.0)
    with pytest.raises(QpwipeValueError, match="thickness_m"):
        PadGeometry(thickness_m=0.5, offset_m=0.1)
    with pytest.raises(RobotModelError, match="not a file"):
        RobotModel(urdf_path=tmp_path / "missing.urdf")


def test_inverse_kinematics_reaches_a_board_pose(any_robot: RobotModel) -> None:
    robot = any_robot
    R = robot.tool_pose(robot.q_home).rotation
    q = robot.inverse_kinematics(np.array([0.5, 0.05, 0.05]), R)
    pose = robot.tool_pose(q)
    np.testing.assert_allclose(pose.translation, [0.5, 0.05, 0.05], atol=1e-8)
    np.testing.assert_allclose(pose.rotation, R, atol=1e-8)
    assert np.all(q > robot.limits.q_min) and np.all(q < robot.limits.q_max)


def test_limits_override_keeps_the_description(any_robot: RobotModel) -> None:
    other = PANDA_LIMITS if any_robot.name == "fr3" else FR3_LIMITS
    model = RobotModel(limits=other, robot=any_robot.name)
    assert model.limits is other
    np.testing.assert_array_equal(model.urdf_limits[0], any_robot.limits.q_min)
