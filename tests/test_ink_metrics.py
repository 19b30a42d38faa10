"""The cleaning figures on a log built by hand, against closed forms and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from qpwipe.apps.wipe.ink_metrics import board_positions, ink_metrics
from qpwipe.errors import QpwipeValueError

CELL = 0.005
R = 0.025


def _ink_cells() -> np.ndarray:
    """The centres of a 0.06 x 0.02 m block of cells from (-0.03, -0.01) m."""
    xs = -0.03 + (np.arange(12) + 0.5) * CELL
    ys = -0.01 + (np.arange(4) + 0.5) * CELL
    X, Y = np.meshgrid(xs, ys)
    return np.column_stack([X.ravel(), Y.ravel()])


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip((points - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


@pytest.mark.slow
def test_a_straight_stroke_time_to_clean_and_overwipe() -> None:
    """The pad pressing along y = 0.002 from x = -0.05 to 0.05 m (10 000 samples, 10 µm
    apart), then off the board: the swept cells are those within R of that segment, on the
    ink's grid extended (counted here by the closed-form distance to the segment)."""
    a, b = np.array([-0.05, 0.002]), np.array([0.05, 0.002])
    n = 10_001
    xy = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    t = 2.0 + np.arange(n) * 1e-3
    force = np.full(n, 10.0)
    # afterwards the tool sits elsewhere at 0.5 N: below the 1 N threshold, it sweeps nothing
    xy = np.vstack([xy, np.tile([0.2, 0.2], (500, 1))])
    force = np.concatenate([force, np.full(500, 0.5)])
    cells = _ink_cells()
    # the time each cell is first within R of the pad, from the samples
    d = np.linalg.norm(cells[:, None, :] - xy[None, :n:10, :], axis=2)
    wiped_t = t[::10][np.argmax(d <= R, axis=1)]
    contact_t = 1.5
    m = ink_metrics(xy, force, contact_t, cells, wiped_t, CELL, R, 1.0)
    assert m["ink_cells"] == 48
    assert m["time_to_clean_s"] == pytest.approx(wiped_t.max() - contact_t, abs=1e-12)
    expected = _brute_force_overwipe(cells, lambda c: _segment_distance(c, a, b))
    assert 0.5 < expected < 0.95
    assert m["overwipe"] == pytest.approx(expected, abs=1e-12)


def _brute_force_overwipe(cells: np.ndarray, distance) -> float:
    """Bare swept cells over swept cells, on a wide grid aligned with the ink's: swept where
    ``distance(centres)`` [m] is within R."""
    xs = -0.03 + (np.arange(-40, 52) + 0.5) * CELL
    ys = -0.01 + (np.arange(-20, 24) + 0.5) * CELL
    X, Y = np.meshgrid(xs, ys)
    centres = np.column_stack([X.ravel(), Y.ravel()])
    swept = distance(centres) <= R
    key = lambda xy: [tuple(v) for v in np.round(xy / CELL * 2).astype(int)]  # noqa: E731
    inked = np.array([k in set(key(cells)) for k in key(centres)])
    return np.count_nonzero(swept & ~inked) / np.count_nonzero(swept)


def test_nothing_wiped_and_nothing_pressed() -> None:
    cells = _ink_cells()
    never = np.full(cells.shape[0], np.nan)
    xy = np.zeros((10, 2))
    m = ink_metrics(xy, np.zeros(10), 1.0, cells, never, CELL, R, 1.0)
    assert m == {"ink_cells": 48, "time_to_clean_s": None, "overwipe": 0.0}
    # pressed at the origin, no contact declared and no cell recorded: no time, but a swept
    # disc, part of it bare
    m = ink_metrics(xy, np.full(10, 5.0), None, cells, never, CELL, R, 1.0)
    assert m["time_to_clean_s"] is None
    expected = _brute_force_overwipe(cells, lambda c: np.linalg.norm(c, axis=1))
    assert 0.3 < expected < 0.9
    assert m["overwipe"] == pytest.approx(expected, abs=1e-12)


def test_an_exact_fit_has_no_overwipe() -> None:
    """The pad held at one point: the swept cells are the disc of centres within R, and an
    ink of exactly those cells leaves nothing swept bare."""
    xs = (np.arange(-8, 8) + 0.5) * CELL
    X, Y = np.meshgrid(xs, xs)
    grid = np.column_stack([X.ravel(), Y.ravel()])
    disc = grid[np.linalg.norm(grid, axis=1) <= R]
    m = ink_metrics(np.zeros((5, 2)), np.full(5, 8.0), 0.0, disc, np.zeros(len(disc)), CELL, R,
                    1.0)
    assert m["overwipe"] == 0.0 and m["time_to_clean_s"] == 0.0
    # half the disc inked: the other half swept bare
    half = disc[disc[:, 0] > 0.0]
    m = ink_metrics(np.zeros((5, 2)), np.full(5, 8.0), 0.0, half, np.zeros(len(half)), CELL, R,
                    1.0)
    assert m["overwipe"] == pytest.approx(1.0 - len(half) / len(disc), abs=1e-12)


def test_board_positions_and_shape_errors() -> None:
    R_board = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    p = np.array([[0.5, 0.1, 0.02], [0.4, 0.0, 0.05]])
    np.testing.assert_allclose(board_positions(p, [0.5, 0.0, 0.02], R_board),
                               [[0.1, 0.0], [0.0, 0.1]], atol=1e-15)
    with pytest.raises(QpwipeValueError, match="one per cycle"):
        ink_metrics(np.zeros((3, 2)), np.zeros(2), 0.0, _ink_cells(), np.zeros(48), CELL, R, 1.0)
    with pytest.raises(QpwipeValueError, match="one per cell"):
        ink_metrics(np.zeros((3, 2)), np.zeros(3), 0.0, _ink_cells(), np.zeros(4), CELL, R, 1.0)
