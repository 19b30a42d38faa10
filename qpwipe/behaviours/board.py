"""The board, and the paths a behaviour presses along on it.

The *board frame* has its origin at :attr:`Board.surface_point` and its axes the columns of
:attr:`Board.rotation` (in-plane x, in-plane y, the outward normal z): a path on the board has
``z = 0`` there. :class:`BoardPath` shows such a path in the base frame, which is where the
controller's references live. :class:`ScalarPath` makes a whole
:class:`~qpwipe.motion.trajectory.ArcLengthPath` of one scalar ``evaluate_into``, the only
method the 1 kHz path calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, R2, compiled, void
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import ArcLengthPath, TimeLaw

__all__ = [
    "PATH_PLANE_TOLERANCE_M", "Board", "BoardPath", "ScalarPath", "check_on_board",
    "path_in_base",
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
