"""The board, and the paths a behaviour presses along on it.

The *board frame* has its origin at :attr:`Board.surface_point` and its axes the columns of
:attr:`Board.rotation` (in-plane x, in-plane y, the outward normal z): a path on the board has
``z = 0`` there. :class:`BoardPath` shows such a path in the base frame, which is where the
controller's references live. :class:`ScalarPath` makes a whole
:class:`~qpwipe.motion.trajectory.ArcLengthPath` of one scalar ``evaluate_into``, the only
method the 1 kHz path calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, R2, compiled, void
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import ArcLengthPath, TimeLaw

__all__ = [
    "PATH_PLANE_TOLERANCE_M", "Board", "BoardPath", "PlaneOffset", "ScalarPath",
    "board_moved_to", "check_on_board", "path_in_base", "plane_offset", "tilted_board",
]

FloatArray = NDArray[np.float64]

PATH_PLANE_TOLERANCE_M = 1e-3
"""How far [m] a path to press along may leave the board plane (along its normal)."""

_PLANE_SAMPLES = 257
"""Points of a path :func:`check_on_board` checks."""


@dataclass(frozen=True, slots=True)
class Board:
    """The board's surface in the base frame.

    Attributes:
        surface_point: A point on the board's top surface [m], the board frame's origin.
        rotation: Board frame (columns: in-plane x, in-plane y, normal out of the board).
    """

    surface_point: tuple[float, float, float] = (0.5, 0.0, 0.02)
    rotation: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

    @property
    def point(self) -> FloatArray:
        """``surface_point`` as an array [m]."""
        return np.array(self.surface_point, dtype=float)

    @property
    def R(self) -> FloatArray:
        """``rotation`` as a 3x3 array."""
        return np.array(self.rotation, dtype=float)

    @property
    def normal(self) -> FloatArray:
        """Unit normal pointing out of the board, base frame."""
        return self.R[:, 2].copy()

    def project(self, point: FloatArray) -> FloatArray:
        """Orthogonal projection of ``point`` [m] on the board plane."""
        n = self.normal
        return point - float(n @ (point - self.point)) * n

    def height(self, points: FloatArray) -> FloatArray:
        """Signed distance [m] of ``points`` ((3,) or (N, 3), base frame) above the board
        plane, along the outward normal."""
        return (np.asarray(points, dtype=float) - self.point) @ self.normal


def _board_of(point: FloatArray, R: FloatArray) -> Board:
    """A :class:`Board` of arrays: ``point`` (3,) [m] and ``R`` (3, 3)."""
    return Board((float(point[0]), float(point[1]), float(point[2])),
                 tuple(tuple(float(v) for v in row) for row in R))


def _turn_onto(normal_from: FloatArray, normal_to: FloatArray) -> FloatArray:
    """The smallest rotation (3, 3) taking the unit vector ``normal_from`` onto ``normal_to``
    (Rodrigues; the two less than half a turn apart)."""
    axis = np.cross(normal_from, normal_to)
    s, c = float(np.linalg.norm(axis)), float(normal_from @ normal_to)
    if s < 1e-15:
        return np.eye(3)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def tilted_board(told: Board, normal: FloatArray, height_m: float) -> Board:
    """The board whose plane has the outward ``normal`` (base frame, normalised here) and
    crosses ``told``'s normal through its surface point ``height_m`` [m] above it; its frame is
    ``told``'s turned by the smallest rotation taking one normal onto the other, with its
    origin on that line.

    This is how a plane found by touch becomes a board: the told board carried onto it, so
    that a point given in the told board's frame lands where the same point of the real board
    is (for a board that is where it was told in the plane and only higher or tilted).

    Raises:
        QpwipeValueError: ``normal`` zero, not finite, or half a turn or more from ``told``'s.
    """
    n = np.asarray(normal, dtype=float)
    norm = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
    if not (norm > 0.0 and math.isfinite(norm)):
        raise QpwipeValueError(f"normal must be a finite nonzero 3-vector, got {normal!r}")
    n = n / norm
    if float(n @ told.normal) <= 0.0:
        raise QpwipeValueError(
            f"normal {n.round(4).tolist()} is a quarter turn or more from the told board's "
            f"{told.normal.round(4).tolist()}"
        )
    R = _turn_onto(told.normal, n) @ told.R
    return _board_of(told.point + float(height_m) * told.normal, R)


class PlaneOffset(NamedTuple):
    """Where a plane is relative to a reference board.

    Attributes:
        height_m: Distance [m] from the reference's surface point to the plane along the
            reference's normal (positive: the plane is above it).
        tilt_rad: Angle [rad] between the two normals.
        tilt_x_rad, tilt_y_rad: The plane's normal as turns [rad] about the reference's
            in-plane x and y axes (right-handed): ``n = Rx(tilt_x) Ry(tilt_y) z``, that is
            ``(sin ty, -sin tx cos ty, cos tx cos ty)`` in the reference frame.
    """

    height_m: float
    tilt_rad: float
    tilt_x_rad: float
    tilt_y_rad: float


def plane_offset(reference: Board, plane: Board) -> PlaneOffset:
    """``plane``'s height and tilt relative to ``reference`` (:class:`PlaneOffset`).

    Raises:
        QpwipeValueError: the plane is parallel to the reference's normal (no height).
    """
    n_ref, n = reference.normal, plane.normal
    along = float(n @ n_ref)
    if abs(along) < 1e-9:
        raise QpwipeValueError("plane_offset: the plane contains the reference's normal")
    height = float(n @ (plane.point - reference.point)) / along
    local = reference.R.T @ n
    tilt = math.acos(min(1.0, max(-1.0, along)))
    tilt_y = math.asin(min(1.0, max(-1.0, float(local[0]))))
    tilt_x = math.atan2(-float(local[1]), float(local[2]))
    return PlaneOffset(height, tilt, tilt_x, tilt_y)


def board_moved_to(told: Board, surface: Board, path: ArcLengthPath) -> ArcLengthPath:
    """``path`` (base frame, on ``told``) carried by the rigid motion that takes ``told``'s
    frame onto ``surface``'s: ``p -> o_s + R_s R_t^T (p - o_t)``. The arc length, and so any
    time law over it, is unchanged.

    The result is a :class:`BoardPath` whose "board" is that rigid motion: the rotation
    ``R_s R_t^T`` and the origin ``o_s - R_s R_t^T o_t``.
    """
    R = surface.R @ told.R.T
    origin = surface.point - R @ told.point
    return BoardPath(_board_of(origin, R), path)


@compiled(void(R2, R1, R1, R1, R1, F1, F1, F1))
def _board_to_base_into(
    R: np.ndarray, origin: np.ndarray, p_board: np.ndarray, v_board: np.ndarray,
    a_board: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``p = origin + R p_board``, ``v = R v_board``, ``a = R a_board``."""
    if (R.shape[0] != 3 or R.shape[1] != 3 or origin.shape[0] != 3 or p_board.shape[0] != 3
            or v_board.shape[0] != 3 or a_board.shape[0] != 3 or p.shape[0] != 3
            or v.shape[0] != 3 or a.shape[0] != 3):
        raise ValueError("evaluate_into needs output arrays of shape (3,)")
    for i in range(3):
        pi = origin[i]
        vi = 0.0
        ai = 0.0
        for j in range(3):
            pi += R[i, j] * p_board[j]
            vi += R[i, j] * v_board[j]
            ai += R[i, j] * a_board[j]
        p[i] = pi
        v[i] = vi
        a[i] = ai


