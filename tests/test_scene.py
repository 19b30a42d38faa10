"""The MuJoCo wiping scene: it compiles, it is the controller's robot (the FR3 and the Panda, each
from its one description), and its config is checked."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from qpwipe.backends.mujoco.config import Perturbation, SceneConfig, board_rotation_from_normal
from qpwipe.backends.mujoco.ink import InkArea, InkGrid, wiping_annulus
from qpwipe.backends.mujoco.scene import BOARD_GEOM, PAD_GEOM, ROBOT_BODIES, build_scene
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.description import FR3_INERTIALS, ROBOT_NAMES, robot_description
from qpwipe.robot.model import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    TOOL_FRAME,
    PadGeometry,
    RobotModel,
)


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot_name(request: pytest.FixtureRequest) -> str:
    """Every test that takes the scene or the robot runs for both robots."""
    return str(request.param)


@pytest.fixture(scope="module")
def scene(robot_name: str) -> tuple[mujoco.MjModel, object]:
    return build_scene(SceneConfig(robot=robot_name))


@pytest.fixture(scope="module")
def robot(robot_name: str) -> RobotModel:
    return RobotModel(robot=robot_name)


def _random_configurations(robot: RobotModel, n: int, seed: int = 7) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(robot.limits.q_min, robot.limits.q_max) for _ in range(n)]


# ------------------------------------------------------------------------------ structure


def test_scene_compiles_with_the_expected_structure(scene) -> None:
    model, info = scene
    assert model.nq == 7 and model.nv == 7 and model.nu == 7
    for name in FINGER_JOINT_NAMES:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) == -1
    # The finger bodies are welded to the hand and keep their masses.
    for name in ("panda_leftfinger", "panda_rightfinger"):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        assert body >= 0 and model.body_mass[body] == pytest.approx(0.015)
        assert model.body_jntnum[body] == 0
    assert model.neq == 0
    # Motors: gear 1, the robot's torque limits on ctrl and force; its joint ranges.
    limits = robot_description(info.config.robot).limits
    assert limits.name == info.config.robot
    np.testing.assert_array_equal(model.actuator_gear[:, 0], np.ones(7))
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], limits.tau_max)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 0], -limits.tau_max)
    np.testing.assert_allclose(model.actuator_forcerange[:, 1], limits.tau_max)
    np.testing.assert_allclose(info.tau_max, limits.tau_max)
    np.testing.assert_array_equal(model.jnt_range[list(info.joint_ids), 0], limits.q_min)
    np.testing.assert_array_equal(model.jnt_range[list(info.joint_ids), 1], limits.q_max)
    assert all(model.actuator_trnid[i, 0] == info.joint_ids[i] for i in range(7))
    assert [model.joint(j).name for j in info.joint_ids] == list(ARM_JOINT_NAMES)
    # Damping and armature as configured and exposed.
    config = info.config
    np.testing.assert_allclose(model.dof_damping[list(info.dof_adr)], config.joint_damping)
    np.testing.assert_allclose(model.dof_armature[list(info.dof_adr)], config.joint_armature)
    np.testing.assert_allclose(info.joint_armature, config.joint_armature)
    np.testing.assert_allclose(model.dof_frictionloss, 0.0)
    # 1 ms per control cycle, implicitfast.
    assert model.opt.timestep * config.substeps == pytest.approx(1e-3, abs=1e-15)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -9.81])
    assert model.site(info.tool_site_id).name == TOOL_FRAME
    assert model.geom(info.pad_geom_id).name == PAD_GEOM
    assert model.geom(info.board_geom_id).name == BOARD_GEOM
    assert not info.perturbed


def test_only_the_pad_and_the_board_can_touch(scene) -> None:
    model, info = scene
    # No geom collides through contype/conaffinity; the one explicit pair is pad-board.
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    assert model.npair == 1
    assert {int(model.pair_geom1[0]), int(model.pair_geom2[0])} == {
        info.pad_geom_id,
        info.contact_geom_id,
    }
    # Frictionless in MuJoCo: the backend applies the friction (see SceneConfig).
    assert model.pair_dim[0] == 1


def test_pad_is_placed_like_the_controllers_tool_frame(scene) -> None:
    model, info = scene
    pad = info.config.pad
    assert model.geom_type[info.pad_geom_id] == mujoco.mjtGeom.mjGEOM_CYLINDER
    np.testing.assert_allclose(
        model.geom_size[info.pad_geom_id][:2], [pad.radius_m, 0.5 * pad.thickness_m]
    )
    assert model.body_mass[info.pad_body_id] == pytest.approx(pad.mass_kg)
    np.testing.assert_allclose(
        model.body_inertia[info.pad_body_id], np.diag(pad.inertia_about_center())
    )
    data = mujoco.MjData(model)
    data.qpos[:] = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.6]
    mujoco.mj_kinematics(model, data)
    flange_R = data.xmat[info.flange_body_id].reshape(3, 3)
    flange_p = data.xpos[info.flange_body_id]
    # Coaxial with flange z, contact face centre at offset_m, pad centre half a thickness back.
    np.testing.assert_allclose(
        data.site_xpos[info.tool_site_id], flange_p + flange_R[:, 2] * pad.offset_m, atol=1e-12
    )
    np.testing.assert_allclose(
        data.geom_xpos[info.pad_geom_id],
        flange_p + flange_R[:, 2] * pad.center_offset_m,
        atol=1e-12,
    )
    np.testing.assert_allclose(data.geom_xmat[info.pad_geom_id].reshape(3, 3), flange_R, atol=1e-12)


def test_board_default_pose_and_size(scene) -> None:
    model, info = scene
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    half = model.geom_size[info.board_geom_id]
    np.testing.assert_allclose(half, [0.3, 0.4, 0.01])
    top_centre = (
        data.geom_xpos[info.board_geom_id]
        + data.geom_xmat[info.board_geom_id].reshape(3, 3)[:, 2] * half[2]
    )
    np.testing.assert_allclose(top_centre, [0.5, 0.0, 0.02], atol=1e-12)
    np.testing.assert_allclose(info.board_normal, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(info.board_to_base(np.array([0.1, -0.2, 0.0])), [0.6, -0.2, 0.02])


def test_tilted_board_pose_and_frame_helpers() -> None:
    normal = np.array([-math.sin(0.3), 0.0, math.cos(0.3)])
    R = board_rotation_from_normal(normal)
    config = SceneConfig(board_center=(0.45, 0.1, 0.15), board_rotation=R)
    model, info = build_scene(config)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    Rm = np.array(R)
    np.testing.assert_allclose(Rm.T @ Rm, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Rm[:, 2], normal, atol=1e-12)
    np.testing.assert_allclose(data.geom_xmat[info.board_geom_id].reshape(3, 3), Rm, atol=1e-9)
    for geom in (info.board_geom_id, info.contact_geom_id):
        assert data.geom_xmat[geom].reshape(3, 3)[:, 2] @ normal == pytest.approx(1.0)
    p = np.array([0.05, -0.1, 0.0])
    np.testing.assert_allclose(info.base_to_board(info.board_to_base(p)), p, atol=1e-12)
    # The box's top face lies in the plane through board_center with that normal.
    top = data.geom_xpos[info.board_geom_id] + normal * model.geom_size[info.board_geom_id][2]
    np.testing.assert_allclose(top, [0.45, 0.1, 0.15], atol=1e-12)


# ------------------------------------------------------------------------------ same robot


def test_tool_pose_matches_pinocchio(scene, robot) -> None:
    model, info = scene
    data = mujoco.MjData(model)
    for q in _random_configurations(robot, 20):
        data.qpos[list(info.qpos_adr)] = q
        mujoco.mj_kinematics(model, data)
        pose = robot.tool_pose(q)
        np.testing.assert_allclose(data.site_xpos[info.tool_site_id], pose.translation, atol=1e-9)
        np.testing.assert_allclose(
            data.site_xmat[info.tool_site_id].reshape(3, 3), pose.rotation, atol=1e-9
        )


def test_mass_matrix_and_gravity_match_pinocchio(scene, robot) -> None:
    model, info = scene
    data = mujoco.MjData(model)
    M = np.zeros((model.nv, model.nv))
    dofs = list(info.dof_adr)
    for q in _random_configurations(robot, 20, seed=11):
        data.qpos[list(info.qpos_adr)] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        M_rigid = M[np.ix_(dofs, dofs)] - np.diag(info.joint_armature)
        np.testing.assert_allclose(M_rigid, robot.mass_matrix(q), atol=1e-10, rtol=0)
        np.testing.assert_allclose(data.qfrc_bias[dofs], robot.gravity(q), atol=1e-9, rtol=0)


def test_the_scene_carries_each_robots_own_links(scene, robot) -> None:
    """The FR3's arm links are Franka's FR3 table (not the Panda's), the hand is the same."""
    model, info = scene
    panda = robot_description("panda")
    masses = {link.link: link.mass_kg for link in FR3_INERTIALS}
    for i in range(1, 8):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"panda_link{i}")
        if info.config.robot == "fr3":
            assert model.body_mass[body] == pytest.approx(masses[f"panda_link{i}"], rel=1e-12)
        else:
            link = ET.parse(panda.source_urdf_path).getroot().find(
                f"link[@name='panda_link{i}']/inertial/mass")
            assert link is not None
            assert model.body_mass[body] == pytest.approx(float(link.get("value", "nan")))
    hand = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_hand")
    assert model.body_mass[hand] == pytest.approx(0.73)
    np.testing.assert_allclose(robot.q_home, robot_description(info.config.robot).q_home)


