"""Paths on the board: the board-frame adapter and the scalar-path base, against finite
differences and the frame change written out."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.behaviours.board import Board, BoardPath, ScalarPath, check_on_board, path_in_base
from qpwipe.errors import QpwipeValueError
from qpwipe.motion import (
    ArcLengthPath,
    CircularPath,
    RectilinearPath,
    TrapezoidalProfile,
)


class Lissajous(ScalarPath):
    """x = A sin(s/a), y = B sin(2 s/a) in the board frame: a smooth figure eight (not by arc
    length, which these checks do not need)."""

    length, periodic = 2.0 * math.pi * 0.05, True

    def evaluate_into(self, s, ds, dds, p, v, a):  # type: ignore[no-untyped-def]
        k = s / 0.05
        x, dx, ddx = 0.06 * math.sin(k), 0.06 * math.cos(k) / 0.05, -0.06 * math.sin(k) / 0.0025
        y = 0.03 * math.sin(2 * k)
        dy, ddy = 0.03 * 2 * math.cos(2 * k) / 0.05, -0.03 * 4 * math.sin(2 * k) / 0.0025
        p[0], p[1], p[2] = x, y, 0.0
        v[0], v[1], v[2] = dx * ds, dy * ds, 0.0
        a[0], a[1], a[2] = ddx * ds * ds + dx * dds, ddy * ds * ds + dy * dds, 0.0


def _tilted_board() -> Board:
    R = pin.exp3(np.array([0.2, -0.15, 0.4]))
    return Board((0.45, 0.05, 0.1), tuple(tuple(row) for row in R.tolist()))


def test_a_scalar_path_is_an_arc_length_path_whose_arrays_are_its_scalar_function() -> None:
    path = Lissajous()
    assert isinstance(path, ArcLengthPath)
    s = np.linspace(-0.1, 0.4, 37)
    p, d1, d2 = path.position(s), path.derivative(s), path.second_derivative(s)
    assert p.shape == d1.shape == d2.shape == (37, 3)
    assert path.position(0.123).shape == (3,)
    # independent oracle: the closed form, and finite differences of the positions
    k = s / 0.05
    np.testing.assert_allclose(p[:, 0], 0.06 * np.sin(k), atol=1e-15)
    np.testing.assert_allclose(p[:, 1], 0.03 * np.sin(2 * k), atol=1e-15)
    h = 1e-6
    np.testing.assert_allclose(d1, (path.position(s + h) - path.position(s - h)) / (2 * h),
                               atol=1e-7)
    np.testing.assert_allclose(d2, (path.derivative(s + h) - path.derivative(s - h)) / (2 * h),
                               atol=1e-5)


def test_a_scalar_path_without_evaluate_into_says_so() -> None:
    class Empty(ScalarPath):
        length, periodic = 1.0, False

    with pytest.raises(NotImplementedError, match="Empty must define evaluate_into"):
        Empty().position(0.0)


@pytest.mark.parametrize("inner", [Lissajous(), CircularPath((0.3, 0.2, 0.0), 0.05)])
def test_a_board_path_is_the_board_frame_path_moved_by_the_board_pose(inner) -> None:
    board = _tilted_board()
    path = BoardPath(board, inner)
    assert isinstance(path, ArcLengthPath)
    assert path.length == inner.length and path.periodic is inner.periodic
    R, o = board.R, board.point
    s = np.linspace(0.0, 0.3, 11)
    np.testing.assert_allclose(path.position(s), inner.position(s) @ R.T + o, atol=1e-15)
    np.testing.assert_allclose(path.derivative(s), inner.derivative(s) @ R.T, atol=1e-15)
    np.testing.assert_allclose(path.second_derivative(s), inner.second_derivative(s) @ R.T,
                               atol=1e-12)
    # evaluate_into (the 1 kHz path) against the chain rule on the array methods
    p, v, a = np.empty(3), np.empty(3), np.empty(3)
    for s_k, ds, dds in ((0.0, 0.0, 0.0), (0.07, 0.12, -0.3), (0.29, -0.05, 0.8)):
        path.evaluate_into(s_k, ds, dds, p, v, a)
        np.testing.assert_allclose(p, R @ inner.position(s_k) + o, atol=1e-15)
        np.testing.assert_allclose(v, path.derivative(s_k) * ds, atol=1e-15)
        np.testing.assert_allclose(
            a, path.second_derivative(s_k) * ds * ds + path.derivative(s_k) * dds, atol=1e-12)
    # a board-frame path with z = 0 lies on the board (up to rounding)
    np.testing.assert_allclose(board.height(BoardPath(board, Lissajous()).position(s)), 0.0,
                               atol=1e-15)


def test_paths_are_taken_in_the_frame_named_and_off_board_paths_are_refused() -> None:
    board = Board()
    line = RectilinearPath((-0.05, 0.0, 0.0), (0.05, 0.0, 0.0))  # board coordinates
    law = TrapezoidalProfile(0.0, line.length, 1.0)
    assert path_in_base(board, line, "base") is line
    on_board = path_in_base(board, line, "board")
    np.testing.assert_allclose(on_board.position(0.0), (0.45, 0.0, 0.02))
    check_on_board(board, on_board, law)
    # the same line read as base coordinates is 2 cm under the board
    with pytest.raises(QpwipeValueError, match=r"-20.0 mm off the board plane.*path_frame="):
        check_on_board(board, line, law)
    with pytest.raises(QpwipeValueError, match="path_frame must be 'base' or 'board'"):
        path_in_base(board, line, "tool")
    with pytest.raises(QpwipeValueError, match="path must be an ArcLengthPath"):
        path_in_base(board, object(), "board")  # type: ignore[arg-type]
    with pytest.raises(QpwipeValueError, match="path must be an ArcLengthPath"):
        path_in_base(board, object(), "base")  # type: ignore[arg-type]