class BoardPath:
    """``path``, an :class:`~qpwipe.motion.trajectory.ArcLengthPath` in ``board``'s frame, as
    an ``ArcLengthPath`` in the base frame: ``p(s) = o + R p_board(s)``, its derivatives
    rotated by ``R`` (``o``, ``R``: the board's surface point and rotation). Same arc length,
    same periodicity.

    Raises:
        QpwipeValueError: ``path`` is not an ``ArcLengthPath``.
    """

    __slots__ = ("_R", "_a", "_inner", "_o", "_p", "_v", "board", "length", "path", "periodic")

    def __init__(self, board: Board, path: ArcLengthPath) -> None:
        if not isinstance(path, ArcLengthPath):
            raise QpwipeValueError(
                "path must be an ArcLengthPath (length, periodic, position, derivative, "
                f"second_derivative, evaluate_into), got {path!r}"
            )
        self.board = board
        self.path = path
        self.length = float(path.length)
        self.periodic = bool(path.periodic)
        self._R = board.R
        self._o = board.point
        self._p, self._v, self._a = np.zeros(3), np.zeros(3), np.zeros(3)
        self._inner = path.evaluate_into

    def position(self, s: Any) -> FloatArray:
        """``p(s)`` in the base frame [m]: (3,) for a float, (N, 3) for shape (N,)."""
        return np.asarray(self.path.position(s)) @ self._R.T + self._o

    def derivative(self, s: Any) -> FloatArray:
        """``dp/ds`` in the base frame (dimensionless): (3,) or (N, 3)."""
        return np.asarray(self.path.derivative(s)) @ self._R.T

    def second_derivative(self, s: Any) -> FloatArray:
        """``d2p/ds2`` in the base frame [1/m]: (3,) or (N, 3)."""
        return np.asarray(self.path.second_derivative(s)) @ self._R.T

    def evaluate_into(self, s: float, ds: float, dds: float, p_out: FloatArray,
                      v_out: FloatArray, a_out: FloatArray) -> None:
        """``p(s)`` [m], ``p'(s) ds`` [m/s], ``p''(s) ds² + p'(s) dds`` [m/s²] into (3,)
        arrays, base frame: the board path's own, rotated in one compiled call."""
        pb, vb, ab = self._p, self._v, self._a
        self._inner(s, ds, dds, pb, vb, ab)
        _board_to_base_into(self._R, self._o, pb, vb, ab, p_out, v_out, a_out)

    def __repr__(self) -> str:
        return f"BoardPath({self.board!r}, {self.path!r})"