def test_other_pad_geometry_is_followed(robot) -> None:
    pad = PadGeometry(radius_m=0.03, thickness_m=0.01, mass_kg=0.2, offset_m=0.115)
    model, info = build_scene(SceneConfig(pad=pad, robot_meshes=False, robot=robot.name))
    other = RobotModel(pad=pad, robot=robot.name)
    data = mujoco.MjData(model)
    M = np.zeros((7, 7))
    for q in _random_configurations(robot, 3, seed=3):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        np.testing.assert_allclose(
            M - np.diag(info.joint_armature), other.mass_matrix(q), atol=1e-10
        )
        np.testing.assert_allclose(
            data.site_xpos[info.tool_site_id], other.tool_pose(q).translation, atol=1e-9
        )
        np.testing.assert_allclose(data.qfrc_bias, other.gravity(q), atol=1e-9)


# ------------------------------------------------------------------------------ perturbation


def test_perturbation_scales_masses_and_adds_friction(scene) -> None:
    nominal, _ = scene
    friction = (1.0, 0.5, 0.5, 0.5, 0.2, 0.2, 0.1)
    config = SceneConfig(perturbation=Perturbation(mass_scale=1.2, frictionloss=friction),
                         robot=scene[1].config.robot)
    model, info = build_scene(config)
    assert info.perturbed
    for name in ROBOT_BODIES:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        assert model.body_mass[b] == pytest.approx(1.2 * nominal.body_mass[b], rel=1e-12)
        np.testing.assert_allclose(model.body_inertia[b], 1.2 * nominal.body_inertia[b], rtol=1e-9)
        np.testing.assert_allclose(model.body_ipos[b], nominal.body_ipos[b], atol=1e-12)
    # The pad (the tool) and the fixed base are not scaled.
    assert model.body_mass[info.pad_body_id] == nominal.body_mass[info.pad_body_id]
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_link0")
    assert model.body_mass[base] == nominal.body_mass[base]
    np.testing.assert_allclose(model.dof_frictionloss[list(info.dof_adr)], friction)
    np.testing.assert_allclose(info.joint_frictionloss, friction)
    # Gravity torques of the moving links scale too: they are no longer the controller's.
    data_n, data_p = mujoco.MjData(nominal), mujoco.MjData(model)
    q = np.array([0.1, -0.4, 0.2, -2.2, 0.1, 1.7, 0.5])
    for m, d in ((nominal, data_n), (model, data_p)):
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
    assert np.abs(data_p.qfrc_bias[1] / data_n.qfrc_bias[1] - 1.2) < 0.02


