"""The settings of the simulated wiping scene and of its force sensor, validated on construction:
:class:`SceneConfig` (board, contact, friction, damping, ink, pad), :class:`Perturbation` (the
simulated robot against the controller's model), with the defaults they use and why; the
force sensor's :class:`ForceSensorConfig` (:mod:`qpwipe.backends.mujoco.sensor_config`) is
re-exported here.

This module does not import MuJoCo, so a scenario file can be read and checked without loading
the simulator; :func:`qpwipe.backends.mujoco.scene.build_scene` turns a :class:`SceneConfig`
into a MuJoCo model. Frames (base, board, tool) as in :mod:`qpwipe.backends.mujoco.scene`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import (
    finite_float,
    finite_matrix,
    finite_vector,
    positive_float,
)
from qpwipe.backends.mujoco.ink import DEFAULT_WIPE_RADIUS_M, InkArea, InkGrid, wiping_annulus
from qpwipe.backends.mujoco.sensor_config import (
    DEFAULT_OBSERVER_GAIN_PER_S,
    ForceSensorConfig,
    SensorMode,
)
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.board_grid import InkMask
from qpwipe.robot.description import DEFAULT_ROBOT, ROBOT_NAMES
from qpwipe.robot.model import PadGeometry

CONTROL_PERIOD_S = 1e-3
"""One control cycle [s]: the simulator advances this much per torque command."""

DEFAULT_JOINT_DAMPING = (0.2, 0.2, 0.2, 0.2, 0.1, 0.1, 0.1)
"""Viscous joint damping [N m s/rad] of the simulated arm, joints 1..7.

Franka's joints have a strongly non-linear friction: Gaz et al. (RA-L 2019, "Dynamic
identification of the Franka Emika Panda robot") fit a sigmoid whose slope near zero velocity is
of the order of 1-2 N m s/rad and which saturates at about 0.3-1.3 N m. The robot compensates its
own friction under FCI torque control (``tau_c = tau_d + tau_f + tau_g``), so the controller only
sees the *residual*: we model it as 10-20 % of that slope, a linear damping that MuJoCo's
``implicitfast`` integrator treats implicitly. The URDF's own value (0.003) is a Gazebo placeholder.
"""

DEFAULT_JOINT_ARMATURE = (0.03, 0.03, 0.03, 0.03, 0.005, 0.005, 0.005)
"""Armature (reflected rotor inertia) [kg m^2] added to each joint's diagonal of M, joints 1..7.

The harmonic-drive motors' rotor inertia reflected to the link side is of the order of
0.1 kg m^2 on the large joints (MuJoCo Menagerie's position-controlled Panda uses 0.1 on every
joint), but Franka's joint-torque feedback hides most of it: with a torque loop of gain K_T the
link side sees about B/(1+K_T) (Albu-Schäffer et al., IJRR 2007, for the DLR/KUKA LWR, K_T of
5-10). We keep that residual: 0.03 on joints 1-4 (2-6 % of their diagonal of M at home) and
0.005 on the wrist (about 10 % of M[4,4] and M[5,5], but 75 % of the light M[6,6] of
0.0067 kg m^2: joint 7 is where a controller that ignores armature is most wrong). The
controller's Pinocchio model has no armature: this is a deliberate, known model error (read it from
:attr:`~qpwipe.backends.mujoco.scene.SceneInfo.joint_armature` to compensate it).
"""

DEFAULT_CONTACT_SOLREF = (0.2, 0.25)
"""MuJoCo ``solref`` (time constant [s], damping ratio) of the pad-board contact (normal direction).

MuJoCo's two numbers are mass-normalised; what they mean here, with the constant impedance
``imp = 0.9`` of :data:`DEFAULT_CONTACT_SOLIMP`, is a spring and a damper per contact point:

    k_point = K imp^2 / ((1 - imp) A)  [N/m],   K = 1 / (dmax^2 timeconst^2 dampratio^2),
    c_point / k_point = 2 timeconst dampratio^2  [s],

