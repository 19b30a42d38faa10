"""The simulated wiping scene built in MuJoCo: the arm of :mod:`qpwipe.robot.model` (the FR3 or
the Panda, ``SceneConfig.robot``), a wiping pad and a whiteboard (its settings:
:mod:`qpwipe.backends.mujoco.config`; the ink on the board: :mod:`qpwipe.backends.mujoco.ink`).

The scene is built in code with :class:`mujoco.MjSpec` from the *same* robot description the
controller's Pinocchio model loads (:meth:`qpwipe.robot.description.RobotDescription.urdf_text`,
edited for MuJoCo by ``mujoco_urdf_text``), so the simulated robot and the controller's model
are the same robot (see ``tests/test_scene.py``, which checks the tool pose, the mass matrix and
gravity against :class:`qpwipe.robot.model.RobotModel`, for both robots).

Frames used throughout:

* **base**: the robot's base frame (``panda_link0``), placed at the world origin; gravity is
  ``-9.81 m/s^2`` along base z. MuJoCo's world frame *is* the base frame.
* **board**: origin at the centre of the whiteboard's top (writing) face, z along the outward
  surface normal, x and y along the board's edges (``board_size[0]`` along x).
* **tool**: the centre of the pad's contact face, axes of the flange (``panda_link8``): z points
  out of the flange, into the board while wiping. It is :data:`qpwipe.robot.model.TOOL_FRAME` in
  the controller's model and the MuJoCo site of the same name here.

What :func:`build_scene` does to the URDF:

* drops the visual (DAE) meshes, which MuJoCo cannot read, and keeps the STL collision meshes as
  *visual-only* geoms (``robot_meshes=True``), so a viewer shows the arm;
* keeps every URDF body (``fusestatic`` off), so ``panda_link8`` and ``panda_hand`` stay
  addressable and the pad is placed on ``panda_link8`` exactly like Pinocchio's tool frame;
* deletes the two finger joints (and the URDF's mimic equality), welding the finger bodies to the
  hand at :data:`qpwipe.robot.model.FINGER_POSITION_M`; their masses stay, as in the Pinocchio
  model, which locks them and keeps their inertia;
* sets the 7 arm joints' damping, armature and (for perturbed runs) dry friction, and adds one
  torque motor per arm joint (gear 1, ``ctrlrange = forcerange = +-tau_max`` of the robot's
  limits);
* adds the pad (a solid cylinder, :class:`qpwipe.robot.model.PadGeometry`) on ``panda_link8``,
  coaxial with flange z, its contact face centre at ``pad.offset_m``, with a site named
  :data:`qpwipe.robot.model.TOOL_FRAME` there;
* adds the whiteboard (a box, plus a plane through its surface for the default plane
  collision), one explicit contact pair pad-board, and a MuJoCo ``contact`` sensor that reports
  the net pad-board wrench.

Collision filtering: every geom, the pad and the board included, has ``contype = conaffinity =
0``, so MuJoCo's automatic collision detection tests no pair at all; the pad-board contact comes
from the one explicit ``<pair>`` (frictionless, condim 1: friction is the backend's, see
:class:`~qpwipe.backends.mujoco.config.SceneConfig`). Robot links therefore touch neither each
other nor the board (the controller has to keep them away; a sim that let the elbow rest on the
board would hide that).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.errors import RobotModelError
from qpwipe.robot.description import robot_description
from qpwipe.robot.model import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    FINGER_POSITION_M,
    FLANGE_FRAME,
    TOOL_FRAME,
)

PAD_BODY = "wiping_pad_body"
PAD_GEOM = "wiping_pad"
BOARD_GEOM = "whiteboard"
BOARD_SURFACE_GEOM = "whiteboard_surface"
CONTACT_PAIR = "pad_board"
CONTACT_SENSOR = "pad_board_contact"

ROBOT_BODIES = (
    *(f"panda_link{i}" for i in range(1, 8)),
    "panda_hand",
    "panda_leftfinger",
    "panda_rightfinger",
)
"""The moving robot bodies whose mass and inertia
:attr:`~qpwipe.backends.mujoco.config.Perturbation.mass_scale` scales (the pad, the tool, is not
scaled; ``panda_link0`` is fixed to the world)."""

_INTEGRATORS: dict[str, int] = {  # SceneConfig.integrator -> MuJoCo's enum
    "euler": int(mujoco.mjtIntegrator.mjINT_EULER),
    "rk4": int(mujoco.mjtIntegrator.mjINT_RK4),
    "implicit": int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
    "implicitfast": int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
}


def _readonly(values: Any) -> NDArray[np.float64]:
    array = np.array(values, dtype=np.float64)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True)
class SceneInfo:
    """Indices into the compiled ``MjModel`` and the scene's geometry (arrays are read-only).

    Attributes:
        config: The configuration the scene was built from.
        joint_ids, qpos_adr, dof_adr: MuJoCo ids / qpos addresses / dof addresses of the 7 arm
            joints, in :data:`qpwipe.robot.model.ARM_JOINT_NAMES` order (the controller's order).
        actuator_ids: The 7 torque motors, same order.
        pad_geom_id, board_geom_id: The pad's cylinder and the whiteboard's box.
        contact_geom_id: The geom the pad collides with: the board's surface plane
            (``board_collision="plane"``) or the box itself (``"box"``).
        contact_pair_id: The pad-board contact pair (``MjModel.pair_*``).
        pad_body_id: The body carrying the pad (welded to ``panda_link8``).
        flange_body_id: ``panda_link8``.
        tool_site_id: The site at the contact face centre (:data:`qpwipe.robot.model.TOOL_FRAME`).
        contact_sensor_adr: Start of the pad-board contact sensor in ``MjData.sensordata``:
            ``[found, force(3), torque(3), pos(3)]``, force and torque exerted *by the pad on the
            board*, base frame, at the force-weighted contact centroid ``pos``: the normal
            contact forces only (the backend's friction is not in it).
        tau_max: Actuator torque limits [N m] (the robot's, ``SceneConfig.robot``).
        joint_damping: Viscous damping [N m s/rad] in the sim.
        joint_armature: Armature [kg m^2] in the sim.
        joint_frictionloss: Dry friction [N m] in the sim (from the perturbation).
        board_center: Centre of the board surface, base frame [m].
        board_rotation: Board axes in the base frame (columns x, y, normal).
        board_normal: Outward normal of the board surface, base frame.
        perturbed: True when the sim differs from the controller's nominal model on purpose.
        contact_point_stiffness_n_per_m: Normal stiffness [N/m] of *one* pad-board contact point
            at small depth (impedance ``dmin``), from ``contact_solref``/``contact_solimp`` and
            the pad's inverse weight; a flat face on the board has 3 points with the default
            plane collision, 4 with the box (see
            :data:`~qpwipe.backends.mujoco.config.DEFAULT_CONTACT_SOLREF`).
    """

    config: SceneConfig
    joint_ids: tuple[int, ...]
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    actuator_ids: tuple[int, ...]
    pad_geom_id: int
    board_geom_id: int
    contact_geom_id: int
    contact_pair_id: int
    pad_body_id: int
    flange_body_id: int
    tool_site_id: int
    contact_sensor_adr: int
    tau_max: NDArray[np.float64]
    joint_damping: NDArray[np.float64]
    joint_armature: NDArray[np.float64]
    joint_frictionloss: NDArray[np.float64]
    board_center: NDArray[np.float64]
    board_rotation: NDArray[np.float64]
    board_normal: NDArray[np.float64]
    perturbed: bool
    contact_point_stiffness_n_per_m: float

    def base_to_board(self, p_base: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coordinates in the board frame [m] of a point given in the base frame [m]."""
        return np.asarray(self.board_rotation.T @ (np.asarray(p_base) - self.board_center))

    def board_to_base(self, p_board: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coordinates in the base frame [m] of a point given in the board frame [m]."""
        return np.asarray(self.board_center + self.board_rotation @ np.asarray(p_board))


def _quat_from_matrix(R: NDArray[np.float64]) -> NDArray[np.float64]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).reshape(9))
    return quat


def _rotate(quat: Any, vector: Any) -> NDArray[np.float64]:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(vector, dtype=float), np.asarray(quat, dtype=float))
    return out


def build_spec(config: SceneConfig | None = None) -> mujoco.MjSpec:
    """The scene as an (uncompiled) ``mujoco.MjSpec``, for callers that want to edit it further.

    See the module docstring for what is changed from the URDF.

    Raises:
        RobotModelError: the robot description is missing or lacks the expected joints/links.
    """
    config = config if config is not None else SceneConfig()
    description = robot_description(config.robot)
    urdf_path = f"the {description.name} URDF ({description.source_urdf_path})"
    spec = mujoco.MjSpec.from_string(description.mujoco_urdf_text(config.robot_meshes))
    spec.meshdir = str(description.mesh_dir)
    spec.modelname = "qpwipe_wiping_scene"

    # Options: 1 ms per control cycle split into substeps, gravity -z (Pinocchio's default).
    spec.option.timestep = config.timestep_s
    spec.option.integrator = _INTEGRATORS[config.integrator]
    spec.option.gravity = np.array([0.0, 0.0, -9.81])

    # Lock the fingers: delete the mimic equality and the finger joints, moving each finger body
    # to where the joint at FINGER_POSITION_M would put it.
    for equality in list(spec.equalities):
        if {equality.name1, equality.name2} & set(FINGER_JOINT_NAMES):
            spec.delete(equality)
    for name in FINGER_JOINT_NAMES:
        joint = spec.joint(name)
        if joint is None:
            raise RobotModelError(f"{urdf_path} has no joint named {name!r}")
        body = joint.parent
        body.pos = np.asarray(body.pos) + _rotate(
            body.quat, np.asarray(joint.axis) * FINGER_POSITION_M
        )
        spec.delete(joint)

    # Arm joints: damping, armature, friction.
    perturbation = config.perturbation
    for i, name in enumerate(ARM_JOINT_NAMES):
        joint = spec.joint(name)
        if joint is None:
            raise RobotModelError(f"{urdf_path} has no joint named {name!r}")
        joint.damping = np.array([config.joint_damping[i], 0.0, 0.0])
        joint.armature = config.joint_armature[i]
        joint.frictionloss = perturbation.frictionloss[i]

    # Mass perturbation of the moving robot bodies.
    if perturbation.mass_scale != 1.0:
        s = perturbation.mass_scale
        for name in ROBOT_BODIES:
            body = spec.body(name)
            if body is None:
                raise RobotModelError(f"{urdf_path} has no link named {name!r}")
            body.mass = body.mass * s
            body.inertia = np.asarray(body.inertia) * s
            body.fullinertia = np.asarray(body.fullinertia) * s

    # Robot geoms are visual only: nothing of the robot but the pad collides.
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
        geom.group = 1
        geom.rgba = np.array([0.9, 0.9, 0.92, 1.0])

    # The pad: a solid cylinder coaxial with flange z, contact face centre at pad.offset_m.
    pad = config.pad
    flange = spec.body(FLANGE_FRAME)
    if flange is None:
        raise RobotModelError(f"{urdf_path} has no link named {FLANGE_FRAME!r}")
    pad_body = flange.add_body()
    pad_body.name = PAD_BODY
    pad_body.pos = np.array([0.0, 0.0, pad.center_offset_m])
    pad_body.explicitinertial = True
    pad_body.mass = pad.mass_kg
    pad_body.ipos = np.zeros(3)
    pad_body.inertia = np.diag(pad.inertia_about_center()).copy()
    mu = config.board_friction
    pad_geom = pad_body.add_geom()
    pad_geom.name = PAD_GEOM
    pad_geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    pad_geom.size = np.array([pad.radius_m, 0.5 * pad.thickness_m, 0.0])
    pad_geom.contype = 0  # collides through the explicit pair below only
    pad_geom.conaffinity = 0
    pad_geom.rgba = np.array([0.2, 0.3, 0.8, 1.0])
    tool_site = pad_body.add_site()
    tool_site.name = TOOL_FRAME
    tool_site.pos = np.array([0.0, 0.0, 0.5 * pad.thickness_m])
    tool_site.size = np.array([0.005, 0.005, 0.005])

    # The whiteboard: a box whose top face is centred at board_center.
    R = config.board_rotation_matrix
    size = np.array(config.board_size)
    board = spec.worldbody.add_geom()
    board.name = BOARD_GEOM
    board.type = mujoco.mjtGeom.mjGEOM_BOX
    board.size = 0.5 * size
    board.pos = np.array(config.board_center) - R @ np.array([0.0, 0.0, 0.5 * size[2]])
    board.quat = _quat_from_matrix(R)
    board.contype = 0
    board.conaffinity = 0
    board.rgba = np.array([0.97, 0.97, 0.97, 1.0])
    contact_geom = BOARD_GEOM
    if config.board_collision == "plane":
        surface = spec.worldbody.add_geom()
        surface.name = BOARD_SURFACE_GEOM
        surface.type = mujoco.mjtGeom.mjGEOM_PLANE
        surface.size = np.array([0.5 * size[0], 0.5 * size[1], 0.05])
        surface.pos = np.array(config.board_center)
        surface.quat = _quat_from_matrix(R)
        surface.contype = 0
        surface.conaffinity = 0
        surface.group = 3
        surface.rgba = np.array([0.97, 0.97, 0.97, 0.0])
        contact_geom = BOARD_SURFACE_GEOM

    # The one contact pair of the scene: pad against board.
    pair = spec.add_pair()
    pair.name = CONTACT_PAIR
    pair.geomname1 = PAD_GEOM
    pair.geomname2 = contact_geom
    pair.condim = 1  # frictionless: friction is the backend's (see SceneConfig)
    pair.friction = np.array([mu, mu, 2.0 / 3.0 * mu * pad.radius_m, 0.0, 0.0])  # unused by MuJoCo
    pair.solref = np.array(config.contact_solref)
    pair.solimp = np.array(config.contact_solimp)

    # Torque motors, the robot's torque limits.
    tau_max = description.limits.tau_max
    for i, name in enumerate(ARM_JOINT_NAMES):
        actuator = spec.add_actuator()
        actuator.name = f"motor{i + 1}"
        actuator.target = name
        actuator.trntype = mujoco.mjtTrn.mjTRN_JOINT
        actuator.set_to_motor()
        actuator.gear = np.array([1.0, 0, 0, 0, 0, 0])
        tau = float(tau_max[i])
        actuator.ctrllimited = True
        actuator.ctrlrange = np.array([-tau, tau])
        actuator.forcelimited = True
        actuator.forcerange = np.array([-tau, tau])

    # Net pad-board wrench (force and torque the pad exerts on the board, global frame, at the
    # force-weighted contact centroid): data = found|force|torque|pos, reduce = netforce.
    sensor = spec.add_sensor()
    sensor.name = CONTACT_SENSOR
    sensor.type = mujoco.mjtSensor.mjSENS_CONTACT
    sensor.objtype = mujoco.mjtObj.mjOBJ_GEOM
    sensor.objname = PAD_GEOM
    sensor.reftype = mujoco.mjtObj.mjOBJ_GEOM
    sensor.refname = contact_geom
    found, force, torque, pos = (
        1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND),
        1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE),
        1 << int(mujoco.mjtConDataField.mjCONDATA_TORQUE),
        1 << int(mujoco.mjtConDataField.mjCONDATA_POS),
    )
    sensor.intprm = np.array([found | force | torque | pos, 3, 1] + [0] * (len(sensor.intprm) - 3))
    return spec


def build_scene(config: SceneConfig | None = None) -> tuple[mujoco.MjModel, SceneInfo]:
    """Compile the wiping scene.

    The pad-board contact of the compiled model is frictionless: the friction is applied by
    :class:`qpwipe.backends.mujoco.backend.MujocoBackend` (see
    :class:`~qpwipe.backends.mujoco.config.SceneConfig`).

    Args:
        config: The scene's configuration (defaults:
            :class:`~qpwipe.backends.mujoco.config.SceneConfig`).

    Returns:
        The compiled ``mujoco.MjModel`` and the :class:`SceneInfo` of its ids and geometry.

    Raises:
        RobotModelError: the robot description is missing or does not compile.
    """
    config = config if config is not None else SceneConfig()
    spec = build_spec(config)
    try:
        model = spec.compile()
    except ValueError as exc:  # MuJoCo reports compile errors as ValueError
        raise RobotModelError(f"the wiping scene does not compile: {exc}") from exc

    def obj_id(kind: mujoco.mjtObj, name: str) -> int:
        index = int(mujoco.mj_name2id(model, kind, name))
        if index < 0:
            raise RobotModelError(f"compiled scene has no {kind.name} named {name!r}")
        return index

    joint_ids = tuple(obj_id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in ARM_JOINT_NAMES)
    actuator_ids = tuple(
        obj_id(mujoco.mjtObj.mjOBJ_ACTUATOR, f"motor{i + 1}") for i in range(len(ARM_JOINT_NAMES))
    )
    sensor_id = obj_id(mujoco.mjtObj.mjOBJ_SENSOR, CONTACT_SENSOR)
    R = config.board_rotation_matrix
    pad_body_id = obj_id(mujoco.mjtObj.mjOBJ_BODY, PAD_BODY)
    info = SceneInfo(
        config=config,
        joint_ids=joint_ids,
        qpos_adr=tuple(int(model.jnt_qposadr[j]) for j in joint_ids),
        dof_adr=tuple(int(model.jnt_dofadr[j]) for j in joint_ids),
        actuator_ids=actuator_ids,
        pad_geom_id=obj_id(mujoco.mjtObj.mjOBJ_GEOM, PAD_GEOM),
        board_geom_id=obj_id(mujoco.mjtObj.mjOBJ_GEOM, BOARD_GEOM),
        contact_geom_id=obj_id(
            mujoco.mjtObj.mjOBJ_GEOM,
            BOARD_SURFACE_GEOM if config.board_collision == "plane" else BOARD_GEOM,
        ),
        contact_pair_id=obj_id(mujoco.mjtObj.mjOBJ_PAIR, CONTACT_PAIR),
        pad_body_id=pad_body_id,
        flange_body_id=obj_id(mujoco.mjtObj.mjOBJ_BODY, FLANGE_FRAME),
        tool_site_id=obj_id(mujoco.mjtObj.mjOBJ_SITE, TOOL_FRAME),
        contact_sensor_adr=int(model.sensor_adr[sensor_id]),
        tau_max=_readonly(model.actuator_forcerange[list(actuator_ids), 1]),
        joint_damping=_readonly(config.joint_damping),
        joint_armature=_readonly(config.joint_armature),
        joint_frictionloss=_readonly(config.perturbation.frictionloss),
        board_center=_readonly(config.board_center),
        board_rotation=_readonly(R),
        board_normal=_readonly(R[:, 2]),
        perturbed=config.perturbation.active,
        contact_point_stiffness_n_per_m=_point_stiffness(model, config, pad_body_id),
    )
    return model, info


def _point_stiffness(model: mujoco.MjModel, config: SceneConfig, pad_body_id: int) -> float:
    """Per-point normal contact stiffness [N/m]: ``K imp^2 / ((1 - imp) A)``, imp = dmin."""
    timeconst, dampratio = config.contact_solref
    dmin, dmax = config.contact_solimp[0], config.contact_solimp[1]
    if timeconst > 0.0:
        K = 1.0 / (dmax * dmax * timeconst * timeconst * dampratio * dampratio)
    else:
        K = -timeconst
    inv_weight = float(model.body_invweight0[pad_body_id, 0])
    return K * dmin * dmin / ((1.0 - dmin) * inv_weight)