def test_nominal_perturbation_is_inactive() -> None:
    assert not Perturbation().active
    assert Perturbation(mass_scale=0.9).active
    assert Perturbation(frictionloss=(0.0,) * 6 + (0.1,)).active


# ------------------------------------------------------------------------------ ink


def test_default_ink_area_is_the_wiping_annulus() -> None:
    config = SceneConfig()
    area = config.effective_ink_area()
    assert area.r_inner == pytest.approx(0.1 - config.pad.radius_m)
    assert area.r_outer == pytest.approx(0.1 + config.pad.radius_m)
    grid = config.make_ink_grid()
    expected = math.pi * (area.r_outer**2 - area.r_inner**2) / config.ink_cell_m**2
    assert grid.n_cells == pytest.approx(expected, rel=0.03)
    centres = grid.cell_centers()
    r = np.hypot(centres[:, 0], centres[:, 1])
    assert np.all((r >= area.r_inner) & (r <= area.r_outer))


def test_wiping_annulus_helper() -> None:
    area = wiping_annulus((0.05, -0.02), rho=0.12, pad_radius=0.03)
    assert area.center == (0.05, -0.02)
    assert (area.r_inner, area.r_outer) == pytest.approx((0.09, 0.15))
    assert area.x_min == pytest.approx(-0.10) and area.y_max == pytest.approx(0.13)
    assert wiping_annulus(rho=0.01, pad_radius=0.03).r_inner == 0.0