with ``A`` the pad body's translational inverse weight (``MjModel.body_invweight0``, 0.39 1/kg).
With the default plane collision a flat pad face gets 3 contact points on its rim, so the pad's
normal stiffness is ``3 k_point`` = 3.1e4 N/m (10 N of pressing force sinks the pad 0.32 mm into
the board; ``tests/test_mujoco_backend.py`` measures it): that of a 2 cm felt pad (E A / h with
E about 0.3 MPa), stiff but not rigid. The damping, ``c = 0.025 s * k`` = 780 N s/m, is about
critical for the arm's ~6 kg effective mass along the board normal at the pad (a 5 cm/s approach
overshoots a 10 N press by under 5 N). ``(0.05, 1)`` gives the same stiffness but 4 times the
damping, ``(0.02, 1)`` (MuJoCo's default time constant) 6 times the stiffness.

Why not stiffer: the pad is a rigid cylinder, so once it tilts by more than (depth / radius) it
rests on a single rim point whose lever arm rocks it; a real felt pad conforms instead. At
0.32 mm depth the face stays fully loaded up to 13 mrad of tilt; at 1.7e5 N/m only up to 2 mrad,
and a sliding pad rattles from rim to rim. A tilted pad touching with its rim only is softer (one
point). :attr:`~qpwipe.backends.mujoco.scene.SceneInfo.contact_point_stiffness_n_per_m` gives
``k_point``. The time constant must be >= 2 * timestep.
"""

DEFAULT_TANGENTIAL_STIFFNESS = 3.0e4
"""Pre-sliding (stick) stiffness [N/m] of the pad's friction, per unit of tangential displacement.

Friction is not left to MuJoCo (see :class:`SceneConfig`): the backend applies an elasto-plastic
Coulomb model, a tangential spring anchored where the pad stuck, saturated at ``mu N`` (the anchor
follows the pad while it slides). 3e4 N/m is the order of the shear stiffness of a 2 cm felt pad
(its normal one, as :data:`DEFAULT_CONTACT_SOLREF`): at the 5 N friction limit of a 10 N press the
pad stretches 0.17 mm before it slides. Applied once per 1 ms cycle, it is stable while
``sqrt(k / m) * 1 ms`` stays well below 1 (m >= 0.9 kg, the smallest tangential effective mass of
the pad over the board: 0.18).
"""

DEFAULT_TANGENTIAL_DAMPING = 200.0
"""Damping [N s/m] of the stick spring (damping ratio about 0.6 for the pad's ~1 kg tangential
effective mass). It must be > 0: the spring is applied explicitly, held over each 1 ms cycle, and
that delay feeds energy into an undamped spring; ``c * 1 ms / m`` = 0.2 stays well inside the
explicit damper's stability bound of 2."""

DEFAULT_CONTACT_SOLIMP = (0.9, 0.9, 0.001, 0.5, 2.0)
"""MuJoCo ``solimp`` (dmin, dmax, width [m], midpoint, power): a constant impedance of 0.9
(``dmin = dmax``), so the contact is linear over the whole depth range (MuJoCo's default rises to
0.95 over 1 mm, stiffening the contact 2.2 times within the felt's working range)."""

Integrator = Literal["implicitfast", "implicit", "euler", "rk4"]
BoardCollision = Literal["plane", "box"]
_INTEGRATOR_NAMES = frozenset(get_args(Integrator))


def board_rotation_from_normal(
    normal: Any, x_hint: Any = (1.0, 0.0, 0.0)
) -> tuple[tuple[float, ...], ...]:
    """Rotation (board axes in the base frame, as columns) whose z axis is ``normal``.

    The board's x axis is ``x_hint`` made orthogonal to the normal (base x by default; base y if
    the hint is parallel to the normal). Pass the result as :attr:`SceneConfig.board_rotation`.
    """
    n = finite_vector("normal", normal, 3)
    norm = float(np.linalg.norm(n))
    if norm < 1e-9:
        raise QpwipeValueError("normal must be a non-zero vector")
    z = n / norm
    hint = finite_vector("x_hint", x_hint, 3)
    x = hint - z * float(hint @ z)
    if np.linalg.norm(x) < 1e-6:
        alt = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = alt - z * float(alt @ z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.column_stack([x, y, z])
    return tuple(tuple(float(v) for v in row) for row in R)


_IDENTITY3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class Perturbation:
    """Differences between the simulated robot and the controller's model, for robustness runs.

    Attributes:
        mass_scale: Factor on the masses and rotational inertias of the moving robot bodies
            (:data:`qpwipe.backends.mujoco.scene.ROBOT_BODIES`: links 1-7, hand, fingers; not
            the pad). 1 = nominal.
        frictionloss: Extra dry (Coulomb) friction per arm joint [N m], joints 1..7.
    """

    mass_scale: float = 1.0
    frictionloss: tuple[float, ...] = (0.0,) * 7

    def __post_init__(self) -> None:
        positive_float("Perturbation.mass_scale", self.mass_scale)
        fl = finite_vector("Perturbation.frictionloss", self.frictionloss, 7)
        if np.any(fl < 0.0):
            raise QpwipeValueError(f"Perturbation.frictionloss must be >= 0, got {fl.tolist()}")
        object.__setattr__(self, "frictionloss", tuple(float(v) for v in fl))

    @property
    def active(self) -> bool:
        """True when the simulated robot differs from the nominal model."""
        return self.mass_scale != 1.0 or any(v > 0.0 for v in self.frictionloss)


@dataclass(frozen=True, slots=True)
class SceneConfig:
    """Everything :func:`~qpwipe.backends.mujoco.scene.build_scene` needs; validated on
    construction.

    Friction is modelled outside MuJoCo's constraint solver. MuJoCo's soft contacts trade the
    normal against the tangential constraint when a contact slides (the regularised friction cone
    pushes the bodies apart, the more the faster they slip): a free pad (or even a sphere)
    sliding at 0.1 m/s under a steady 10 N press bounced, its normal force swinging between 0
    and about twice its mean, with every solref/solimp, cone, impratio, solreffriction, timestep
    and integrator tried; on the arm it rattled from rim to rim with peaks of 100 N and more.
    The pad-board pair is therefore frictionless in MuJoCo (condim 1) and
    :class:`qpwipe.backends.mujoco.backend.MujocoBackend` adds an elasto-plastic Coulomb friction
    at the tool point every cycle (:class:`qpwipe.backends.mujoco.friction.PadFriction`:
    ``board_friction`` times the measured normal force when sliding, a stick spring below it;
    see :data:`DEFAULT_TANGENTIAL_STIFFNESS`). Only that backend applies it: a bare ``MjModel``
    from :func:`~qpwipe.backends.mujoco.scene.build_scene` has a frictionless board.

    Every invalid value raises :class:`~qpwipe.errors.QpwipeValueError` naming the field
    (``SceneConfig.<field>``).

    Attributes:
        board_center: Centre of the board's top (writing) face, base frame [m]. The default puts
            a horizontal board on a table in front of the robot, surface at z = 0.02 m.
        board_rotation: Board axes in the base frame (columns x, y, z = outward normal), a proper
            rotation matrix (rows as tuples). See :func:`board_rotation_from_normal`.
        board_size: Board extent along board x, board y and its thickness [m].
        board_friction: Sliding friction coefficient pad-board (0.5: felt on melamine).
        board_collision: What the pad collides with. ``"plane"`` (default): a plane through the
            board's surface, which MuJoCo's dedicated plane-cylinder collider handles smoothly
            (3 steady contact points on a flat pad face); the backend only enables it while the
            pad's centre is over the board (see
            :class:`qpwipe.backends.mujoco.backend.MujocoBackend`), so a pad overhanging an edge
            is still fully supported and the board's side faces do not exist. ``"box"``: the
            box itself, exact at the edges, but MuJoCo's general convex cylinder-box collider
            picks its 4 rim contact points from a polygon that jumps between vertex sets from
            step to step: the normal force then jitters by about 0.07 N and the moments by
            0.01 N m from cycle to cycle under a 10 N press (plane: below 0.003 N and 0.001 N m).
        tangential_stiffness_n_per_m: Stick stiffness of the pad's friction [N/m], see
            :data:`DEFAULT_TANGENTIAL_STIFFNESS`.
        tangential_damping_ns_per_m: Stick damping [N s/m], see
            :data:`DEFAULT_TANGENTIAL_DAMPING`.
        torsional_friction: Also resist the pad's spin about the board normal, with the friction
            torque limit of a uniformly loaded disc, ``2/3 mu r_pad N``, and the matching stick
            stiffness and damping (``r_pad^2 / 2`` times the tangential ones).
        contact_solref: MuJoCo ``solref`` of the pad-board contact, see
            :data:`DEFAULT_CONTACT_SOLREF` (both > 0: time constant [s] and damping ratio, with
            time constant >= 2 * timestep; or both < 0: MuJoCo's direct stiffness/damping).
        contact_solimp: MuJoCo ``solimp``, see :data:`DEFAULT_CONTACT_SOLIMP`.
        substeps: Physics steps per 1 ms control cycle; ``timestep_s = 1 ms / substeps``.
        integrator: MuJoCo integrator. ``"implicitfast"`` (default) integrates the joint damping
            implicitly (stable at any damping) for about the cost of Euler, skipping the Coriolis
            derivatives that ``"implicit"`` adds (negligible at wiping speeds).
        joint_damping: Viscous damping per arm joint [N m s/rad], see
            :data:`DEFAULT_JOINT_DAMPING`.
        joint_armature: Armature per arm joint [kg m^2], see :data:`DEFAULT_JOINT_ARMATURE`.
        perturbation: Model perturbation for robustness runs (none by default).
        ink_area: The inked area, board frame; ``None`` = :func:`wiping_annulus` around the
            board centre with ``rho = DEFAULT_WIPE_RADIUS_M`` and the pad's radius.
        ink_mask: The inked cells, board frame, as an
            :class:`~qpwipe.motion.board_grid.InkMask` (any shape of :mod:`qpwipe.motion.ink`
            rasterised, an image...): the ink grid has exactly its cells
            (:meth:`InkGrid.from_mask`), the cells a coverage planner plans over. Its cell
            side must be ``ink_cell_m``; not with ``ink_area``.
        ink_cell_m: Side of an ink cell [m].
        wipe_force_threshold_n: Pressing force [N] from which the pad wipes the ink.
        pad: The pad's geometry (the same object the controller's RobotModel gets).
        robot_meshes: Load the URDF's STL meshes as visual-only geoms (for viewers). They never
            collide and do not change the dynamics.
        robot: The simulated arm, one of :data:`qpwipe.robot.description.ROBOT_NAMES`
            (``"fr3"`` by default, or ``"panda"``): its description (inertials, limits, home)
            is the one the controller's :class:`~qpwipe.robot.model.RobotModel` of the same name
            loads.
    """

    board_center: tuple[float, float, float] = (0.5, 0.0, 0.02)
    board_rotation: tuple[tuple[float, ...], ...] = _IDENTITY3
    board_size: tuple[float, float, float] = (0.6, 0.8, 0.02)
    board_friction: float = 0.5
    board_collision: BoardCollision = "plane"
    tangential_stiffness_n_per_m: float = DEFAULT_TANGENTIAL_STIFFNESS
    tangential_damping_ns_per_m: float = DEFAULT_TANGENTIAL_DAMPING
    torsional_friction: bool = True
    contact_solref: tuple[float, float] = DEFAULT_CONTACT_SOLREF
    contact_solimp: tuple[float, float, float, float, float] = DEFAULT_CONTACT_SOLIMP
    substeps: int = 2
    integrator: Integrator = "implicitfast"
    joint_damping: tuple[float, ...] = DEFAULT_JOINT_DAMPING
    joint_armature: tuple[float, ...] = DEFAULT_JOINT_ARMATURE
    perturbation: Perturbation = field(default_factory=Perturbation)
    ink_area: InkArea | None = None
    ink_mask: InkMask | None = None
    ink_cell_m: float = 0.005
    wipe_force_threshold_n: float = 1.0
    pad: PadGeometry = field(default_factory=PadGeometry)
    robot_meshes: bool = True
    robot: str = DEFAULT_ROBOT

    def __post_init__(self) -> None:
        def setf(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        def vec(name: str, value: object, size: int) -> NDArray[np.float64]:
            return finite_vector(f"SceneConfig.{name}", value, size)

        center = vec("board_center", self.board_center, 3)
        setf("board_center", tuple(float(v) for v in center))
        R = finite_matrix("SceneConfig.board_rotation", self.board_rotation, (3, 3))
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
            raise QpwipeValueError(
                "SceneConfig.board_rotation must be a proper rotation matrix (orthonormal, det +1)"
            )
        U, _, Vt = np.linalg.svd(R)  # re-orthonormalise the accepted matrix
        R = U @ Vt
        setf("board_rotation", tuple(tuple(float(v) for v in row) for row in R))
        size = vec("board_size", self.board_size, 3)
        if np.any(size <= 0.0):
            raise QpwipeValueError(f"SceneConfig.board_size must be > 0, got {size.tolist()}")
        setf("board_size", tuple(float(v) for v in size))
        positive_float("SceneConfig.board_friction", self.board_friction)
        if self.board_collision not in ("plane", "box"):
            raise QpwipeValueError(
                "SceneConfig.board_collision must be 'plane' or 'box', "
                f"got {self.board_collision!r}"
            )
        positive_float(
            "SceneConfig.tangential_stiffness_n_per_m", self.tangential_stiffness_n_per_m
        )
        positive_float("SceneConfig.tangential_damping_ns_per_m", self.tangential_damping_ns_per_m)
        if not isinstance(self.torsional_friction, bool):
            raise QpwipeValueError("SceneConfig.torsional_friction must be a bool")
        if (
            not isinstance(self.substeps, int)
            or isinstance(self.substeps, bool)
            or not 1 <= self.substeps <= 100
        ):
            raise QpwipeValueError(
                f"SceneConfig.substeps must be an integer in [1, 100], got {self.substeps!r}"
            )
        if self.integrator not in _INTEGRATOR_NAMES:
            raise QpwipeValueError(
                f"SceneConfig.integrator must be one of {sorted(_INTEGRATOR_NAMES)}, "
                f"got {self.integrator!r}"
            )
        solref = vec("contact_solref", self.contact_solref, 2)
        if np.all(solref > 0.0):
            if solref[0] < 2.0 * self.timestep_s - 1e-12:
                raise QpwipeValueError(
                    f"SceneConfig.contact_solref[0] (time constant {solref[0]} s) must be >= "
                    f"2 * timestep = {2.0 * self.timestep_s} s, or the contact is unstable"
                )
        elif not np.all(solref < 0.0):
            raise QpwipeValueError(
                "SceneConfig.contact_solref must be both > 0 (time constant, damping ratio) or "
                f"both < 0 (stiffness, damping), got {solref.tolist()}"
            )
        setf("contact_solref", (float(solref[0]), float(solref[1])))
        solimp = vec("contact_solimp", self.contact_solimp, 5)
        dmin, dmax, width, mid, power = solimp
        if not (0.0 < dmin <= dmax < 1.0 and width > 0.0 and 0.0 < mid < 1.0 and power >= 1.0):
            raise QpwipeValueError(
                "SceneConfig.contact_solimp must satisfy 0 < dmin <= dmax < 1, width > 0, "
                f"0 < midpoint < 1, power >= 1; got {solimp.tolist()}"
            )
        setf("contact_solimp", tuple(float(v) for v in solimp))
        for name in ("joint_damping", "joint_armature"):
            values = vec(name, getattr(self, name), 7)
            if np.any(values < 0.0):
                raise QpwipeValueError(f"SceneConfig.{name} must be >= 0, got {values.tolist()}")
            setf(name, tuple(float(v) for v in values))
        if not isinstance(self.perturbation, Perturbation):
            raise QpwipeValueError("SceneConfig.perturbation must be a Perturbation")
        if not isinstance(self.pad, PadGeometry):
            raise QpwipeValueError("SceneConfig.pad must be a qpwipe.robot.model.PadGeometry")
        if self.ink_area is not None and not isinstance(self.ink_area, InkArea):
            raise QpwipeValueError("SceneConfig.ink_area must be an InkArea or None")
        cell = positive_float("SceneConfig.ink_cell_m", self.ink_cell_m)
        if cell > self.pad.radius_m:
            raise QpwipeValueError(
                f"SceneConfig.ink_cell_m ({cell} m) must not exceed the pad radius "
                f"({self.pad.radius_m} m)"
            )
        hx, hy = 0.5 * size[0], 0.5 * size[1]
        tol = 1e-9
        if self.ink_mask is not None:
            _check_ink_mask(self.ink_mask, self.ink_area, cell, hx, hy)
        area = self.effective_ink_area()
        if self.ink_mask is None and (
            area.x_min < -hx - tol
            or area.x_max > hx + tol
            or area.y_min < -hy - tol
            or area.y_max > hy + tol
        ):
            raise QpwipeValueError(
                f"SceneConfig.ink_area ([{area.x_min}, {area.x_max}] x [{area.y_min}, "
                f"{area.y_max}] m, board frame) must lie on the board surface "
                f"([{-hx}, {hx}] x [{-hy}, {hy}] m)"
            )
        threshold = finite_float("SceneConfig.wipe_force_threshold_n", self.wipe_force_threshold_n)
        if threshold < 0.0:
            raise QpwipeValueError(
                f"SceneConfig.wipe_force_threshold_n must be >= 0, got {threshold}"
            )
        if not isinstance(self.robot_meshes, bool):
            raise QpwipeValueError("SceneConfig.robot_meshes must be a bool")
        if self.robot not in ROBOT_NAMES:
            raise QpwipeValueError(
                f"SceneConfig.robot must be one of {list(ROBOT_NAMES)}, got {self.robot!r}"
            )

    @property
    def timestep_s(self) -> float:
        """Physics timestep [s]: one control cycle (1 ms) divided by :attr:`substeps`."""
        return CONTROL_PERIOD_S / self.substeps

    @property
    def board_rotation_matrix(self) -> NDArray[np.float64]:
        """Board axes in the base frame as a (3, 3) array (columns x, y, normal)."""
        return np.array(self.board_rotation, dtype=np.float64)

    def effective_ink_area(self) -> InkArea:
        """The inked area in force: :attr:`ink_area` or the default wiping annulus."""
        if self.ink_area is not None:
            return self.ink_area
        return wiping_annulus((0.0, 0.0), DEFAULT_WIPE_RADIUS_M, self.pad.radius_m)

    def make_ink_grid(self) -> InkGrid:
        """A fresh :class:`InkGrid` for this scene: the cells of :attr:`ink_mask` when there is
        one, else those of :meth:`effective_ink_area`."""
        if self.ink_mask is not None:
            return InkGrid.from_mask(self.ink_mask, self.pad.radius_m,
                                     self.wipe_force_threshold_n)
        return InkGrid(
            self.effective_ink_area(),
            self.ink_cell_m,
            self.pad.radius_m,
            self.wipe_force_threshold_n,
        )


def _check_ink_mask(mask: Any, area: InkArea | None, cell: float, hx: float, hy: float
                    ) -> None:
    """An ink mask of ``cell`` [m] cells, alone, with every inked cell on the board of half
    sides ``hx``, ``hy`` [m]."""
    if not isinstance(mask, InkMask):
        raise QpwipeValueError(f"SceneConfig.ink_mask must be an InkMask or None, got {mask!r}")
    if area is not None:
        raise QpwipeValueError("SceneConfig: give ink_area or ink_mask, not both")
    if mask.n_cells == 0:
        raise QpwipeValueError("SceneConfig.ink_mask has no inked cell")
    if abs(mask.cell_m - cell) > 1e-12:
        raise QpwipeValueError(
            f"SceneConfig.ink_mask's cells ({mask.cell_m} m) must be ink_cell_m ({cell} m)"
        )
    x_min, x_max, y_min, y_max = mask.bounds()
    half = 0.5 * cell
    if (x_min - half < -hx - 1e-9 or x_max + half > hx + 1e-9 or y_min - half < -hy - 1e-9
            or y_max + half > hy + 1e-9):
        raise QpwipeValueError(
            f"SceneConfig.ink_mask: its inked cells span [{x_min - half:.4f}, "
            f"{x_max + half:.4f}] x [{y_min - half:.4f}, {y_max + half:.4f}] m, board frame; "
            f"they must lie on the board surface ([{-hx}, {hx}] x [{-hy}, {hy}] m)"
        )


__all__ = [
    "CONTROL_PERIOD_S", "DEFAULT_CONTACT_SOLIMP", "DEFAULT_CONTACT_SOLREF",
    "DEFAULT_JOINT_ARMATURE", "DEFAULT_JOINT_DAMPING", "DEFAULT_OBSERVER_GAIN_PER_S",
    "DEFAULT_TANGENTIAL_DAMPING", "DEFAULT_TANGENTIAL_STIFFNESS", "ForceSensorConfig",
    "Perturbation", "SceneConfig", "SensorMode", "board_rotation_from_normal",
]
