"""The model terms one control cycle needs, computed once per cycle into preallocated arrays."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from numba import carray, farray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic
from numpy.typing import NDArray

from qpwipe._compiled import A1, A2, F1, IR1, R1, Layout, compiled, void
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import RobotModel

N = 7
"""Joints (the QP's joint accelerations)."""

TERMS = Layout(
    ("M", (N, N)), ("h", (N,)), ("g", (N,)), ("J", (6, N)), ("drift", (6,)), ("twist", (6,)),
    ("position", (3,)), ("rotation", (3, 3)), ("frame_rotation", (3, 3)),
    ("frame_translation", (3,)),
)
""":class:`~qpwipe.robot.dynamics.DynamicsTerms`' arrays; the last two are constants, the tool
frame's placement in its parent joint's frame."""
_T_M, _T_H, _T_G, _T_J, _T_DRIFT, _T_TWIST, _T_POS, _T_ROT, _T_FROT, _T_FPOS = (
    TERMS.offsets.values()
)
_TERMS_SIZE = TERMS.size


@njit(cache=True, nogil=True, inline="always")
def terms_views(terms: np.ndarray) -> tuple[np.ndarray, ...]:  # pragma: no cover - compiled
    """The TERMS buffer's arrays: M, h, g, J, drift, twist, position, rotation."""
    return (
        terms[_T_M:_T_M + N * N].reshape((N, N)),
        terms[_T_H:_T_H + N],
        terms[_T_G:_T_G + N],
        terms[_T_J:_T_J + 6 * N].reshape((6, N)),
        terms[_T_DRIFT:_T_DRIFT + 6],
        terms[_T_TWIST:_T_TWIST + 6],
        terms[_T_POS:_T_POS + 3],
        terms[_T_ROT:_T_ROT + 9].reshape((3, 3)),
    )



@intrinsic
def _pointer(typingctx, address):  # type: ignore[no-untyped-def]  # pragma: no cover
    """An int64 address as numba's ``void*`` (for :func:`numba.carray`)."""
    if not isinstance(address, types.Integer):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(address), codegen


_address: Any = _pointer
""":func:`_pointer` as the type checker may call it (numba's intrinsic takes its typing context
itself)."""


@njit(cache=True, nogil=True, inline="always")
def pinocchio_arrays(addresses: np.ndarray) -> tuple[np.ndarray, ...]:  # pragma: no cover
    """Pinocchio's data after ``computeAllTerms`` as arrays over its own memory, from
    :attr:`DynamicsTerms.pinocchio_addresses`: M (upper triangle), nle, g, the joint Jacobians
    (WORLD), and the tool's parent joint's rotation and translation in the base frame and its
    local spatial velocity and acceleration (Eigen's column-major storage). One argument where
    eight arrays cost numba's dispatcher about 0.5 µs a call."""
    f8 = np.float64
    return (
        farray(_address(addresses[0]), (N, N), f8),
        carray(_address(addresses[1]), (N,), f8),
        carray(_address(addresses[2]), (N,), f8),
        farray(_address(addresses[3]), (6, N), f8),
        farray(_address(addresses[4]), (3, 3), f8),
        carray(_address(addresses[5]), (3,), f8),
        carray(_address(addresses[6]), (6,), f8),
        carray(_address(addresses[7]), (6,), f8),
    )


# Pinocchio's data after computeAllTerms: M (upper triangle), nle, g, the joint Jacobians
# (WORLD), and the tool's parent joint's placement (rotation, translation) and local spatial
# velocity and acceleration, as views of Pinocchio's memory (any layout).
PINOCCHIO_TYPES = (A2, A1, A1, A2, A2, A1, A1, A1)


@njit(cache=True, nogil=True, inline="always")
def frame_terms_from_addresses(
    addresses: np.ndarray, dq: np.ndarray, terms: np.ndarray
) -> None:  # pragma: no cover - compiled
    """:func:`frame_terms_inline` on Pinocchio's arrays at ``addresses``
    (:attr:`DynamicsTerms.pinocchio_addresses`), inlined where it is called (the controller's
    compiled assembly, :func:`qpwipe.control.assembly.assemble`)."""
    M_upper, nle, grav, J_world, oR_joint, op_joint, v_joint, a_joint = (
        pinocchio_arrays(addresses)
    )
    frame_terms_inline(M_upper, nle, grav, J_world, oR_joint, op_joint, v_joint, a_joint, dq,
                       terms)


@njit(cache=True, nogil=True, inline="always")
def frame_terms_inline(
    M_upper: np.ndarray, nle: np.ndarray, grav: np.ndarray, J_world: np.ndarray,
    oR_joint: np.ndarray, op_joint: np.ndarray, v_joint: np.ndarray, a_joint: np.ndarray,
    dq: np.ndarray, terms: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The body of :func:`frame_terms`, inlined where it is called (also by the impedance
    baseline's compiled cycle, which passes Pinocchio's arrays as views)."""
    M, h, g, J, drift, twist, position, rotation = terms_views(terms)
    jR_frame = terms[_T_FROT:_T_FROT + 9].reshape((3, 3))
    jp_frame = terms[_T_FPOS:_T_FPOS + 3]
    n = N
    for i in range(n):
        for j in range(i, n):
            M[i, j] = M_upper[i, j]
            M[j, i] = M_upper[i, j]
        h[i] = nle[i]
        g[i] = grav[i]
    for i in range(3):
        for j in range(3):
            rotation[i, j] = (oR_joint[i, 0] * jR_frame[0, j] + oR_joint[i, 1] * jR_frame[1, j]
                              + oR_joint[i, 2] * jR_frame[2, j])
        position[i] = op_joint[i] + (oR_joint[i, 0] * jp_frame[0] + oR_joint[i, 1] * jp_frame[1]
                                     + oR_joint[i, 2] * jp_frame[2])
    p0, p1, p2 = position[0], position[1], position[2]
    for k in range(n):
        w0, w1, w2 = J_world[3, k], J_world[4, k], J_world[5, k]
        J[0, k] = J_world[0, k] + (w1 * p2 - w2 * p1)
        J[1, k] = J_world[1, k] + (w2 * p0 - w0 * p2)
        J[2, k] = J_world[2, k] + (w0 * p1 - w1 * p0)
        J[3, k] = w0
        J[4, k] = w1
        J[5, k] = w2
    for r in range(6):
        s = 0.0
        for k in range(n):
            s += J[r, k] * dq[k]
        twist[r] = s
    # classical acceleration of the tool origin, in the joint frame, then rotated to the base
    r0, r1, r2 = jp_frame[0], jp_frame[1], jp_frame[2]
    v0, v1, v2 = v_joint[0], v_joint[1], v_joint[2]
    w0, w1, w2 = v_joint[3], v_joint[4], v_joint[5]
    a0, a1, a2 = a_joint[0], a_joint[1], a_joint[2]
    al0, al1, al2 = a_joint[3], a_joint[4], a_joint[5]
    vf0 = v0 + (w1 * r2 - w2 * r1)
    vf1 = v1 + (w2 * r0 - w0 * r2)
    vf2 = v2 + (w0 * r1 - w1 * r0)
    c0 = a0 + (al1 * r2 - al2 * r1) + (w1 * vf2 - w2 * vf1)
    c1 = a1 + (al2 * r0 - al0 * r2) + (w2 * vf0 - w0 * vf2)
    c2 = a2 + (al0 * r1 - al1 * r0) + (w0 * vf1 - w1 * vf0)
    for i in range(3):
        drift[i] = oR_joint[i, 0] * c0 + oR_joint[i, 1] * c1 + oR_joint[i, 2] * c2
        drift[3 + i] = oR_joint[i, 0] * al0 + oR_joint[i, 1] * al1 + oR_joint[i, 2] * al2


@compiled(void(IR1, R1, F1))
def frame_terms(
    addresses: np.ndarray, dq: np.ndarray, terms: np.ndarray
) -> None:  # pragma: no cover - compiled
    """The tool terms of :class:`~qpwipe.robot.dynamics.DynamicsTerms` (``terms``, TERMS) from
    Pinocchio's data after ``computeAllTerms`` (``addresses``, see :func:`pinocchio_arrays`;
    ``computeAllTerms`` leaves the joint kinematics at zero joint acceleration):

    * ``M`` symmetric from its upper triangle, ``h``, ``g`` copied;
    * tool pose ``oMf = oMi * iMf`` from the parent joint's placement (``oR_joint``,
      ``op_joint``) and the frame's fixed placement in it (TERMS' ``frame_rotation``,
      ``frame_translation``);
    * ``J`` at the tool origin, base-frame axes (Pinocchio's LOCAL_WORLD_ALIGNED), from the
      joint Jacobians in the WORLD convention, whose linear part is the velocity of the point
      at the base origin: ``J_lin[:, k] = Jw_lin[:, k] + Jw_ang[:, k] x p``;
    * ``twist = J dq``;
    * ``drift``, the tool's classical acceleration at zero joint acceleration, from the joint's
      local spatial velocity ``(v, w)`` and acceleration ``(a, alpha)``:
      ``oR (a + alpha x r + w x (v + w x r))`` and ``oR alpha``, with ``r`` the frame's
      translation.
    """
    if addresses.shape[0] != 8 or dq.shape[0] != N or terms.shape[0] != _TERMS_SIZE:
        raise ValueError("frame_terms needs the 8 addresses, dq of shape (7,) and a TERMS buffer")
    frame_terms_from_addresses(addresses, dq, terms)




class DynamicsTerms:
    """Rigid-body terms of the arm at ``(q, dq)``, all in the base frame.

    Attributes (overwritten by :meth:`update`):
        M: Joint-space mass matrix [kg m^2] (7, 7), symmetric.
        h: Nonlinear effects C(q, dq) dq + g(q) [N m] (7,).
        g: Gravity torque g(q) [N m] (7,).
        J: Tool-frame Jacobian (6, 7), rows [linear; angular], base-frame axes, linear part for
            the tool origin (Pinocchio's LOCAL_WORLD_ALIGNED).
        drift: dJ/dt dq (6,): the tool's classical acceleration at zero joint acceleration
            [m/s^2; rad/s^2], base frame.
        position: Tool origin in the base frame [m] (3,).
        rotation: Tool orientation, base frame (3, 3).
        twist: Tool velocity [m/s; rad/s] (6,), base frame.

    Constant attributes: ``frame_rotation`` (3, 3) and ``frame_translation`` [m] (3,), the
    tool frame's placement in its parent joint's frame.
    """

    M: NDArray[np.float64]
    h: NDArray[np.float64]
    g: NDArray[np.float64]
    J: NDArray[np.float64]
    drift: NDArray[np.float64]
    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    twist: NDArray[np.float64]
    frame_rotation: NDArray[np.float64]
    frame_translation: NDArray[np.float64]

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.model
        """Pinocchio's model these terms are computed with."""
        self.data = robot.model.createData()
        """Pinocchio's data: :meth:`update` runs ``computeAllTerms`` on it."""
        self._tool = robot.tool_frame_id
        if robot.nv != N:
            raise QpwipeValueError(
                f"DynamicsTerms needs a {N}-DoF arm, got nv={robot.nv}"
            )
        # All the arrays are views of one buffer (the compiled functions take the buffer); the
        # last two, the tool frame's placement in its parent joint, are constant.
        self.buffer = np.zeros(TERMS.size)
        for name, view in TERMS.views(self.buffer).items():
            setattr(self, name, view)
        self.rotation[:] = np.eye(3)
        frame = robot.model.frames[self._tool]
        self.frame_rotation[:] = frame.placement.rotation
        self.frame_translation[:] = frame.placement.translation
        # Views of Pinocchio's own arrays (they keep their memory for the data's lifetime), so
        # that one compiled call computes the tool terms from them each cycle.
        data = self.data
        joint = frame.parentJoint
        self.pinocchio_views: tuple[NDArray[np.float64], ...] = (
            data.M, data.nle, data.g, data.J, data.oMi[joint].rotation,
            data.oMi[joint].translation, data.v[joint].vector, data.a[joint].vector,
        )
        """Pinocchio's arrays the tool terms are computed from: M (upper triangle), nle, g,
        the joint Jacobians (WORLD), the tool's parent joint's rotation and translation in
        the base frame, and its local spatial velocity and acceleration
        (see :func:`frame_terms`)."""
        shapes = ((N, N), (N,), (N,), (6, N), (3, 3), (3,), (6,), (6,))
        for view, shape in zip(self.pinocchio_views, shapes, strict=True):
            if (view.flags.owndata or view.dtype != np.float64 or view.shape != shape
                    or not view.flags.f_contiguous):
                raise RuntimeError(  # pragma: no cover - a Pinocchio binding that differs
                    "this Pinocchio build does not return its data arrays (data.M, data.oMi[i], "
                    "data.v[i]...) as column-major float64 views of its own memory; qpwipe "
                    "needs the views that Pinocchio >= 3 returns"
                )
        self.pinocchio_addresses = np.array(
            [view.ctypes.data for view in self.pinocchio_views], dtype=np.int64
        )
        """The addresses of :attr:`pinocchio_views`' memory, which the compiled functions read
        (:func:`pinocchio_arrays`); valid as long as :attr:`data` lives."""
        self.pinocchio_addresses.setflags(write=False)

    def update(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> None:
        """Recompute every term at joint positions ``q`` [rad] and velocities ``dq`` [rad/s]."""
        # One pass: M (upper triangle), nle, g, joint Jacobians, kinematics at (q, dq) with zero
        # acceleration (so the tool's acceleration is the drift dJ dq); then the tool terms.
        pin.computeAllTerms(self.model, self.data, q, dq)
        frame_terms(self.pinocchio_addresses, dq, self.buffer)