def test_ink_is_wiped_only_under_a_pressing_pad() -> None:
    grid = InkGrid(InkArea.rectangle(-0.1, 0.1, -0.1, 0.1), 0.005, 0.025, force_threshold_n=1.0)
    assert grid.n_cells == 40 * 40
    assert grid.update(0.0, 0.0, 0.99) == 0
    assert grid.coverage == 0.0
    n = grid.update(0.01, -0.02, 1.0)
    centres = grid.cell_centers()
    under = np.hypot(centres[:, 0] - 0.01, centres[:, 1] + 0.02) <= 0.025
    assert n == int(under.sum()) > 0
    wiped = grid.wiped[grid.inked]
    np.testing.assert_array_equal(wiped, under)
    assert grid.coverage == pytest.approx(under.sum() / grid.n_cells)
    # The same place again wipes nothing new; reset puts the ink back.
    assert grid.update(0.01, -0.02, 5.0) == 0
    grid.reset()
    assert grid.coverage == 0.0 and not grid.wiped.any()


def test_ink_sweep_matches_brute_force() -> None:
    grid = InkGrid(InkArea.rectangle(-0.1, 0.1, -0.05, 0.05), 0.005, 0.02)
    centres = grid.cell_centers()
    expected = np.zeros(len(centres), dtype=bool)
    rng = np.random.default_rng(5)
    # A wavy stroke sampled every ~0.1 mm (a 0.1 m/s wipe at 1 kHz), partly off the inked area.
    xs = np.linspace(-0.13, 0.12, 2500)
    ys = 0.03 * np.sin(40 * xs) + 1e-4 * rng.standard_normal(xs.size)
    total = 0
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        total += grid.update(x, y, 10.0)
        expected |= np.hypot(centres[:, 0] - x, centres[:, 1] - y) <= 0.02
    np.testing.assert_array_equal(grid.wiped[grid.inked], expected)
    assert total == grid.n_wiped == int(expected.sum())
    assert 0.3 < grid.coverage < 1.0


def test_ink_records_when_each_cell_was_first_wiped() -> None:
    grid = InkGrid(wiping_annulus((0.0, 0.0), 0.1, 0.025), 0.005, 0.025)
    centres = grid.cell_centers()
    assert np.all(np.isnan(grid.first_wiped_t()))
    # A brute-force record along a stroke sampled every 1 ms (0.1 m/s), the second half
    # retracing the first: a retraced cell keeps its first time.
    xs = np.concatenate([np.linspace(-0.12, 0.12, 2400), np.linspace(0.12, -0.12, 2400)])
    ys = np.full(xs.size, 0.1)
    expected = np.full(len(centres), np.nan)
    for k, (x, y) in enumerate(zip(xs.tolist(), ys.tolist(), strict=True)):
        t = 1e-3 * k
        grid.update(x, y, 10.0, t)
        new = np.isnan(expected) & (np.hypot(centres[:, 0] - x, centres[:, 1] - y) <= 0.025)
        expected[new] = t
    np.testing.assert_array_equal(grid.first_wiped_t(), expected)
    assert np.count_nonzero(~np.isnan(expected)) == grid.n_wiped > 0
    assert np.nanmax(expected) < 2.4  # nothing stamped by the retracing half
    grid.reset()
    assert np.all(np.isnan(grid.first_wiped_t()))


def test_ink_area_outside_the_annulus_is_clean() -> None:
    area = InkArea.annulus((0.0, 0.0), 0.05, 0.08)
    grid = InkGrid(area, 0.005, 0.01)
    assert grid.update(0.0, 0.0, 10.0) == 0  # the hole of the annulus carries no ink
    assert grid.update(0.065, 0.0, 10.0) > 0