class ScalarPath:
    """A base class for an :class:`~qpwipe.motion.trajectory.ArcLengthPath` written as one
    scalar function.

    A subclass sets ``length`` [m] and ``periodic`` and writes :meth:`evaluate_into`: ``p(s)``,
    ``p'(s) ds`` and ``p''(s) ds² + p'(s) dds`` for an arc length ``s`` [m], ``ds`` [m/s] and
    ``dds`` [m/s²], in plain float math into the (3,) arrays (nothing allocated: it runs every
    cycle). :meth:`position`, :meth:`derivative` and :meth:`second_derivative` evaluate it
    point by point (with ``ds = 1``, ``dds = 0`` its outputs are ``p``, ``p'`` and ``p''``),
    for the planning and checks done when a behaviour is built.
    """

    length: float
    periodic: bool

    def evaluate_into(self, s: float, ds: float, dds: float, p_out: FloatArray,
                      v_out: FloatArray, a_out: FloatArray) -> None:
        """Write ``p(s)`` [m], ``p'(s) ds`` [m/s], ``p''(s) ds² + p'(s) dds`` [m/s²]."""
        raise NotImplementedError(f"{type(self).__name__} must define evaluate_into")

    def _terms(self, s: Any, which: int) -> FloatArray:
        values = np.asarray(s, dtype=float)
        out = np.zeros((values.size, 3, 3))
        for k, s_k in enumerate(values.ravel().tolist()):
            self.evaluate_into(s_k, 1.0, 0.0, out[k, 0], out[k, 1], out[k, 2])
        return out[:, which].reshape((*values.shape, 3))

    def position(self, s: Any) -> FloatArray:
        """``p(s)`` [m]: (3,) for a float ``s``, (N, 3) for shape (N,)."""
        return self._terms(s, 0)

    def derivative(self, s: Any) -> FloatArray:
        """``dp/ds`` (the unit tangent): (3,) or (N, 3)."""
        return self._terms(s, 1)

    def second_derivative(self, s: Any) -> FloatArray:
        """``d2p/ds2`` [1/m]: (3,) or (N, 3)."""
        return self._terms(s, 2)


def path_in_base(board: Board, path: ArcLengthPath, frame: str) -> ArcLengthPath:
    """``path`` in the base frame: itself when ``frame`` is ``"base"``, a :class:`BoardPath`
    when ``"board"``.

    Raises:
        QpwipeValueError: another ``frame``, or ``path`` is not an ``ArcLengthPath``.
    """
    if frame not in ("base", "board"):
        raise QpwipeValueError(f"path_frame must be 'base' or 'board', got {frame!r}")
    if frame == "board":
        return BoardPath(board, path)
    if not isinstance(path, ArcLengthPath):
        raise QpwipeValueError(
            "path must be an ArcLengthPath (length, periodic, position, derivative, "
            f"second_derivative, evaluate_into), got {path!r}"
        )
    return path


def check_on_board(board: Board, path: ArcLengthPath, time_law: TimeLaw,
                   tolerance_m: float = PATH_PLANE_TOLERANCE_M) -> None:
    """Refuse a path (base frame) whose points between the time law's start and goal leave the
    board plane by more than ``tolerance_m`` [m]: the approach and the descent aim at its start
    point, and the force task presses along the board's normal.

    Raises:
        QpwipeValueError: naming the arc length of the farthest point and its distance.
    """
    s = np.linspace(float(time_law.q_i), float(time_law.q_f), _PLANE_SAMPLES)
    heights = board.height(path.position(s))
    worst = int(np.argmax(np.abs(heights)))
    if abs(heights[worst]) > tolerance_m:
        raise QpwipeValueError(
            f"path: its point at s = {s[worst]:.4f} m is {heights[worst] * 1e3:.1f} mm off the "
            f"board plane (at most {tolerance_m * 1e3:g} mm); a path in board coordinates "
            "takes path_frame='board'"
        )