# ------------------------------------------------------------------------------ validation


BAD_CONFIGS = [
    ("board_center", {"board_center": (0.5, 0.0)}),
    ("board_center", {"board_center": (0.5, float("nan"), 0.0)}),
    ("board_rotation", {"board_rotation": ((1, 0, 0), (0, 2, 0), (0, 0, 1))}),
    ("board_rotation", {"board_rotation": ((1, 0, 0), (0, 1, 0), (0, 0, -1))}),
    ("board_size", {"board_size": (0.6, -0.8, 0.02)}),
    ("board_friction", {"board_friction": 0.0}),
    ("board_collision", {"board_collision": "mesh"}),
    ("tangential_stiffness_n_per_m", {"tangential_stiffness_n_per_m": 0.0}),
    ("tangential_damping_ns_per_m", {"tangential_damping_ns_per_m": 0.0}),
    ("torsional_friction", {"torsional_friction": "yes"}),
    ("contact_solref", {"contact_solref": (0.0005, 1.0)}),
    ("contact_solref", {"contact_solref": (0.02, -1.0)}),
    ("contact_solimp", {"contact_solimp": (0.95, 0.9, 0.001, 0.5, 2.0)}),
    ("contact_solimp", {"contact_solimp": (0.9, 1.0, 0.001, 0.5, 2.0)}),
    ("contact_solimp", {"contact_solimp": (0.9, 0.95, 0.001)}),
    ("substeps", {"substeps": 0}),
    ("substeps", {"substeps": 1.5}),
    ("integrator", {"integrator": "verlet"}),
    ("joint_damping", {"joint_damping": (0.1,) * 6}),
    ("joint_damping", {"joint_damping": (0.1,) * 6 + (-0.1,)}),
    ("joint_armature", {"joint_armature": (0.01,) * 6 + (float("inf"),)}),
    ("ink_cell_m", {"ink_cell_m": 0.0}),
    ("ink_cell_m", {"ink_cell_m": 0.05}),
    ("ink_area", {"ink_area": InkArea.rectangle(-0.2, 0.4, -0.1, 0.1)}),
    ("ink_area", {"ink_area": "square"}),
    ("wipe_force_threshold_n", {"wipe_force_threshold_n": -1.0}),
    ("perturbation", {"perturbation": 1.1}),
    ("pad", {"pad": 0.025}),
]


@pytest.mark.parametrize(("field", "kwargs"), BAD_CONFIGS, ids=[f for f, _ in BAD_CONFIGS])
def test_bad_scene_config_names_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(QpwipeValueError, match=rf"SceneConfig\.{field}"):
        SceneConfig(**kwargs)


@pytest.mark.parametrize(
    ("field", "build"),
    [
        ("Perturbation.mass_scale", lambda: Perturbation(mass_scale=0.0)),
        ("Perturbation.frictionloss", lambda: Perturbation(frictionloss=(0.1,) * 6 + (-1.0,))),
        ("Perturbation.frictionloss", lambda: Perturbation(frictionloss=(0.1,) * 3)),
        ("InkArea.x_min", lambda: InkArea.rectangle(0.1, 0.0, 0.0, 0.1)),
        ("InkArea.r_outer", lambda: InkArea.annulus((0.0, 0.0), 0.1, 0.05)),
        ("InkGrid.cell_m", lambda: InkGrid(InkArea.rectangle(0, 1, 0, 1), -1.0, 0.02)),
        ("wiping_annulus.rho", lambda: wiping_annulus(rho=0.0)),
        ("normal", lambda: board_rotation_from_normal((0.0, 0.0, 0.0))),
    ],
)
def test_bad_helper_values_name_the_field(field: str, build) -> None:
    with pytest.raises(QpwipeValueError, match=field.replace(".", r"\.")):
        build()


def test_valid_configs_are_normalised() -> None:
    config = SceneConfig(board_center=[0.4, 0.1, 0.0], joint_damping=np.full(7, 0.3), substeps=1)
    assert config.board_center == (0.4, 0.1, 0.0)
    assert config.joint_damping == (0.3,) * 7
    assert config.timestep_s == 1e-3
    hash(config)  # frozen and hashable once normalised
